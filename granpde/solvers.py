"""granpde's compiled py-pde solvers: ROS2 and pseudo-transient continuation.

* :class:`BandedRosenbrockSolver` (``"ros2"``): adaptive L-stable Rosenbrock,
  time-accurate; the default for watching a relaxation.
* :class:`PseudoTransientSolver` (``"ptc"``): pseudo-transient continuation
  with a continuation in the compaction steepness S
  (:func:`continuation_stages`), fastest to the steady state.

Both are registered with py-pde by their ``name``; :data:`METHODS` maps
granpde's ``method`` names to them and :func:`make_solver` builds the solver a
:class:`~granpde.settings.RelaxSettings` names, py-pde's own ones included.
"""

from __future__ import annotations

import math

import numpy as np
from pde.solvers.base import SolverBase

from .grid import state_to_z
from .integrators import REACHED_T_END, STEADY, ptc_advance, ros2_advance
from .pde import GranularFlowPDE
from .settings import RelaxSettings
from .solver_base import CompiledSolverBase

__all__ = [
    "BandedRosenbrockSolver",
    "PseudoTransientSolver",
    "PREDICTED_STAGE_BUDGET",
    "METHODS",
    "continuation_stages",
    "make_solver",
]


class BandedRosenbrockSolver(CompiledSolverBase):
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
        return ros2_advance(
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


class PseudoTransientSolver(CompiledSolverBase):
    """Pseudo-transient continuation: fastest to the steady state, path not accurate.

    Each stage runs :func:`granpde.integrators.ptc_advance` (linearly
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
    back to the time-accurate ROS2 (:func:`granpde.integrators.ros2_advance`,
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
            out = ptc_advance(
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
            if status == REACHED_T_END or (last and status == STEADY):
                return status, t, dt, steps, rejected, res, where, bad
            if status == STEADY:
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
        out = ros2_advance(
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
            min(steps_left - steps - rejected, CompiledSolverBase.CHUNK_STEPS),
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
