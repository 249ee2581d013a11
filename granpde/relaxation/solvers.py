"""granpde's compiled py-pde solvers: ROS2 and pseudo-transient continuation.

* :class:`BandedRosenbrockSolver` (``"ros2"``): adaptive L-stable Rosenbrock,
  time-accurate; the default for watching a relaxation.
* :class:`PseudoTransientSolver` (``"ptc"``): pseudo-transient continuation
  with a continuation in the compaction steepness S
  (:func:`continuation_stages`), fastest to the steady state.

Both are registered with py-pde by their ``name``; :data:`METHODS` maps
granpde's ``method`` names to them and :func:`make_solver` builds the solver a
:class:`~granpde.settings.relax.RelaxSettings` names, py-pde's own ones included.
"""

from __future__ import annotations

import math

import numpy as np
from pde.solvers.base import SolverBase

from ..core.model import I_S
from ..settings.relax import RelaxSettings
from .grid import state_to_z
from .integrators import REACHED_T_END, STEADY, ptc_advance, ros2_advance
from .pde import GranularFlowPDE
from .solver_base import CompiledSolverBase

__all__ = [
    "BandedRosenbrockSolver",
    "PseudoTransientSolver",
    "METHODS",
    "continuation_stages",
    "make_solver",
]


class BandedRosenbrockSolver(CompiledSolverBase):
    """Adaptive L-stable Rosenbrock (ROS2) with a banded Jacobian.

    Time-accurate to ``rtol``: the default for watching a relaxation.
    """

    name = "ros2"

    def __init__(self, pde, settings: RelaxSettings | None = None):
        super().__init__(pde, settings)
        self.rtol, self.atol = self.settings.rtol, self.settings.atol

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


def continuation_stages(S: float, start: float, ratio: float) -> list:
    """Values of the compaction steepness S for the ptc continuation.

    A geometric sequence from ``start`` to ``S`` (included) whose ratio is at
    most ``ratio``; just ``[S]`` if S <= ``start``. ``start`` and ``ratio`` are
    the settings ``continuation_start`` and ``continuation_ratio``.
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

    Each stage runs :func:`granpde.relaxation.integrators.ptc_advance` (linearly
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
    back to the time-accurate ROS2 (:func:`granpde.relaxation.integrators.ros2_advance`,
    with the settings' ``dt``, ``rtol`` and ``atol``) from the initial state:
    never less robust than ``"ros2"`` beyond that budget. ``info["steps"]``
    and ``info["rejected"]`` count every factorisation (all stages and the
    fallback); ``info["fallback"]`` is 1 if the fallback ran.

    Args:
        pde: the PDE.
        settings: the relaxation settings; the ptc knobs are their fields
            ``continuation_start``, ``continuation_ratio``, ``stage_tol``,
            ``log_phi``, ``ptc_budget``, ``secant`` (0: no predictor; a
            predicted stage that fails or needs more than
            ``predicted_stage_budget`` factorisations restarts unpredicted) and
            ``ser_growth``, ``ptc_accept``, ``ptc_halvings`` (the line search).
    """

    name = "ptc"
    #: the stages keep state between kernel calls: no chunk budget from the
    #: stepper (a stage takes milliseconds); the ROS2 fallback returns after
    #: each chunk and is resumed by the stepper
    CHUNK_STEPS = None

    def __init__(self, pde, settings: RelaxSettings | None = None):
        super().__init__(pde, settings)
        s = self.settings
        self.stages = continuation_stages(
            pde.params.S, s.continuation_start, s.continuation_ratio
        )
        self.stage_tol, self.log_phi = s.stage_tol, s.log_phi
        self.ptc_budget, self.secant = s.ptc_budget, s.secant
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
            coef[I_S] = self.stages[self._stage]
            tol = self.steady_tol if last else max(self.stage_tol, self.steady_tol)
            used = self.info["steps"] + self.info["rejected"] + steps + rejected
            budget = min(steps_left - steps - rejected, self.ptc_budget - used)
            if self._retry is not None:  # a predicted stage gets a short leash
                budget = min(budget, self.settings.predicted_stage_budget)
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
                self.settings.ser_growth,
                self.settings.ptc_accept,
                self.settings.ptc_halvings,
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
            dt = self.time_scale() if not self.info["fallback"] else self.settings.dt
        # one chunk of the fallback per call: the stepper resumes it, so that
        # Ctrl-C can stop a long fallback
        out = ros2_advance(
            z,
            t,
            t_end,
            dt,
            self.pde.coef,
            self.settings.rtol,
            self.settings.atol,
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
    """The py-pde solver that ``settings.resolved_method`` names, configured
    from ``settings``: granpde's take the settings object, py-pde's own
    (``"py-pde:NAME"``, looked up in py-pde's registry) their
    ``solver_options``."""
    method = settings.resolved_method
    if method.startswith("py-pde:"):
        options = {"backend": "numba", **settings.solver_kwargs}
        return SolverBase.from_name(method[7:], pde=pde, **options)
    return METHODS[method](pde, settings)
