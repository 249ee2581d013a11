"""The exceptions of granpde's solvers.

:class:`NumericalError` is the base of every numerical failure granpde
reports: :class:`~granpde.steady.solve.SteadyStateError`, :class:`RelaxationError`,
:class:`FiniteVolumeSteadyError` (the finite-volume steady Newton of
sensitivity, stability and finite-volume branches) and the failures of the
fit solver derive from it, so that
callers (and the command line, which exits with status 1 for them) tell a
numerical failure from bad input by its class, never by its message.
:class:`RelaxationInterrupted` is not a failure: it is the user's Ctrl-C, a
``KeyboardInterrupt``.

The outcomes (:data:`OUTCOMES`) are the one vocabulary of how a solver ended
on a case: :attr:`RelaxationError.reason` is one of them,
:attr:`granpde.steady.solve.SteadyStateError.outcome` maps its status code to one,
and the ``steady_status``/``relax_status`` of a case's row, of ``summary.json``
and of ``sweep.nc`` are them.

This module imports nothing heavy, so that ``import granpde`` and the error
handling of the command line stay light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .interrupt import signal_name

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "NumericalError",
    "RelaxationError",
    "RelaxationInterrupted",
    "FiniteVolumeSteadyError",
    "OUTCOMES",
    "RELAX_FAILURES",
    "CONVERGED",
    "PHI_OUTSIDE",
    "NODE_LIMIT",
    "NO_STEADY_SOLUTION",
    "BLOW_UP",
    "RESIDUAL_STALL",
    "ERROR",
    "FitWarning",
    "IdentifiabilityWarning",
    "BranchError",
]

#: a result with phi in [0, 1]
CONVERGED = "converged"
#: a converged result with phi outside [0, 1]: the model's answer, outside its
#: physical range; or a steady solve stopped early because phi left [0, 1]
#: along its continuation (SteadyStateError status 5)
PHI_OUTSIDE = "phi leaves [0, 1]"
#: the steady solver's mesh would need more than ``max_nodes``
NODE_LIMIT = "node limit"
#: any other failure of the steady solver
NO_STEADY_SOLUTION = "no steady solution"
#: the relaxation's state became non-finite, or no step kept phi > 0
BLOW_UP = "blow-up"
#: the relaxation did not become steady (``t_max``, ``max_steps``, a failed
#: implicit step)
RESIDUAL_STALL = "residual stall"
#: any other exception: a bug
ERROR = "error"
#: every outcome a solver can have on a case
OUTCOMES = (
    CONVERGED,
    PHI_OUTSIDE,
    NODE_LIMIT,
    NO_STEADY_SOLUTION,
    BLOW_UP,
    RESIDUAL_STALL,
    ERROR,
)
#: the outcomes a :class:`RelaxationError` can have (its ``reason``)
RELAX_FAILURES = (BLOW_UP, RESIDUAL_STALL)


class NumericalError(RuntimeError):
    """A solver failed numerically: no convergence, blow-up, NaN."""


class RelaxationError(NumericalError):
    """The relaxation failed numerically: a blow-up (NaN, phi <= 0) or a stall.

    Attributes:
        t: time of the failure.
        y: position of the offending value (None if not local).
        quantity: what failed (``"phi"``, ``"U"``, ``"residual"``, ``"time step"``).
        reason: the outcome, one of :data:`RELAX_FAILURES` (``"blow-up"``,
            ``"residual stall"``); the message and ``detail`` say more.
        partial: the frames stored so far, as a Dataset (set by :func:`granpde.relax`).
        partial_path: the file that holds them (None: not written), set by
            :func:`granpde.relax` with ``out``.
    """

    def __init__(
        self, reason: str, t: float, y: float | None, quantity: str, detail=""
    ):
        self.partial_path = None
        if reason not in RELAX_FAILURES:
            msg = (
                f"RelaxationError reason {reason!r} is not an outcome of a failed "
                f"relaxation; allowed: {', '.join(map(repr, RELAX_FAILURES))}"
            )
            raise ValueError(msg)
        self.reason, self.t, self.y, self.quantity = reason, t, y, quantity
        self.partial = None
        where = "" if y is None else f" at y={y:.4g}"
        msg = f"relaxation failed ({reason}): {quantity}{where}, t={t:.6g}"
        if detail:
            msg += f"; {detail}"
        super().__init__(msg)


class FiniteVolumeSteadyError(NumericalError):
    """No steady state of the finite-volume system: Newton's method
    (:func:`granpde.relaxation.fv_steady.newton`) did not converge, or the Jacobian of
    the steady system is singular. The finite-volume counterpart of
    :class:`~granpde.steady.solve.SteadyStateError`.

    Attributes:
        n: cells of the grid.
        reason: why (no convergence in so many steps, a non-finite iterate,
            phi <= 0 and where, a singular Jacobian).
        last_step: max-norm of the last Newton step (nan if none).
        outcome: always ``"no steady solution"`` (:data:`NO_STEADY_SOLUTION`).
    """

    outcome = NO_STEADY_SOLUTION

    def __init__(self, msg: str, *, n: int, reason: str, last_step=float("nan")):
        self.n, self.reason, self.last_step = int(n), reason, float(last_step)
        super().__init__(msg)


class RelaxationInterrupted(KeyboardInterrupt):
    """The user stopped the relaxation (Ctrl-C, SIGTERM, SIGHUP): not a
    numerical failure.

    Attributes:
        t: time reached.
        signum: the signal that stopped it (2, SIGINT: Ctrl-C).
        partial: the frames stored so far, as a Dataset (set by :func:`granpde.relax`).
        partial_path: the file that holds them (None: not written), set by
            :func:`granpde.relax` with ``out``.
    """

    def __init__(self, t: float, signum: int = 2):
        self.t, self.signum = t, int(signum)
        self.partial = None
        self.partial_path = None
        by = "the user" if self.signum == 2 else signal_name(self.signum)
        super().__init__(f"relaxation interrupted by {by} at t={t:.6g}")


# --- analysis: fit, branch ---
class IdentifiabilityWarning(UserWarning):
    """The data cannot determine some of the free parameters."""


class FitWarning(UserWarning):
    """A fit that converged but looks suspicious (at a bound, starts that
    disagree, a chi-square too large or too small for the given sigma), or
    data columns that are not read."""


class BranchError(NumericalError):
    """The continuation failed; ``partial`` holds the branch up to the last
    good point (a Dataset, ``status = "failed"``), or None if no point
    converged."""

    def __init__(self, msg: str, partial: xr.Dataset | None = None):
        super().__init__(msg)
        self.partial = partial
