"""The relaxation as a py-pde PDE and a py-pde solver.

:class:`GranularFlowPDE` is the transient x-momentum equation plus the
pseudo-time relaxation of the y-balance (see :mod:`granpde.discretization`).
Its state is a :class:`pde.FieldCollection` of two scalar fields on
``CartesianGrid([[-1, 1]], n)``:

* ``phi``: the volume fraction at the cell centres;
* ``U``: the velocity at the *lower face* of each cell (value ``j`` is U at
  ``y = -1 + j dy``). The bottom plate is value 0, always 0; the top plate's
  U = 0 is implied. py-pde collections need one grid for all fields, so the
  staggered velocity is stored this way.

:class:`BandedRosenbrockSolver` and :class:`PseudoTransientSolver` are py-pde
solvers that advance this state with the compiled kernels; they are registered
with py-pde as ``"ros2"`` and ``"ptc"``. The PDE also provides
``evolution_rate`` and ``make_evolution_rate`` so that py-pde's own solvers
(explicit Runge-Kutta, ``ScipySolver``) run it too, for comparison.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
from collections.abc import Callable

import numba
import numpy as np
from pde import FieldCollection, PDEBase
from pde.solvers.base import SolverBase
from pde.trackers.base import FinishedSimulation

from . import discretization as disc
from .errors import NumericalError
from .grid import make_grid, make_state, state_to_z, unknown_position, z_to_state
from .params import Params
from .settings import RelaxSettings

__all__ = [
    "GranularFlowPDE",
    "BandedRosenbrockSolver",
    "PseudoTransientSolver",
    "RelaxationError",
    "RelaxationInterrupted",
    "SteadyStateReached",
    "make_solver",
    "continuation_stages",
    "make_grid",
    "make_state",
    "state_to_z",
    "z_to_state",
]


class _TrackerTimeFilter(logging.Filter):
    """Drop py-pde's "more time on trackers" warning: our solvers stop by raising
    from the stepper, which py-pde then books as tracker time."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "Spent more time on handling trackers" not in record.getMessage()


logging.getLogger("pde.solvers.controller").addFilter(_TrackerTimeFilter())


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
        solver: the solver of the run; its stepper checks :meth:`check`.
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
            isinstance(self.solver, _CompiledSolverBase)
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


class SteadyStateReached(FinishedSimulation):
    """Raised by the solvers when both balances are below the steady tolerance."""


@numba.njit(cache=True, error_model="numpy")
def _rate_data(data, coef):
    n = data.shape[1]
    z = np.empty(2 * n - 1)
    for j in range(n):
        z[2 * j] = data[0, j]
    for i in range(1, n):
        z[2 * i - 1] = data[1, i]
    f = np.empty(2 * n - 1)
    R = np.empty((2, n - 1))
    disc.evaluate(z, coef, f, R)
    out = np.empty_like(data)
    out[1, 0] = 0.0
    for j in range(n):
        out[0, j] = f[2 * j]
    for i in range(1, n):
        out[1, i] = f[2 * i - 1]
    return out


class GranularFlowPDE(PDEBase):
    """Transient x-momentum and pseudo-time y-relaxation on a staggered grid.

    Args:
        params: the model parameters.
        mobility: scale of the particle mobility m(phi) = mobility * phi. It sets
            the pseudo-time of the phi relaxation, not the steady state.
    """

    def __init__(self, params: Params, mobility: float = 1.0):
        super().__init__()
        if not (math.isfinite(mobility) and mobility > 0):
            msg = f"mobility={mobility!r} must be a positive number"
            raise ValueError(msg)
        self.params = params
        self.mobility = float(mobility)
        self.coef = disc.coefficients(params, self.mobility)

    def evolution_rate(self, state: FieldCollection, t: float = 0) -> FieldCollection:
        rate = state.copy()
        rate.data[...] = _rate_data(np.ascontiguousarray(state.data), self.coef)
        return rate

    def make_evolution_rate(self, state, backend) -> Callable:
        coef = self.coef

        @numba.njit(error_model="numpy")
        def pde_rhs(state_data, t=0.0):
            return _rate_data(state_data, coef)

        return pde_rhs

    def residual(self, state: FieldCollection) -> tuple[float, float]:
        """Relative residual of both balances and the face position where it peaks."""
        z = state_to_z(state.data)
        f = np.empty_like(z)
        R = np.empty((4, state.grid.shape[0] - 1))
        disc.evaluate(z, self.coef, f, R)
        res, where = disc.relative_residual(z, R, self.params.G)
        return float(res), -1.0 + where * 2.0 / state.grid.shape[0]


