"""The base of granpde's compiled py-pde solvers.

:class:`CompiledSolverBase` is a py-pde solver whose stepper is plain Python
around a compiled time integrator of :mod:`granpde.relaxation.integrators`, called in
chunks of :attr:`~CompiledSolverBase.CHUNK_STEPS` steps so that Ctrl-C
(:class:`granpde.core.interrupt.DeferredInterrupt`) stops a long run at once. It
turns the integrators' status codes into py-pde's end of a simulation
(:class:`SteadyStateReached`) or a :class:`~granpde.core.errors.RelaxationError`.
The two solvers, ``"ros2"`` and ``"ptc"``, are in :mod:`granpde.relaxation.solvers`.
"""

from __future__ import annotations

import logging
import math

from pde.solvers.base import SolverBase
from pde.trackers.base import FinishedSimulation

from ..core.errors import BLOW_UP, RESIDUAL_STALL, RelaxationError
from ..core.interrupt import DeferredInterrupt
from ..settings.relax import RelaxSettings
from .grid import face_position, state_to_z, unknown_position, z_to_state
from .integrators import (
    FAIL_MAX_STEPS,
    FAIL_NONFINITE,
    FAIL_STEP,
    REACHED_T_END,
    STEADY,
)
from .pde import GranularFlowPDE

__all__ = ["CompiledSolverBase", "SteadyStateReached"]


class SteadyStateReached(FinishedSimulation):
    """Raised by the solvers when both balances are below the steady tolerance."""


class _TrackerTimeFilter(logging.Filter):
    """Drop py-pde's "more time on trackers" warning: our solvers stop by raising
    from the stepper, which py-pde then books as tracker time."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "Spent more time on handling trackers" not in record.getMessage()


_TRACKER_TIME_FILTER = _TrackerTimeFilter()


def _quiet_tracker_time() -> None:
    """Install :class:`_TrackerTimeFilter` on py-pde's controller logger.

    Done when a compiled solver builds its stepper, not at import: the warning
    is only wrong for these solvers, and importing granpde leaves py-pde's
    logging alone. ``addFilter`` ignores a filter already installed.
    """
    logging.getLogger("pde.solvers.controller").addFilter(_TRACKER_TIME_FILTER)


class CompiledSolverBase(SolverBase):
    """py-pde solver that runs a compiled granpde kernel between interrupts.

    The stepper is plain Python around kernels compiled once per process, so a
    new solve (a new parameter set) costs no compilation. The kernels run at
    most :attr:`CHUNK_STEPS` steps per call, so that Python regains control
    often enough for Ctrl-C to stop a long run at once.
    """

    #: steps per kernel call (a few ms at n = 256)
    CHUNK_STEPS: int | None = 64
    #: set by :class:`DeferredInterrupt` while Ctrl-C is deferred
    interrupt: DeferredInterrupt | None = None

    def __init__(self, pde: GranularFlowPDE, settings: RelaxSettings | None = None):
        """
        Args:
            pde: the PDE.
            settings: the relaxation settings (default: ``RelaxSettings`` of
                this solver's method); every number the solver uses comes from
                them (``tol`` is the steady tolerance).

        Raises:
            TypeError: ``settings`` is not a RelaxSettings.
            ValueError: ``settings`` are for another method.
        """
        super().__init__(pde, backend="numba")
        if settings is None:
            settings = RelaxSettings(method=self.name)
        if not isinstance(settings, RelaxSettings):
            kind = type(settings).__name__
            msg = f"settings must be a granpde.RelaxSettings, got {kind}"
            raise TypeError(msg)
        if settings.resolved_method != self.name:
            msg = (
                f"{type(self).__name__} runs method {self.name!r}, but the settings "
                f"are for {settings.resolved_method!r}"
            )
            raise ValueError(msg)
        self.settings = settings
        self.steady_tol = settings.tol
        self.dt_min, self.dt_max = settings.dt_min, settings.dt_max
        self.max_steps = settings.max_steps

    def _advance(self, z, t, t_end, dt, steps_left):
        raise NotImplementedError

    def make_stepper(self, state, dt: float | None = None):
        _quiet_tracker_time()
        self.info.update(steps=0, rejected=0, dt_adaptive=True, stochastic=False)
        self.info["dt"] = float(dt if dt is not None else self.settings.dt)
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
                if not (status == FAIL_MAX_STEPS and used < self.max_steps):
                    break
                # a kernel call ended early, by its chunk budget: back in
                # Python, where Ctrl-C can stop the run; then resume
                z_to_state(z, state.data)
            if status in (REACHED_T_END, STEADY):
                z_to_state(z, state.data)
            if status == STEADY:
                msg = f"steady state: residual {res:.3g} < {self.steady_tol:g}"
                raise SteadyStateReached(msg)
            if status == FAIL_STEP:
                if bad >= 0:
                    qty = "phi" if bad % 2 == 0 else "U"
                    detail = "no time step keeps phi > 0 and finite"
                    y = unknown_position(bad, n)
                else:
                    qty, detail, y = "time step", "error control failed", None
                raise RelaxationError(
                    BLOW_UP,
                    t,
                    y,
                    qty,
                    f"{detail} (dt={dt_next:.3g} < {self.dt_min:g})",
                )
            if status == FAIL_NONFINITE:
                raise RelaxationError(
                    BLOW_UP, t, None, "residual", "non-finite balance (NaN)"
                )
            if status == FAIL_MAX_STEPS:
                raise RelaxationError(
                    RESIDUAL_STALL,
                    t,
                    face_position(where, n),
                    "residual",
                    f"{self.max_steps} steps taken, residual still {res:.3g}",
                )
            return t

        return stepper
