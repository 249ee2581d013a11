"""relax: evolve the flow from a uniform state to its steady state with py-pde.

The physics is :mod:`granpde.model`, the discretisation
:mod:`granpde.discretization`, the py-pde PDE and solvers :mod:`granpde.pde`.
This module runs them: frames at geometric times, progress, NetCDF output and
the Dataset the user gets back.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr
from pde import Controller
from pde.trackers.base import TrackerBase
from pde.trackers.interrupts import GeometricInterrupts, RealtimeInterrupts

from .params import Params
from .pde import (
    BandedRosenbrockSolver,
    GranularFlowPDE,
    PseudoTransientSolver,
    RelaxationError,
    SteadyStateReached,
    make_grid,
    make_state,
)
from .storage import TrajectoryWriter, derived_fields, param_attrs, var_attrs

__all__ = ["relax", "RelaxationError", "METHODS"]

#: granpde's compiled py-pde solvers, by ``method`` name
METHODS = {"ros2": BandedRosenbrockSolver, "ptc": PseudoTransientSolver}


class FrameTracker(TrackerBase):
    """Stores the state at geometric times into a :class:`TrajectoryWriter`."""

    def __init__(
        self, writer: TrajectoryWriter, pde: GranularFlowPDE, interrupts, max_frames
    ):
        super().__init__(interrupts=interrupts)
        self.writer, self.pde, self.max_frames = writer, pde, max_frames

    def handle(self, state, t: float) -> None:
        if len(self.writer.times) < self.max_frames - 1:  # keep room for the last frame
            store_frame(self.writer, self.pde, state, t)


class ProgressBarTracker(TrackerBase):
    """tqdm bar: the residual's decay, in decades, towards the steady tolerance."""

    def __init__(self, pde: GranularFlowPDE, solver, steady_tol: float):
        super().__init__(interrupts=RealtimeInterrupts(0.2, dt_initial=1e-3))
        from tqdm.auto import tqdm

        self.pde, self.solver, self.tol = pde, solver, steady_tol
        self.bar = tqdm(total=100, unit="%", desc="relax", leave=False, file=sys.stderr)
        self.res0 = None

    def handle(self, state, t: float) -> None:
        res = self.pde.residual(state)[0]
        if self.res0 is None:
            self.res0 = max(res, self.tol * 10)
        frac = math.log(self.res0 / max(res, self.tol)) / math.log(self.res0 / self.tol)
        self.bar.n = int(100 * min(max(frac, 0.0), 1.0))
        self.bar.set_postfix(t=f"{t:.3g}", residual=f"{res:.2e}", refresh=False)
        self.bar.refresh()

    def finalize(self, info=None) -> None:
        self.bar.close()


class GuardTracker(TrackerBase):
    """For py-pde's own solvers: stop at steady state, fail loudly on blow-up.

    granpde's compiled solvers check every step themselves; py-pde's solvers are
    checked at this tracker's interrupts (``check_every`` in time).
    """

    def __init__(self, pde: GranularFlowPDE, solver, steady_tol: float, check_every):
        super().__init__(interrupts=check_every)
        self.pde, self.solver, self.tol = pde, solver, steady_tol

    def handle(self, state, t: float) -> None:
        self.solver.info["t"] = t
        check_state(state, t)
        res = self.pde.residual(state)[0]
        self.solver.info["residual"] = res
        if res < self.tol:
            msg = f"steady state: residual {res:.3g} < {self.tol:g}"
            raise SteadyStateReached(msg)


def check_state(state, t: float) -> None:
    """Raise :class:`RelaxationError` if the state is non-finite or phi <= 0."""
    data = state.data
    bad = ~np.isfinite(data)
    n = data.shape[1]
    y_c = -1.0 + (np.arange(n) + 0.5) * 2.0 / n
    if bad.any():
        qty, j = ("phi", 0) if bad[0].any() else ("U", 1)
        i = int(np.argmax(bad[j]))
        y = y_c[i] if j == 0 else -1.0 + i * 2.0 / n
        raise RelaxationError("blow-up", t, y, qty, "non-finite value")
    if (data[0] <= 0).any():
        i = int(np.argmin(data[0]))
        raise RelaxationError(
            "blow-up", t, y_c[i], "phi", f"phi = {data[0, i]:.3g} <= 0 (left [0, 1])"
        )


