"""Ctrl-C during a compiled relaxation: deferred to where Python can handle it.

See :class:`DeferredInterrupt`; :func:`granpde.relax` wraps every run of
granpde's compiled solvers in one.
"""

from __future__ import annotations

import signal
import threading

__all__ = ["DeferredInterrupt"]


class DeferredInterrupt:
    """Ctrl-C during a compiled relaxation, raised where Python can handle it.

    While active, SIGINT only sets :attr:`requested`; the solver's stepper
    raises ``KeyboardInterrupt`` at its next chunk boundary (a few ms away). A
    ``KeyboardInterrupt`` raised at an arbitrary point can land in a callback
    of numba's compiler (llvmlite's object cache), which swallows it: the run
    then went on as if Ctrl-C had never been pressed. Active only in the main
    thread, with Python's default SIGINT handler, and for granpde's compiled
    solvers (py-pde's own solvers keep the default handling).

    Args:
        solver: the solver of the run. A solver whose stepper polls
            :meth:`check` declares an ``interrupt`` attribute, set here while
            active (granpde's :class:`~granpde.solver_base.CompiledSolverBase`);
            py-pde's own solvers have none.
    """

    def __init__(self, solver):
        self.solver, self.requested, self._previous = solver, False, None

    def _note(self, signum, frame) -> None:
        self.requested = True

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if Ctrl-C came."""
        if self.requested:
            raise KeyboardInterrupt

    def __enter__(self) -> DeferredInterrupt:
        if (
            hasattr(self.solver, "interrupt")
            and threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ):
            self._previous = signal.signal(signal.SIGINT, self._note)
            self.solver.interrupt = self
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous, self.solver.interrupt = None, None
