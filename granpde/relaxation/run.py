"""relax: evolve the flow from a uniform state to its steady state with py-pde.

The physics is :mod:`granpde.core.model`, the discretisation
:mod:`granpde.relaxation.discretization`, the py-pde PDE
:mod:`granpde.relaxation.pde` and solvers :mod:`granpde.relaxation.solvers`,
the frames and NetCDF output
:class:`granpde.relaxation.trackers.TrajectoryTracker`. This module puts them
together and returns the Dataset the user gets back.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr
from pde import Controller
from pde.solvers.base import ConvergenceError
from pde.trackers.interrupts import GeometricInterrupts
from scipy.interpolate import PchipInterpolator

from ..core.checks import check_relax
from ..core.errors import (
    CONVERGED,
    PHI_OUTSIDE,
    RESIDUAL_STALL,
    RelaxationError,
    RelaxationInterrupted,
)
from ..core.interrupt import DeferredInterrupt
from ..core.params import Params, check_physical
from ..io.netcdf import last_frame, param_attrs
from ..settings.relax import RelaxSettings
from . import grid
from .pde import GranularFlowPDE
from .solvers import make_solver
from .trackers import (
    GuardTracker,
    ProgressBarTracker,
    TrajectoryTracker,
    check_state,
    make_interrupts,
)

__all__ = ["relax", "final_state"]


def initial_state(n: int, params: Params, initial=None):
    """The start state on ``n`` cells: uniform (U = 0, phi = N), or ``initial``
    interpolated onto the grid with phi rescaled to the mean N.

    Args:
        n: number of cells.
        params: the parameters (their N).
        initial: None, a Dataset (a relaxation's last frame or a steady
            solution), or a pair (phi at cell centres, U at faces).

    Raises:
        TypeError, ValueError: ``initial`` is not usable; the message says why.
    """
    state = grid.make_state(grid.make_grid(n), params)
    if initial is None:
        return state
    if isinstance(initial, xr.Dataset):
        phi0, U0 = last_frame(initial, "phi"), last_frame(initial, "U")
        y_phi, y_U = phi0[phi0.dims[0]].values, U0[U0.dims[0]].values
        phi0, U0 = phi0.values, U0.values
    else:
        try:
            phi0, U0 = (np.asarray(a, dtype=float) for a in initial)
        except (TypeError, ValueError) as err:
            msg = "initial must be a Dataset or a pair (phi at cells, U at faces)"
            raise TypeError(msg) from err
        if phi0.ndim != 1 or U0.ndim != 1 or phi0.size < 2 or U0.size < 2:
            msg = (
                "initial: phi and U must be 1D arrays of at least 2 values, got "
                f"shapes {phi0.shape} and {U0.shape}"
            )
            raise ValueError(msg)
        y_phi, y_U = grid.cell_centres(phi0.size), np.linspace(-1, 1, U0.size)
    if not (np.all(np.isfinite(phi0)) and np.all(phi0 > 0) and np.all(np.isfinite(U0))):
        msg = "initial state must be finite with phi > 0"
        raise ValueError(msg)
    phi = _transfer(grid.cell_centres(n), y_phi, phi0)
    # the relaxation conserves the mean: start from the requested N exactly
    state.data[0] = phi * (params.N / phi.mean())
    state.data[1] = _transfer(grid.faces(n)[:-1], y_U, U0)
    state.data[1, 0] = 0.0
    return state


def _transfer(x_new: np.ndarray, x: np.ndarray, values: np.ndarray) -> np.ndarray:
    """values at x_new by monotone cubic (PCHIP) interpolation, constant
    beyond the ends (as np.interp); np.interp where x is not increasing.

    Why not linear: a steady solution's Gauss-Lobatto nodes are up to 0.047
    apart beside phi's corner, and linear interpolation left the start 0.08-0.39
    from steady on the figure cases at n = 64; PCHIP leaves 0.009-0.037 (the
    O(dy^2) of the grid), and, monotone on each interval, keeps phi > 0.
    """
    if x.size < 3 or not np.all(np.diff(x) > 0):
        return np.interp(x_new, x, values)
    spline = PchipInterpolator(x, values, extrapolate=False)
    return spline(np.clip(x_new, x[0], x[-1]))


def _settings(settings: RelaxSettings | None, overrides: dict) -> RelaxSettings:
    # built once: a relax call is ~2 ms (the one coercion: SettingsBase.resolve)
    return RelaxSettings.resolve(settings, "relax", **overrides)


def _trackers(eq, solver, s: RelaxSettings, record, progress, extra) -> list:
    """The guard first, so that no tracker ever sees a blown-up state."""
    trackers = []
    if s.resolved_method.startswith("py-pde:"):
        trackers.append(GuardTracker(eq, solver, s.tol, make_interrupts(s.check_every)))
    if record.keep:
        trackers.append(record)
    if progress is None:
        progress = sys.stderr.isatty()
    if progress:
        trackers.append(ProgressBarTracker(eq, s.tol))
    return trackers + list(extra or [])


def _stop_check(controller, solver, s: RelaxSettings, stop: DeferredInterrupt) -> None:
    """Raise unless the controller stopped at the steady state."""
    info = controller.info
    reason = info.get("stop_reason", "")
    t = float(solver.info.get("t", math.nan))
    if stop.requested or reason == "User interrupted simulation":
        raise RelaxationInterrupted(t, stop.signum)
    if not reason.startswith("steady state"):
        res = solver.info.get("residual", math.nan)
        raise RelaxationError(
            RESIDUAL_STALL,
            t,
            None,
            "residual",
            f"not steady by t_max={s.t_max:g}: residual {res:.3g} >= tol {s.tol:g}",
        )


def _diagnostics(solver, controller, wall_time: float, status: str) -> dict:
    extra = {
        f"ptc_{key}": int(solver.info[key])
        for key in ("stages", "fallback")
        if key in solver.info
    }
    return {
        **extra,
        "status": status,
        "converged": int(status in (CONVERGED, PHI_OUTSIDE)),
        "final_residual": float(solver.info.get("residual", math.nan)),
        "t_final": float(solver.info.get("t", math.nan)),
        "steps": int(solver.info.get("steps", 0)),
        "rejected_steps": int(solver.info.get("rejected", 0)),
        "wall_time": wall_time,
        # seconds py-pde spent building the stepper (compiling, for its solvers)
        "compile_time": float(
            controller.info.get("profiler", {}).get("compilation", 0)
        ),
    }


def relax(
    params: Params | None = None,
    settings: RelaxSettings | None = None,
    *,
    initial=None,
    out: str | Path | None = None,
    overwrite: bool = False,
    progress: bool | None = None,
    trackers: list | None = None,
    **overrides,
) -> xr.Dataset:
    """Relax the flow from a uniform state (or ``initial``) to its steady state.

    Args:
        params: model parameters (default: the figures' base case).
        settings: the relaxation settings (default :class:`RelaxSettings`,
            where every default is set); keywords named like its fields
            override them (``relax(p, n=128, method="ptc")``).
        initial: start state: a Dataset (a previous run's last frame, or a steady
            solution) or a pair (phi at cell centres, U at faces). Interpolated
            onto the grid; phi is rescaled to the mean N.
        out: NetCDF file to write (frames are flushed while the run goes).
        overwrite: replace ``out`` if it exists (refused otherwise, before any work).
        progress: show a tqdm bar (default: when stderr is a terminal).
        trackers: extra py-pde trackers (e.g. a live plot); they see the state
            only after granpde's guards have checked it.
        **overrides: fields of :class:`RelaxSettings`.

    Returns:
        Dataset with dimension ``t`` (stored frames): ``U(t, y_face)`` at the
        n + 1 cell faces, ``phi(t, y)`` at the n cell centres, ``residual(t)``,
        and for the last frame ``dU_dy``, ``viscosity``, ``tau``, ``Tyy``,
        ``N1``, ``N2``, ``h`` at the cell centres. ``attrs`` hold every
        parameter, the settings that apply, ``status`` (the outcome,
        ``"converged"`` or ``"phi leaves [0, 1]"``), the final
        residual, steps, rejected steps and wall time.

    Raises:
        RelaxationError: a blow-up (NaN, phi <= 0) or a residual stall (its
            ``reason``); the message gives time, place and quantity;
            ``err.partial`` holds the frames stored so far (also written to
            ``out``, with ``status`` the outcome, ``"blow-up"`` or
            ``"residual stall"``; if ``out`` existed (``overwrite``), the old
            file stays and they go to ``<stem>.partial<suffix>`` beside it:
            ``err.partial_path`` says where).
        RelaxationInterrupted: Ctrl-C, SIGTERM or SIGHUP (a
            ``KeyboardInterrupt``); ``err.partial`` and ``err.partial_path``
            as above, with ``status = "interrupted"``.
    """
    p = Params.or_default(params)
    s = _settings(settings, overrides)
    check_relax(s.n, s.max_frames if s.keep_trajectory else 1)
    controller, solver, record, state = _set_up(
        p, s, initial, out, overwrite, progress, trackers
    )
    state = _run(controller, solver, s, record, state)
    return record.finish(state, float(solver.info["t"]))


def final_state(params: Params, settings: RelaxSettings) -> np.ndarray:
    """The last state of ``relax(params, settings, progress=False)``, as the
    interleaved unknowns of :func:`granpde.relaxation.grid.state_to_z`, without its
    Dataset: for callers that need only the steady state (the finite-volume
    Newton's start, :func:`granpde.relaxation.fv_steady.steady_state`), to whom the
    Dataset's construction is a third of a ptc relaxation at n = 256.

    The same run and checks as :func:`relax` (the same errors, a failure's
    ``partial`` frames among them); no output file.

    Raises:
        RelaxationError, RelaxationInterrupted: as :func:`relax`.
    """
    controller, solver, record, state = _set_up(
        params, settings, None, None, False, False, None
    )
    state = _run(controller, solver, settings, record, state)
    check_state(state, float(solver.info["t"]))  # as relax's last frame is
    return grid.state_to_z(state.data)


def _set_up(p: Params, s: RelaxSettings, initial, out, overwrite, progress, extra):
    """The controller, the solver, the trajectory tracker and the start state."""
    eq = GranularFlowPDE(p, mobility=s.mobility)
    state = initial_state(s.n, p, initial)
    solver = make_solver(eq, s)
    record = _make_record(eq, p, s, out, overwrite)
    controller = Controller(
        solver,
        t_range=(0.0, s.t_max),
        tracker=_trackers(eq, solver, s, record, progress, extra),
    )
    return controller, solver, record, state


def _make_record(eq, p: Params, s: RelaxSettings, out, overwrite) -> TrajectoryTracker:
    """The trajectory tracker: frames at geometric times, or the final state."""
    interrupts = None
    if s.keep_trajectory:
        interrupts = GeometricInterrupts(s.t_first, 10.0 ** (1.0 / s.frames_per_decade))
    return TrajectoryTracker(
        eq,
        s.n,
        interrupts=interrupts,
        max_frames=s.max_frames,
        path=out,
        overwrite=overwrite,
        flush_interval=s.flush_interval,
        attrs={
            **param_attrs(p),
            "solver": f"granpde ({s.resolved_method})",
            **s.attrs(),
            "status": "running",  # until the run ends
        },
    )


def _implicit_hint(err: Exception, s: RelaxSettings) -> str:
    """py-pde's message and what to change: its implicit steps iterate to a
    fixed point, which converges only while dt times the stiffest rate (the
    diffusion across a cell, growing like n^2) stays below about 1."""
    return (
        f"{err}; {s.resolved_method} solves each step by fixed-point iteration, "
        f"which diverges when dt (here {s.dt:g}) is large against the stiffest "
        f"rate (it grows like n^2; n = {s.n}, cell width {2 / s.n:.3g}): try a "
        "smaller dt, more iterations (solver_options maxiter=...), or granpde's "
        "'ros2' or 'ptc' (Newton steps with banded Jacobians, no such limit)"
    )


def _run(controller, solver, s: RelaxSettings, record, state):
    """Run the controller; the final state (its diagnostics in the record's
    attributes), or the failure with the frames stored so far (written to the
    file, marked failed or interrupted)."""
    start = time.perf_counter()
    ctrl_c = DeferredInterrupt(solver)
    try:
        with ctrl_c:
            try:
                state = controller.run(state, dt=s.dt)
            except ConvergenceError as err:
                # py-pde's implicit and crank-nicolson: the fixed-point iteration
                # of a step failed, a numerical failure like any other
                t = float(solver.info.get("t", math.nan))
                raise RelaxationError(
                    RESIDUAL_STALL, t, None, "implicit step", _implicit_hint(err, s)
                ) from err
        _stop_check(controller, solver, s, ctrl_c)
    except (RelaxationError, RelaxationInterrupted) as err:
        # a failure's status is its outcome (the error's reason); a Ctrl-C is
        # not an outcome
        interrupted = isinstance(err, RelaxationInterrupted)
        status = "interrupted" if interrupted else err.reason
        elapsed = time.perf_counter() - start
        record.attrs.update(_diagnostics(solver, controller, elapsed, status))
        record.attrs["failure"] = str(err)
        err.partial = record.finish()
        err.partial_path = record.placed
        raise
    except BaseException:
        record.discard()  # no outcome to show: the stage goes
        raise
    finally:
        for tracker in controller.trackers.trackers:
            if isinstance(tracker, ProgressBarTracker):
                tracker.bar.close()
    status = check_physical(state.data[0], "relax")
    record.attrs.update(
        _diagnostics(solver, controller, time.perf_counter() - start, status)
    )
    return state