def store_frame(
    writer: TrajectoryWriter, pde: GranularFlowPDE, state, t: float
) -> None:
    """Append the current state (phi at cells, U at all n + 1 faces) as a frame."""
    check_state(state, t)
    U_faces = np.append(state.data[1], 0.0)
    writer.append(t, state.data[0], U_faces, pde.residual(state)[0])


def _initial_state(grid, params: Params, initial) -> object:
    state = make_state(grid, params)
    if initial is None:
        return state
    if isinstance(initial, xr.Dataset):
        phi0 = (
            initial["phi"].isel(t=-1) if "t" in initial["phi"].dims else initial["phi"]
        )
        U0 = initial["U"].isel(t=-1) if "t" in initial["U"].dims else initial["U"]
        y_phi = phi0[phi0.dims[0]].values
        y_U = U0[U0.dims[0]].values
        phi0, U0 = phi0.values, U0.values
    else:
        try:
            phi0, U0 = (np.asarray(a, dtype=float) for a in initial)
        except (TypeError, ValueError) as err:
            msg = "initial must be a Dataset or a pair (phi at cells, U at faces)"
            raise TypeError(msg) from err
        y_phi = np.linspace(-1, 1, phi0.size + 1)[:-1] + 1.0 / phi0.size
        y_U = np.linspace(-1, 1, U0.size)
    if not (np.all(np.isfinite(phi0)) and np.all(phi0 > 0) and np.all(np.isfinite(U0))):
        msg = "initial state must be finite with phi > 0"
        raise ValueError(msg)
    n = grid.shape[0]
    y_c = grid.axes_coords[0]
    y_f = np.linspace(-1.0, 1.0, n + 1)
    phi = np.interp(y_c, y_phi, phi0)
    # the relaxation conserves the mean: start from the requested N exactly
    phi *= params.N / phi.mean()
    state.data[0] = phi
    state.data[1] = np.interp(y_f[:-1], y_U, U0)
    state.data[1, 0] = 0.0
    return state


