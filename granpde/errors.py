"""The exceptions of granpde's solvers.

:class:`NumericalError` is the base of every numerical failure granpde
reports: :class:`~granpde.steady.SteadyStateError`, :class:`RelaxationError`
and the failures of the sensitivity and fit solvers derive from it, so that
callers (and the command line, which exits with status 1 for them) tell a
numerical failure from bad input by its class, never by its message.
:class:`RelaxationInterrupted` is not a failure: it is the user's Ctrl-C, a
``KeyboardInterrupt``.

This module imports nothing heavy, so that ``import granpde`` and the error
handling of the command line stay light.
"""

from __future__ import annotations

__all__ = ["NumericalError", "RelaxationError", "RelaxationInterrupted"]


class NumericalError(RuntimeError):
    """A solver failed numerically: no convergence, blow-up, NaN."""


class RelaxationError(NumericalError):
    """The relaxation failed numerically (blow-up, NaN, phi <= 0, no convergence).

    Attributes:
        t: time of the failure.
        y: position of the offending value (None if not local).
        quantity: what failed (``"phi"``, ``"U"``, ``"residual"``, ``"time step"``).
        reason: a one-line classification.
        partial: the frames stored so far, as a Dataset (set by :func:`granpde.relax`).
    """

    def __init__(
        self, reason: str, t: float, y: float | None, quantity: str, detail=""
    ):
        self.reason, self.t, self.y, self.quantity = reason, t, y, quantity
        self.partial = None
        where = "" if y is None else f" at y={y:.4g}"
        msg = f"relaxation failed ({reason}): {quantity}{where}, t={t:.6g}"
        if detail:
            msg += f"; {detail}"
        super().__init__(msg)


class RelaxationInterrupted(KeyboardInterrupt):
    """The user stopped the relaxation (Ctrl-C): not a numerical failure.

    Attributes:
        t: time reached.
        partial: the frames stored so far, as a Dataset (set by :func:`granpde.relax`).
    """

    def __init__(self, t: float):
        self.t = t
        self.partial = None
        super().__init__(f"relaxation interrupted by the user at t={t:.6g}")