#: steps of a time-stepping kernel call between returns to Python
_CHUNK = 64


class _CompiledSolverBase(SolverBase):
    """py-pde solver that runs a compiled granpde kernel between interrupts.

    The stepper is plain Python around kernels compiled once per process, so a
    new solve (a new parameter set) costs no compilation. The kernels run at
    most :attr:`CHUNK_STEPS` steps per call, so that Python regains control
    often enough for Ctrl-C to stop a long run at once.
    """

    #: steps per kernel call (a few ms at n = 256)
    CHUNK_STEPS: int | None = _CHUNK
    #: set by :class:`DeferredInterrupt` while Ctrl-C is deferred
    interrupt: DeferredInterrupt | None = None

    def __init__(
        self,
        pde: GranularFlowPDE,
        *,
        steady_tol: float = 1e-8,
        dt_min: float = 1e-14,
        dt_max: float = 1e8,
        max_steps: int = 1_000_000,
        backend: str = "numba",
    ):
        super().__init__(pde, backend=backend)
        if not 0 < steady_tol < 1:
            msg = f"steady_tol={steady_tol!r} must lie in (0, 1)"
            raise ValueError(msg)
        self.steady_tol = float(steady_tol)
        self.dt_min, self.dt_max, self.max_steps = (
            float(dt_min),
            float(dt_max),
            int(max_steps),
        )

    def _advance(self, z, t, t_end, dt, steps_left):
        raise NotImplementedError

    def make_stepper(self, state, dt: float | None = None):
        self.info.update(steps=0, rejected=0, dt_adaptive=True, stochastic=False)
        self.info["dt"] = float(dt if dt is not None else 1e-3)
        self.info["residual"] = math.nan
        n = state.grid.shape[0]

        def stepper(state, t_start: float, t_end: float) -> float:
            z = state_to_z(state.data)
            t = self.info["t"] = t_start
            while True:
                if self.interrupt is not None:
                    self.interrupt.check()  # state.data holds the state at t
                left = self.max_steps - self.info["steps"] - self.info["rejected"]
                budget = (
                    left if self.CHUNK_STEPS is None else min(left, self.CHUNK_STEPS)
                )
                out = self._advance(z, t, t_end, self.info["dt"], budget)
                status, t, dt_next, steps, rejected, res, where, bad = out
                self.info["steps"] += steps
                self.info["rejected"] += rejected
                self.info["dt"] = dt_next
                self.info["residual"] = res
                self.info["t"] = t
                used = self.info["steps"] + self.info["rejected"]
                if not (status == disc.FAIL_MAX_STEPS and used < self.max_steps):
                    break
                # a kernel call ended early, by its chunk budget: back in
                # Python, where Ctrl-C can stop the run; then resume
                z_to_state(z, state.data)
            if status in (disc.REACHED_T_END, disc.STEADY):
                z_to_state(z, state.data)
            if status == disc.STEADY:
                msg = f"steady state: residual {res:.3g} < {self.steady_tol:g}"
                raise SteadyStateReached(msg)
            if status == disc.FAIL_STEP:
                if bad >= 0:
                    qty = "phi" if bad % 2 == 0 else "U"
                    detail = "no time step keeps phi > 0 and finite"
                    y = unknown_position(bad, n)
                else:
                    qty, detail, y = "time step", "error control failed", None
                raise RelaxationError(
                    "blow-up",
                    t,
                    y,
                    qty,
                    f"{detail} (dt={dt_next:.3g} < {self.dt_min:g})",
                )
            if status == disc.FAIL_NONFINITE:
                raise RelaxationError("NaN", t, None, "residual", "non-finite balance")
            if status == disc.FAIL_MAX_STEPS:
                raise RelaxationError(
                    "no convergence",
                    t,
                    -1.0 + where * 2.0 / n,
                    "residual",
                    f"{self.max_steps} steps taken, residual still {res:.3g}",
                )
            return t

        return stepper


class BandedRosenbrockSolver(_CompiledSolverBase):
    """Adaptive L-stable Rosenbrock (ROS2) with a banded Jacobian.

    Time-accurate to ``rtol``: the default for watching a relaxation.
    """

    name = "ros2"

    def __init__(self, pde, *, rtol: float = 1e-3, atol: float = 1e-8, **kwargs):
        super().__init__(pde, **kwargs)
        if not (0 < rtol < 1 and atol > 0):
            msg = f"rtol={rtol!r} must lie in (0, 1) and atol={atol!r} be > 0"
            raise ValueError(msg)
        self.rtol, self.atol = float(rtol), float(atol)

    def _advance(self, z, t, t_end, dt, steps_left):
        return disc.ros2_advance(
            z,
            t,
            t_end,
            dt,
            self.pde.coef,
            self.rtol,
            self.atol,
            self.steady_tol,
            self.dt_min,
            self.dt_max,
            steps_left,
        )