def relax(
    params: Params | None = None,
    *,
    n: int = 256,
    method: str = "ros2",
    tol: float = 1e-8,
    rtol: float = 1e-3,
    atol: float = 1e-8,
    t_max: float = 1e12,
    dt: float = 1e-3,
    max_steps: int = 1_000_000,
    mobility: float = 1.0,
    initial=None,
    frames_per_decade: float = 10.0,
    t_first: float = 1e-2,
    max_frames: int = 200,
    keep_trajectory: bool = True,
    out: str | Path | None = None,
    overwrite: bool = False,
    flush_interval: float = 1.0,
    progress: bool | None = None,
    solver_options: dict | None = None,
    check_every=0.1,
    trackers: list | None = None,
) -> xr.Dataset:
    """Relax the flow from a uniform state (or ``initial``) to its steady state.

    Args:
        params: model parameters (default: the figures' base case).
        n: number of cells across the gap.
        method: ``"ros2"`` (adaptive L-stable Rosenbrock, time-accurate to
            ``rtol``; the default), ``"ptc"`` (pseudo-transient continuation,
            the fastest way to the steady state; its path is not a trajectory),
            or ``"py-pde:NAME"`` for one of py-pde's own solvers (for comparison;
            checked for steady state and blow-up every ``check_every``).
        tol: stop when the relative residual of both balances is below this.
        rtol, atol: error tolerances of the ``ros2`` time stepping.
        t_max: give up (``RelaxationError``) if not steady by this time.
        dt: first time step.
        max_steps: give up after this many steps.
        mobility: scale of the particle mobility m(phi) = mobility * phi.
        initial: start state: a Dataset (a previous run's last frame, or a steady
            solution) or a pair (phi at cell centres, U at faces). Interpolated
            onto the grid; phi is rescaled to the mean N.
        frames_per_decade, t_first, max_frames: frames are stored at t = 0, then
            at t_first * 10**(i / frames_per_decade), at most ``max_frames``
            including the final (steady) frame.
        keep_trajectory: store only the final frame if False.
        out: NetCDF file to write (frames are flushed while the run goes).
        overwrite: replace ``out`` if it exists (refused otherwise, before any work).
        flush_interval: seconds between flushes of ``out``.
        progress: show a tqdm bar (default: when stderr is a terminal).
        solver_options: extra keywords for the solver class (for ``py-pde:NAME``
            methods, e.g. ``{"adaptive": True, "tolerance": 1e-6}``).
        check_every: for ``py-pde:NAME`` methods, when to check for steady
            state and blow-up: a time interval, or any py-pde interrupt
            specification (e.g. ``GeometricInterrupts(0.01, 2)``; keep it coarse
            for ``py-pde:scipy``, which restarts ``solve_ivp`` at each check).
        trackers: extra py-pde trackers (e.g. a live plot); they see the state
            only after granpde's guards have checked it.

    Returns:
        Dataset with dimension ``t`` (stored frames): ``U(t, y_face)`` at the
        n + 1 cell faces, ``phi(t, y)`` at the n cell centres, ``residual(t)``,
        and for the last frame ``dU_dy``, ``viscosity``, ``tau``, ``Tyy``,
        ``N1``, ``N2``, ``h`` at the cell centres. ``attrs`` hold every
        parameter, n, the solver and its tolerances, the final residual,
        ``converged`` (1), steps and wall time.

    Raises:
        RelaxationError: blow-up, NaN, phi <= 0 or no convergence; the message
            gives time, place and quantity; ``err.partial`` holds the frames
            stored so far (also written to ``out``, marked ``converged = 0``).
    """
    p = Params() if params is None else params
    if not isinstance(p, Params):
        msg = f"params must be a granpde.Params, got {type(p).__name__}"
        raise TypeError(msg)
    pypde_method = method.startswith("py-pde:")
    if not pypde_method and method not in METHODS:
        msg = (
            f"method={method!r} is not one of {sorted(METHODS)} or 'py-pde:NAME' "
            "(a py-pde solver, e.g. 'py-pde:explicit', 'py-pde:scipy')"
        )
        raise ValueError(msg)
    for name, value in (
        ("t_max", t_max),
        ("dt", dt),
        ("t_first", t_first),
        ("frames_per_decade", frames_per_decade),
    ):
        if not (math.isfinite(value) and value > 0):
            msg = f"{name}={value!r} must be a positive number"
            raise ValueError(msg)
    if int(max_frames) < 2:
        msg = f"max_frames={max_frames!r} must be at least 2"
        raise ValueError(msg)

    grid = make_grid(n)
    writer = TrajectoryWriter(out, overwrite=overwrite, flush_interval=flush_interval)
    eq = GranularFlowPDE(p, mobility=mobility)
    state = _initial_state(grid, p, initial)
    if pypde_method:
        from pde.solvers.base import SolverBase

        options = dict(solver_options or {})
        options.setdefault("backend", "numba")
        solver = SolverBase.from_name(method.split(":", 1)[1], pde=eq, **options)
    else:
        options = {"steady_tol": tol, "max_steps": max_steps, **(solver_options or {})}
        if method == "ros2":
            options.update(rtol=rtol, atol=atol)
        solver = METHODS[method](eq, **options)
    settings = {
        "n": int(n),
        "solver": f"granpde.{type(solver).__name__} (py-pde {method})",
        "method": method,
        "steady_tol": tol,
        "rtol": rtol if method == "ros2" else math.nan,
        "atol": atol if method == "ros2" else math.nan,
        "mobility": eq.mobility,
        "t_max": t_max,
    }
    writer.make_dataset = lambda w: _trajectory_dataset(w, p, n, settings, eq, None)

    # the guard runs first, so that no tracker ever sees a blown-up state
    extra_trackers = list(trackers or [])
    trackers: list[TrackerBase] = []
    if pypde_method:
        trackers.append(GuardTracker(eq, solver, tol, check_every))
    if keep_trajectory:
        factor = 10.0 ** (1.0 / frames_per_decade)
        trackers.append(
            FrameTracker(writer, eq, GeometricInterrupts(t_first, factor), max_frames)
        )
        store_frame(writer, eq, state, 0.0)
    if progress is None:
        progress = sys.stderr.isatty()
    if progress:
        trackers.append(ProgressBarTracker(eq, solver, tol))
    trackers.extend(extra_trackers)

    controller = Controller(solver, t_range=(0.0, t_max), tracker=trackers)
    start = time.perf_counter()
    try:
        state = controller.run(state, dt=dt)
        steady = controller.info.get("stop_reason", "").startswith("steady state")
        if not steady:
            res = solver.info.get("residual", math.nan)
            raise RelaxationError(
                "no convergence",
                t_max,
                None,
                "residual",
                f"not steady by t_max={t_max:g}: residual {res:.3g} >= tol {tol:g}",
            )
    except RelaxationError as err:
        settings.update(_diagnostics(solver, time.perf_counter() - start, converged=0))
        settings["failure"] = str(err)
        err.partial = _trajectory_dataset(writer, p, n, settings, eq, None)
        writer.flush(err.partial)
        raise
    finally:
        for tracker in trackers:
            if isinstance(tracker, ProgressBarTracker):
                tracker.bar.close()
    t_final = float(solver.info["t"])
    if not keep_trajectory:
        (
            writer.times.clear(),
            writer.phi.clear(),
            writer.U.clear(),
            writer.residual.clear(),
        )
    store_frame(writer, eq, state, t_final)
    settings.update(_diagnostics(solver, time.perf_counter() - start, converged=1))
    settings["compile_time"] = _compile_time(controller)
    ds = _trajectory_dataset(writer, p, n, settings, eq, state)
    writer.flush(ds)
    return ds


