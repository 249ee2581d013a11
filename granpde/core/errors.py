"""The exceptions of granpde's solvers.

:class:`NumericalError` is the base of every numerical failure granpde
reports: :class:`SteadyStateError`, :class:`CollocationError`, :class:`RelaxationError`,
:class:`FiniteVolumeSteadyError` (the finite-volume steady Newton of
sensitivity, stability and finite-volume branches) and the failures of the
fit solver derive from it, so that
callers (and the command line, which exits with status 1 for them) tell a
numerical failure from bad input by its class, never by its message.
:class:`RelaxationInterrupted` is not a failure: it is the user's Ctrl-C, a
``KeyboardInterrupt``.

The outcomes (:data:`OUTCOMES`) are the one vocabulary of how a solver ended
on a case: :attr:`RelaxationError.reason` is one of them,
:attr:`SteadyStateError.outcome` maps its status code to one,
and the ``steady_status``/``relax_status`` of a case's row, of ``summary.json``
and of ``sweep.nc`` are them.

This module imports nothing heavy, so that ``import granpde`` and the error
handling of the command line stay light.
"""

from __future__ import annotations

from .interrupt import signal_name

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
    "STATUS_NODE_LIMIT",
    "STATUS_SINGULAR",
    "STATUS_BC",
    "STATUS_NONFINITE",
    "STATUS_UNPHYSICAL",
    "STATUS_OUTCOMES",
    "ToleranceWarning",
    "SteadyStateError",
    "CollocationError",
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
    :class:`SteadyStateError`.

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


# --- steady ---
#: status codes of a failed steady solve, as in scipy's ``BVPResult.status``
STATUS_NODE_LIMIT = 1  # the mesh would need more than max_nodes
STATUS_SINGULAR = 2  # singular Jacobian in the Newton iteration
STATUS_BC = 3  # the boundary conditions could not be met to tolerance
STATUS_NONFINITE = 4  # the iterate became non-finite (granpde's own code)
#: the continuation failed after phi had left [0, 1] along it (collocation)
STATUS_UNPHYSICAL = 5
#: the outcome (:data:`OUTCOMES`) of each status code
STATUS_OUTCOMES = {
    STATUS_NODE_LIMIT: NODE_LIMIT,
    STATUS_SINGULAR: NO_STEADY_SOLUTION,
    STATUS_BC: NO_STEADY_SOLUTION,
    STATUS_NONFINITE: NO_STEADY_SOLUTION,
    STATUS_UNPHYSICAL: PHI_OUTSIDE,
}


class ToleranceWarning(UserWarning):
    """A collocation result whose error estimate stays above ``tol``: Newton's
    corrections stalled at round-off amplified by the conditioning and the
    estimate stopped falling (``docs/steady.md``). The result and its honest
    ``attrs["error_estimate"]`` are returned."""


class SteadyStateError(NumericalError):
    """The steady boundary-value problem could not be solved.

    Attributes:
        params: the parameters of the failed solve.
        reason: scipy's message or the continuation's failure.
        status: why, as a code: 1 node limit, 2 singular Jacobian, 3 boundary
            conditions not met (scipy's ``BVPResult.status``; also the
            collocation's last resort out of its ``fallback_time``), 4
            non-finite iterate, 5 the continuation stopped after phi had left
            [0, 1] along it (collocation's early stop).
        nodes: mesh size of the last attempt.
        continuation_steps: solves of the continuation (0 if none was tried).
        outcome: the status as an outcome (:data:`STATUS_OUTCOMES`):
            ``"node limit"``, ``"no steady solution"`` or (status 5)
            ``"phi leaves [0, 1]"``.
    """

    def __init__(
        self,
        params,
        reason: str,
        status: int = STATUS_SINGULAR,
        nodes: int = 0,
        continuation_steps: int = 0,
    ):
        self.params = params
        self.reason = reason
        self.status = int(status)
        self.nodes = int(nodes)
        self.continuation_steps = int(continuation_steps)
        if self.status not in STATUS_OUTCOMES:
            msg = (
                f"SteadyStateError status {self.status} unknown; "
                f"allowed: {sorted(STATUS_OUTCOMES)}"
            )
            raise ValueError(msg)
        self.outcome = STATUS_OUTCOMES[self.status]
        super().__init__(f"solve_steady did not converge for {params!r}: {reason}")


class CollocationError(NumericalError):
    """A collocation solve (:mod:`granpde.steady.collocation`) did not
    converge; :func:`granpde.solve_steady` reports it as a
    :class:`SteadyStateError` with the same status.

    Args:
        msg: why.
        status: 1 node limit, 2 singular Jacobian, 3 no convergence, 4
            non-finite iterate or no local solution, 5 the continuation's
            early stop (phi left [0, 1]); the codes of
            :class:`SteadyStateError`.
        nodes: nodes of the mesh it failed on (None: not known where it was
            raised, e.g. inside one Newton solve; the adaptive solve fills it
            in).
        continuation_steps: continuation solves before it.

    Attributes:
        status, nodes, continuation_steps: as the arguments.
    """

    def __init__(
        self,
        msg: str,
        status: int,
        nodes: int | None = None,
        continuation_steps: int = 0,
    ):
        super().__init__(msg)
        self.status = int(status)
        self.nodes = None if nodes is None else int(nodes)
        self.continuation_steps = int(continuation_steps)
