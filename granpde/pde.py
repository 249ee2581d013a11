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


class RelaxationError(RuntimeError):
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


class _CompiledSolverBase(SolverBase):
    """py-pde solver that runs a compiled granpde kernel between interrupts.

    The stepper is plain Python around kernels compiled once per process, so a
    new solve (a new parameter set) costs no compilation. The kernels run at
    most :attr:`CHUNK_STEPS` steps per call, so that Python regains control
    often enough for Ctrl-C to stop a long run at once.
    """

    #: steps per kernel call (a few ms at n = 256)
    CHUNK_STEPS = 64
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
                budget = min(left, self.CHUNK_STEPS)
                out = self._advance(z, t, t_end, self.info["dt"], budget)
                status, t, dt_next, steps, rejected, res, where, bad = out
                self.info["steps"] += steps
                self.info["rejected"] += rejected
                self.info["dt"] = dt_next
                self.info["residual"] = res
                self.info["t"] = t
                if not (status == disc.FAIL_MAX_STEPS and budget < left):
                    break
                # a chunk ended: back in Python, where Ctrl-C can stop the run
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


class PseudoTransientSolver(_CompiledSolverBase):
    """Pseudo-transient continuation: fastest to the steady state, path not accurate."""

    name = "ptc"

    def _advance(self, z, t, t_end, dt, steps_left):
        return disc.ptc_advance(
            z,
            t,
            t_end,
            dt,
            self.pde.coef,
            self.steady_tol,
            self.dt_min,
            self.dt_max,
            steps_left,
        )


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
    return METHODS[settings.method](pde, **options)