#: factorisations a stage started from a secant prediction may take before the
#: prediction is undone
PREDICTED_STAGE_BUDGET = 40


def continuation_stages(S: float, start: float = 3.0, ratio: float = 3.0) -> list:
    """Values of the compaction steepness S for the ptc continuation.

    A geometric sequence from ``start`` to ``S`` (included) whose ratio is at
    most ``ratio``; just ``[S]`` if S <= ``start``.
    """
    if not (start > 0 and ratio > 1):
        msg = f"start={start!r} must be > 0 and ratio={ratio!r} > 1"
        raise ValueError(msg)
    if S <= start:
        return [float(S)]
    count = math.ceil(math.log(S / start) / math.log(ratio) - 1e-9)
    q = (S / start) ** (1.0 / count)
    return [start * q**i for i in range(count)] + [float(S)]


class PseudoTransientSolver(_CompiledSolverBase):
    """Pseudo-transient continuation: fastest to the steady state, path not accurate.

    Each stage runs :func:`granpde.discretization.ptc_advance` (linearly
    implicit Euler with a line search, switched evolution relaxation towards
    Newton). The steep compaction step h(phi) is reached by continuation in S
    (:func:`continuation_stages`): each stage but the last stops at the
    relative residual ``stage_tol`` and hands its state, extrapolated by a
    damped secant predictor from the two stages before, to the next; the last
    uses the true S and ``steady_tol``. All stages run on the same grid, so the
    mean of phi is conserved throughout and the result is the discrete steady
    state of the given parameters.

    If a stage fails (no step keeps phi > 0, non-finite values) or all stages
    together need more than ``ptc_budget`` factorisations, the solver falls
    back to the time-accurate ROS2 (:func:`granpde.discretization.ros2_advance`,
    rtol 1e-3, atol 1e-8) from the initial state: never less robust than
    ``"ros2"`` beyond that budget. ``info["steps"]`` and ``info["rejected"]``
    count every factorisation (all stages and the fallback);
    ``info["fallback"]`` is 1 if the fallback ran.

    Args:
        pde: the PDE.
        continuation_start: S of the first stage (no continuation if the
            problem's S is not larger).
        continuation_ratio: largest ratio of S between consecutive stages.
        stage_tol: relative residual that ends an intermediate stage.
        log_phi: take decreases of phi in ln(phi) (keeps dilute layers positive).
        ptc_budget: factorisations allowed to the continuation before the fallback.
        secant: weight of the secant predictor between stages (0: none; the
            stage restarts from the unpredicted state if a predicted one fails
            or needs more than :data:`PREDICTED_STAGE_BUDGET` factorisations).
        **kwargs: see :class:`BandedRosenbrockSolver` (steady_tol, dt_min, ...).
    """

    name = "ptc"
    #: the stages keep state between kernel calls: no chunk budget from the
    #: stepper (a stage takes milliseconds); the ROS2 fallback returns after
    #: each chunk and is resumed by the stepper
    CHUNK_STEPS = None

    def __init__(
        self,
        pde,
        *,
        continuation_start: float = 3.0,
        continuation_ratio: float = 3.0,
        stage_tol: float = 0.3,
        log_phi: bool = True,
        ptc_budget: int = 300,
        secant: float = 0.5,
        **kwargs,
    ):
        super().__init__(pde, **kwargs)
        if not 0 < stage_tol < 1:
            msg = f"stage_tol={stage_tol!r} must lie in (0, 1)"
            raise ValueError(msg)
        if not (math.isfinite(secant) and 0 <= secant <= 1):
            msg = f"secant={secant!r} must lie in [0, 1]"
            raise ValueError(msg)
        if int(ptc_budget) < 1:
            msg = f"ptc_budget={ptc_budget!r} must be a positive integer"
            raise ValueError(msg)
        self.stages = continuation_stages(
            pde.params.S, continuation_start, continuation_ratio
        )
        self.stage_tol = float(stage_tol)
        self.log_phi = bool(log_phi)
        self.ptc_budget = int(ptc_budget)
        self.secant = float(secant)
        self._stage = 0
        self._z0 = None
        self._solutions: list = []
        self._retry = None

    def time_scale(self) -> float:
        """Sedimentation time 1 / (mobility N G): the first pseudo-time step."""
        p = self.pde.params
        return 1.0 / (self.pde.mobility * p.N * p.G)

    def make_stepper(self, state, dt: float | None = None):
        stepper = super().make_stepper(state, dt)
        self._stage = 0
        self._z0 = state_to_z(state.data)
        self._solutions = []
        self._retry = None
        self.info["dt"] = max(self.info["dt"], self.time_scale())
        self.info["stages"] = len(self.stages)
        self.info["fallback"] = 0
        return stepper

    def _predict(self, z) -> None:
        """Damped secant predictor from the last two stage solutions, into z.

        The stages are equally spaced in ln S, so the secant step is the last
        change of the solution times ``secant``: linear in U, in ln(phi) for
        phi (which stays positive), rescaled to the mass of the last solution.
        """
        a, b = self._solutions
        w = self.secant
        pred = b.copy()
        pred[1::2] += w * (b[1::2] - a[1::2])
        pred[0::2] *= (b[0::2] / a[0::2]) ** w
        pred[0::2] *= b[0::2].sum() / pred[0::2].sum()
        if np.all(np.isfinite(pred)) and np.all(pred[0::2] > 0):
            z[:] = pred

    def _next_stage(self, z) -> None:
        """Move on to the next stage from the solution z (predicted if possible)."""
        self._solutions = [*self._solutions[-1:], z.copy()]
        self._stage += 1
        self._retry = None
        if self.secant > 0 and len(self._solutions) == 2:
            self._retry = z.copy()
            self._predict(z)

    def _advance(self, z, t, t_end, dt, steps_left):
        steps = rejected = 0
        coef = self.pde.coef.copy()
        while not self.info["fallback"]:
            last = self._stage == len(self.stages) - 1
            coef[6] = self.stages[self._stage]
            tol = self.steady_tol if last else max(self.stage_tol, self.steady_tol)
            used = self.info["steps"] + self.info["rejected"] + steps + rejected
            budget = min(steps_left - steps - rejected, self.ptc_budget - used)
            if self._retry is not None:  # a predicted stage gets a short leash
                budget = min(budget, PREDICTED_STAGE_BUDGET)
            out = disc.ptc_advance(
                z,
                t,
                t_end,
                dt,
                coef,
                tol,
                self.dt_min,
                self.dt_max,
                max(budget, 0),
                self.log_phi,
            )
            status, t, dt, s, r, res, where, bad = out
            steps, rejected = steps + s, rejected + r
            if status == disc.REACHED_T_END or (last and status == disc.STEADY):
                return status, t, dt, steps, rejected, res, where, bad
            if status == disc.STEADY:
                self._next_stage(z)
            elif steps + rejected >= steps_left:
                return status, t, dt, steps, rejected, res, where, bad
            elif self._retry is not None:  # the prediction did not pay: undo it
                z[:] = self._retry
                self._retry = None
            else:  # the continuation failed or ran out of budget
                self.info["fallback"] = 1
                z[:] = self._z0
            dt = self.time_scale() if not self.info["fallback"] else 1e-3
        # one chunk of the fallback per call: the stepper resumes it, so that
        # Ctrl-C can stop a long fallback
        out = disc.ros2_advance(
            z,
            t,
            t_end,
            dt,
            self.pde.coef,
            1e-3,
            1e-8,
            self.steady_tol,
            self.dt_min,
            self.dt_max,
            min(steps_left - steps - rejected, _CHUNK),
        )
        status, t, dt, s, r, res, where, bad = out
        return status, t, dt, steps + s, rejected + r, res, where, bad


#: granpde's compiled py-pde solvers, by ``method`` name
METHODS = {"ros2": BandedRosenbrockSolver, "ptc": PseudoTransientSolver}


def make_solver(pde: GranularFlowPDE, settings: RelaxSettings) -> SolverBase:
    """The py-pde solver that ``settings.method`` names, configured from
    ``settings`` (only the options that apply to the method)."""
    if settings.method.startswith("py-pde:"):
        options = {"backend": "numba", **settings.solver_kwargs}
        name = settings.method.split(":", 1)[1]
        return SolverBase.from_name(name, pde=pde, **options)
    options = {"steady_tol": settings.tol, "max_steps": settings.max_steps}
    if settings.method == "ros2":
        options.update(rtol=settings.rtol, atol=settings.atol)
    try:
        return METHODS[settings.method](pde, **options, **settings.solver_kwargs)
    except TypeError as err:
        msg = f"solver_options for method {settings.method!r}: {err}"
        raise ValueError(msg) from err