def _diagnostics(solver, wall_time: float, converged: int) -> dict:
    return {
        "converged": converged,
        "final_residual": float(solver.info.get("residual", math.nan)),
        "t_final": float(solver.info.get("t", math.nan)),
        "steps": int(solver.info.get("steps", 0)),
        "rejected_steps": int(solver.info.get("rejected", 0)),
        "wall_time": wall_time,
    }


def _compile_time(controller) -> float:
    """Seconds py-pde spent building the stepper (compiling, for its own solvers)."""
    return float(controller.info.get("profiler", {}).get("compilation", 0.0))


def _trajectory_dataset(writer, p, n, settings, eq, final_state) -> xr.Dataset:
    dy = 2.0 / n
    y = -1.0 + (np.arange(n) + 0.5) * dy
    y_face = np.linspace(-1.0, 1.0, n + 1)
    coords = {
        "t": ("t", np.array(writer.times), var_attrs("t")),
        "y": ("y", y, var_attrs("y")),
        "y_face": ("y_face", y_face, var_attrs("y_face")),
    }
    data = {
        "U": (("t", "y_face"), np.array(writer.U).reshape(-1, n + 1), var_attrs("U")),
        "phi": (("t", "y"), np.array(writer.phi).reshape(-1, n), var_attrs("phi")),
        "residual": ("t", np.array(writer.residual), var_attrs("residual")),
    }
    if final_state is not None:
        U_f = np.append(final_state.data[1], 0.0)
        phi = final_state.data[0]
        w = np.diff(U_f) / dy
        data["dU_dy"] = ("y", w, var_attrs("dU_dy"))
        for name, v in derived_fields(p, w, phi).items():
            data[name] = ("y", v, var_attrs(name))
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(param_attrs(p))
    ds.attrs.update(settings)
    ds.attrs.setdefault("converged", 0)
    return ds
