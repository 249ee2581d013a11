"""Ctrl-C, SIGTERM and SIGHUP: one way to stop, wherever the run is.

* :class:`Terminated`: SIGTERM or SIGHUP (what schedulers, ``timeout``,
  systemd, ``kill`` and a closed terminal send) raised as a
  ``KeyboardInterrupt``, so that every clean-up a Ctrl-C gets (files marked
  ``status = "interrupted"``, staging folders and locks removed, Dask's
  workers stopped quietly) runs for them too; the command exits
  ``128 + signal`` (:func:`exit_status`).
* :func:`terminate_as_interrupt`: the handlers the ``granpde`` command
  installs for them.
* :class:`DeferredInterrupt`: any of the three during a compiled relaxation,
  deferred to where Python can handle it; :func:`granpde.relax` wraps every
  run of granpde's compiled solvers in one.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator

from .errors import Terminated, signal_name  # noqa: F401  (signal_name: its old home)

__all__ = [
    "DeferredInterrupt",
    "TERMINATING",
    "exit_status",
    "terminate_as_interrupt",
]

#: the signals that stop a run as Ctrl-C (SIGINT) does
TERMINATING = (signal.SIGTERM, signal.SIGHUP)


def exit_status(err: BaseException) -> int:
    """The exit status of a run stopped by ``err`` (a ``KeyboardInterrupt``):
    128 + the signal, as a shell reports a process killed by it (130 for
    Ctrl-C, 143 for SIGTERM, 129 for SIGHUP)."""
    return 128 + int(getattr(err, "signum", signal.SIGINT))


#: the last signal :func:`_raise_terminated` raised (a py-pde solver's
#: controller catches the ``KeyboardInterrupt`` and keeps only that it came)
_LAST: list[int | None] = [None]


def _raise_terminated(signum, frame) -> None:
    _LAST[0] = int(signum)
    if _swallowing(frame):
        # raised here it would be printed as "Exception ignored" and lost (the
        # run went on and exited 0): sent again in a millisecond (from a
        # thread: a signal sent from here would come back at once, recursing),
        # until it comes outside
        _send_again(signum)
        return
    if signum == signal.SIGINT:
        raise KeyboardInterrupt  # Ctrl-C, as Python's own handler raises it
    raise Terminated(signum)


def _send_again(signum: int) -> None:
    """The signal sent to the main thread again in a millisecond (from a
    thread: a signal sent from the handler would come back at once,
    recursing), until it arrives where it can be raised."""
    main = threading.main_thread().ident
    again = threading.Timer(1e-3, signal.pthread_kill, (main, signum))
    again.daemon = True
    again.start()


def _unraisable(previous):
    """A ``sys.unraisablehook`` that sends a stop swallowed where no frame
    test sees it coming (a weakref callback, a C callback: Python reports
    the ``KeyboardInterrupt`` as unraisable and goes on) again, silently;
    anything else goes to ``previous``."""

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            _send_again(getattr(unraisable.exc_value, "signum", signal.SIGINT))
            return
        previous(unraisable)

    return hook


def _swallowing(frame) -> bool:
    """Whether an exception raised in ``frame`` would be swallowed: inside a
    finalizer (``__del__``: Python ignores what it raises) or in llvmlite
    (numba's compiler, whose finalizers and object-cache callbacks from C do
    the same; a SIGTERM during the first, uncached compilation of a
    relaxation was lost so), or in the unraisable hook below, which runs
    where what it raises is ignored (a re-sent Ctrl-C that arrived while the
    hook was starting its timer thread was lost so, under load)."""
    while frame is not None:
        module = frame.f_globals.get("__name__") or ""
        if frame.f_code.co_name == "__del__" or module.startswith("llvmlite"):
            return True
        if module == __name__ and frame.f_code.co_name == "hook":
            return True
        frame = frame.f_back
    return False


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """A context in which SIGTERM and SIGHUP raise :class:`Terminated`, and
    Ctrl-C its ``KeyboardInterrupt``, none of them where it would be
    swallowed (a finalizer, numba's compiler: re-sent a moment later).

    Only in the main thread (where handlers can be set), and only for a
    signal with its default action (Python's own for SIGINT): an ignored
    SIGHUP (``nohup``) stays ignored, and a caller's own handler stays.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, _raise_terminated)
    for signum in TERMINATING:
        if signal.getsignal(signum) is signal.SIG_DFL:
            previous[signum] = signal.signal(signum, _raise_terminated)
    hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(hook)
    try:
        yield
    finally:
        sys.unraisablehook = hook
        for signum, handler in previous.items():
            # only its own: a handler set inside it (the command's quiet end)
            # stays, else the default action would come back in between
            if signal.getsignal(signum) is _raise_terminated:
                signal.signal(signum, handler)


class DeferredInterrupt:
    """Ctrl-C (or SIGTERM, SIGHUP) during a compiled relaxation, raised
    where Python can handle it.

    While active, SIGINT only sets :attr:`requested` (and :attr:`signum`);
    the solver's stepper raises ``KeyboardInterrupt`` at its next chunk
    boundary (a few ms away). A ``KeyboardInterrupt`` raised at an arbitrary
    point can land in a callback of numba's compiler (llvmlite's object
    cache), which swallows it: the run then went on as if Ctrl-C had never
    been pressed. Active only in the main thread, with Python's default
    SIGINT handler (or that of :func:`terminate_as_interrupt`), and for
    granpde's compiled solvers (py-pde's own solvers keep the default
    handling); SIGTERM and SIGHUP are deferred the same way
    where they raise :class:`Terminated` (:func:`terminate_as_interrupt`).

    Args:
        solver: the solver of the run. A solver whose stepper polls
            :meth:`check` declares an ``interrupt`` attribute, set here while
            active (granpde's
            :class:`~granpde.relaxation.solver_base.CompiledSolverBase`);
            py-pde's own solvers have none.
    """

    def __init__(self, solver):
        self.solver, self.requested, self._previous = solver, False, {}
        self._signum: int | None = None

    @property
    def signum(self) -> int:
        """The signal that came: SIGINT unless SIGTERM or SIGHUP did (also
        one raised, not deferred, in a py-pde solver's run)."""
        return self._signum or _LAST[0] or int(signal.SIGINT)

    def _note(self, signum, frame) -> None:
        self.requested, self._signum = True, int(signum)

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if a signal to stop came."""
        if self.requested:
            raise KeyboardInterrupt

    def __enter__(self) -> DeferredInterrupt:
        _LAST[0] = None
        if (
            hasattr(self.solver, "interrupt")
            and threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT)
            in (signal.default_int_handler, _raise_terminated)
        ):
            self._previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._note)
            for signum in TERMINATING:
                if signal.getsignal(signum) is _raise_terminated:
                    self._previous[signum] = signal.signal(signum, self._note)
            self.solver.interrupt = self
        return self

    def __exit__(self, *exc) -> None:
        if self._previous:
            for signum, handler in self._previous.items():
                signal.signal(signum, handler)
            self._previous, self.solver.interrupt = {}, None
