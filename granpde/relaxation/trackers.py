"""py-pde trackers of a relaxation: guard, trajectory and progress bar.

* :class:`GuardTracker`: for py-pde's own solvers, stops at the steady state
  and fails loudly on blow-up (granpde's compiled solvers check every step
  themselves).
* :class:`TrajectoryTracker`: owns the stored frames (phi at the cells, U at
  every face, residual), builds the trajectory Dataset and flushes it to
  NetCDF while the run goes.
* :class:`ProgressBarTracker`: a tqdm bar of the residual's decay.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from pde.trackers.base import TrackerBase
from pde.trackers.interrupts import (
    ConstantInterrupts,
    GeometricInterrupts,
    RealtimeInterrupts,
)

from ..core.errors import BLOW_UP, DiskFullError, RelaxationError
from ..io.atomic import _temporary, check_output_path, place
from ..io.disk import _disk_full
from ..io.netcdf import derived_fields, var_attrs, write_netcdf
from . import grid
from .pde import GranularFlowPDE
from .solver_base import SteadyStateReached

__all__ = [
    "GuardTracker",
    "TrajectoryTracker",
    "ProgressBarTracker",
    "check_state",
    "make_interrupts",
]


def make_interrupts(spec: float | tuple[float, float]):
    """py-pde interrupts from a settings value: an interval, or (first, factor)."""
    if isinstance(spec, tuple):
        return GeometricInterrupts(spec[0], spec[1])
    return ConstantInterrupts(spec)


def check_state(state, t: float) -> None:
    """Raise :class:`RelaxationError` if the state is non-finite or phi <= 0."""
    data = state.data
    n = data.shape[1]
    bad = ~np.isfinite(data)
    if bad.any():
        j = 0 if bad[0].any() else 1
        i = int(np.argmax(bad[j]))
        y = grid.cell_centres(n)[i] if j == 0 else grid.faces(n)[i]
        raise RelaxationError(BLOW_UP, t, y, ("phi", "U")[j], "non-finite value")
    if (data[0] <= 0).any():
        i = int(np.argmin(data[0]))
        detail = f"phi = {data[0, i]:.3g} <= 0 (left [0, 1])"
        raise RelaxationError(BLOW_UP, t, grid.cell_centres(n)[i], "phi", detail)


class GuardTracker(TrackerBase):
    """Stop py-pde's own solvers at the steady state; fail loudly on blow-up.

    Args:
        pde: the relaxation PDE (its residual is the steady-state measure).
        solver: the py-pde solver (its ``info`` receives t and the residual).
        steady_tol: the steady-state tolerance.
        interrupts: when to check, any py-pde interrupt specification.
    """

    def __init__(self, pde: GranularFlowPDE, solver, steady_tol: float, interrupts):
        super().__init__(interrupts=interrupts)
        self.pde, self.solver, self.tol = pde, solver, steady_tol

    def handle(self, state, t: float) -> None:
        self.solver.info["t"] = t
        check_state(state, t)
        res = self.pde.residual(state)[0]
        self.solver.info["residual"] = res
        if res < self.tol:
            msg = f"steady state: residual {res:.3g} < {self.tol:g}"
            raise SteadyStateReached(msg)


class TrajectoryTracker(TrackerBase):
    """Frames of a relaxation, kept in memory and flushed to NetCDF as it goes.

    Frames are stored at t = 0 (:meth:`initialize`) and at the tracker's
    interrupts, at most ``max_frames`` including the final one. Each flush
    rewrites the whole (small) file atomically (an HDF5 file appended in place
    could be left unreadable), so a process killed at any moment, SIGKILL
    included, leaves a readable file with every frame up to the last flush.
    The first flush writes a stage beside ``path`` (a temporary
    ``.<name>.<pid>.<random>.tmp``) and gives it the name ``path`` with
    :func:`granpde.io.atomic.place`, a step that fails if the name exists by then:
    of two runs racing for one new file, the second is refused at its first
    flush (FileExistsError). A file that was there before (``overwrite``) is
    not touched while the run goes: the frames stay in the stage, which
    replaces the file only when the run has converged; the frames of a run
    that failed or was interrupted then go beside it, as
    ``<stem>.partial<suffix>``, and the old file stays as it was. :attr:`placed`
    says where the file went. A flush that finds the disk full removes what
    the run wrote (it would claim ``status = "running"`` for ever) and raises
    :class:`~granpde.core.errors.DiskFullError`.

    Args:
        pde: the relaxation PDE (residual and parameters).
        n: number of cells.
        interrupts: when to store frames (None: only the final frame is kept).
        max_frames: frame cap, the final frame included (the setting
            ``max_frames``; None without ``interrupts``: only the final frame).
        flush_interval: seconds of wall time between flushes (0: every frame;
            the setting ``flush_interval``).
        path: NetCDF file to flush to (None: memory only). Checked at once.
        overwrite: replace an existing ``path``.
        attrs: global attributes of the Dataset (parameters, settings); the
            caller updates :attr:`attrs` with diagnostics before :meth:`finish`.
    """

    def __init__(
        self,
        pde: GranularFlowPDE,
        n: int,
        *,
        interrupts=None,
        max_frames: int | None,
        flush_interval: float,
        path: str | Path | None = None,
        overwrite: bool = False,
        attrs: dict[str, Any] | None = None,
    ):
        super().__init__(interrupts=interrupts if interrupts is not None else math.inf)
        self.pde, self.n = pde, int(n)
        self.keep = interrupts is not None
        if self.keep and max_frames is None:
            msg = "TrajectoryTracker: interrupts given, so max_frames is required"
            raise ValueError(msg)
        # without a trajectory only the final frame is stored, by finish()
        self.max_frames = 1 if max_frames is None else int(max_frames)
        self.path = None if path is None else check_output_path(path, overwrite)
        self.flush_interval = float(flush_interval)
        self.attrs: dict[str, Any] = dict(attrs or {})
        self.times: list[float] = []
        self.frames: list[tuple[np.ndarray, np.ndarray, float]] = []
        self._last_flush = -math.inf
        self._stage: Path | None = None  # the frames, while path is not ours
        self._owned = False  # whether this run claimed path
        self.overwrite = bool(overwrite)
        #: where :meth:`finish` put the file (None: not yet, or no ``path``)
        self.placed: Path | None = None

    def initialize(self, state, info=None) -> float:
        if self.keep:
            self.store(state, 0.0)
        return super().initialize(state, info)

    def handle(self, state, t: float) -> None:
        if len(self.times) < self.max_frames - 1:  # room for the final frame
            self.store(state, t)

    def store(self, state, t: float, *, flush: bool = True) -> None:
        """Append the state (checked first) as the frame at time ``t``; with
        ``flush``, write the file if ``flush_interval`` has passed."""
        if self.times and t <= self.times[-1]:
            return  # the same instant seen twice (final frame at an interrupt)
        check_state(state, t)
        phi = np.array(state.data[0], dtype=float)
        self.times.append(float(t))
        self.frames.append(
            (phi, grid.face_velocity(state.data), self.pde.residual(state)[0])
        )
        if (
            flush
            and self.path is not None
            and time.monotonic() - self._last_flush >= self.flush_interval
        ):
            self.flush()

    def dataset(self, final_state=None) -> xr.Dataset:
        """The frames so far as a Dataset; with ``final_state`` also the
        derived fields (shear rate, stresses) of that state at the cells."""
        n = self.n
        phi = np.array([f[0] for f in self.frames]).reshape(-1, n)
        U = np.array([f[1] for f in self.frames]).reshape(-1, n + 1)
        data = {
            "U": (("t", "y_face"), U, var_attrs("U")),
            "phi": (("t", "y"), phi, var_attrs("phi")),
            "residual": (
                "t",
                np.array([f[2] for f in self.frames]),
                var_attrs("residual"),
            ),
        }
        if final_state is not None:
            w = np.diff(grid.face_velocity(final_state.data)) / (2.0 / n)
            data["dU_dy"] = ("y", w, var_attrs("dU_dy"))
            fields = derived_fields(self.pde.params, w, final_state.data[0])
            for name, v in fields.items():
                data[name] = ("y", v, var_attrs(name))
        coords = {
            "t": ("t", np.array(self.times), var_attrs("t")),
            "y": ("y", grid.cell_centres(n), var_attrs("y")),
            "y_face": ("y_face", grid.faces(n), var_attrs("y_face")),
        }
        ds = xr.Dataset(data, coords=coords)
        ds.attrs.update(self.attrs)
        ds.attrs.setdefault("converged", 0)
        return ds

    def flush(self, ds: xr.Dataset | None = None) -> None:
        """Write the frames so far (or the complete Dataset ``ds``): to
        ``path`` once this run has claimed it, else to the stage beside it
        (see the class)."""
        if self.path is None:
            return
        data = self.dataset() if ds is None else ds
        try:
            if self._owned:
                write_netcdf(data, self.path, overwrite=True)
            else:
                if self._stage is None:
                    self._stage = _temporary(self.path)
                write_netcdf(data, self._stage, overwrite=True)
                self._claim()
        except OSError as err:
            if _disk_full(err):
                # it says "running", and no later flush can say how the run
                # ended: removed rather than left with a false status
                self.discard()
                if isinstance(err, DiskFullError):  # named after the output
                    raise DiskFullError(self.path, err.need, err.free) from err
            raise
        self._last_flush = time.monotonic()

    def _claim(self) -> None:
        """Give the stage the name ``path`` if no file has it (a step that
        fails if another writer took the name first: that run is refused at
        its first flush, not after its work); an existing file is replaced
        only by :meth:`finish` of a converged run (with ``overwrite``)."""
        try:
            place(self._stage, self.path, overwrite=False)
        except FileExistsError:
            if not self.overwrite:
                raise
            return  # the old file stays until the run has converged
        self._stage, self._owned = None, True

    def discard(self) -> None:
        """Remove what this run wrote (a run that ends without an outcome to
        show, or with a full disk): the stage, and ``path`` if it claimed it."""
        if self._stage is not None:
            self._stage.unlink(missing_ok=True)
            self._stage = None
        if self._owned:
            self.path.unlink(missing_ok=True)
            self._owned = False

    def finish(self, state=None, t: float | None = None) -> xr.Dataset:
        """The final Dataset, flushed under its name: with ``state``
        (converged) as the last frame (the only one without a trajectory),
        else the frames so far (a failed or interrupted run: see the class).

        Raises:
            FileExistsError: ``path`` was made by another writer while this
                one ran, without ``overwrite``.
        """
        if state is not None:
            if not self.keep:
                self.times.clear()
                self.frames.clear()
            self.store(state, float(t), flush=False)  # written once, below
        ds = self.dataset(state)
        self.flush(ds)
        if self._owned:
            self.placed, self._owned = self.path, False
        elif self._stage is not None:
            try:
                self.placed = self._place(done=state is not None)
            finally:
                self.discard()
        return ds

    def _place(self, done: bool) -> Path | None:
        """The stage of a run that found ``path`` taken (``overwrite``): a
        converged run replaces it; a failure's frames go beside it."""
        stage, path = self._stage, self.path
        if done:
            return place(stage, path, self.overwrite)
        side = path.with_name(f"{path.stem}.partial{path.suffix}")
        try:
            return place(stage, side, self.overwrite)
        except FileExistsError:
            return None  # the error says so; the frames go


class ProgressBarTracker(TrackerBase):
    """tqdm bar: the residual's decay, in decades, towards the steady tolerance."""

    def __init__(self, pde: GranularFlowPDE, steady_tol: float):
        super().__init__(interrupts=RealtimeInterrupts(0.2, dt_initial=1e-3))
        from tqdm.auto import tqdm

        self.pde, self.tol = pde, steady_tol
        self.bar = tqdm(total=100, unit="%", desc="relax", leave=False, file=sys.stderr)
        self.res0: float | None = None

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
