"""Run a scene: compute what it asks for, reuse what is already computed.

For every case of a scene this runs the steady solver and/or the relaxation,
then writes into the output folder:

* ``profiles.nc``: steady profiles on a uniform ``y`` grid, swept parameter(s)
  as the dimension ``case`` (with one coordinate per swept parameter);
* ``relaxed.nc``: the relaxations' final states along ``case``;
* ``trajectories/case-<i>.nc``: whole trajectories, when asked;
* ``<name>.png``: the figure in the paper's layout;
* ``summary.json``: per case convergence, wall time, peak U and where, phi at
  the plates and the relax-vs-steady difference (also printed as a table).

Work that a scene does not need is skipped: no relaxation when only steady
profiles are asked, no trajectory kept when only the final state is, and a case
computed before with identical parameters and settings is read back from
``<out>/cache/`` (content hash) unless ``force``. Neighbouring sweep members
start from each other's solution where they are close (``warm_start``).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from . import __version__
from .compare import compare
from .params import ParameterWarning, Params
from .pde import RelaxationError
from .relax import relax
from .scene import Scene
from .steady import SteadyStateError, resample_steady, solve_steady
from .storage import write_netcdf

__all__ = ["run_scene", "SceneResult", "default_outdir", "case_key"]

#: sweep members closer than this (relative change of every swept value) are
#: started from their neighbour; farther ones are faster from the default start
WARM_START_DISTANCE = 0.25


@dataclass
class SceneResult:
    """What :func:`run_scene` produced.

    Attributes:
        scene: the scene.
        outdir: the output folder.
        summary: one dict per case (see module docstring).
        steady: steady profiles along ``case`` (None if not computed).
        relaxed: final relaxed states along ``case`` (None if not computed).
        files: every file written.
        failed: number of cases where a solver failed.
    """

    scene: Scene
    outdir: Path
    summary: list[dict]
    steady: xr.Dataset | None
    relaxed: xr.Dataset | None
    files: list[Path]
    failed: int


def default_outdir(scene: Scene) -> Path:
    """``runs/out/<name>`` beside the scene file (or under the working folder)."""
    root = scene.path.parent if scene.path is not None else Path("runs")
    return root / "out" / scene.name


def case_key(solver: str, params, settings: dict) -> str:
    """Content hash of one computation: solver, parameters, settings, version."""
    blob = json.dumps(
        {
            "solver": solver,
            "params": params.as_dict(),
            "settings": settings,
            "version": __version__,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _close(a, b, names) -> bool:
    for name in names:
        x, y = getattr(a, name), getattr(b, name)
        if abs(x - y) > WARM_START_DISTANCE * max(abs(x), abs(y), 1e-12):
            return False
    return True


class _Cache:
    def __init__(self, folder: Path, force: bool):
        self.folder, self.force = folder, force

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.nc"

    def get(self, key: str) -> xr.Dataset | None:
        path = self.path(key)
        if self.force or not path.is_file():
            return None
        try:
            ds = xr.load_dataset(path)
        except (OSError, ValueError):
            return None  # unreadable: recompute
        return ds if int(ds.attrs.get("converged", 0)) == 1 else None

    def put(self, key: str, ds: xr.Dataset) -> None:
        write_netcdf(ds, self.path(key), overwrite=True)


def _steady_summary(st: xr.Dataset, fine: xr.Dataset, p) -> dict:
    """Summary fields of a converged steady case (``fine``: on the uniform grid)."""
    row = {
        "steady_status": "converged",
        "steady_wall_time": float(st.attrs["wall_time"]),
        "steady_nodes": int(st.attrs["nodes"]),
        "phi_bottom": float(st.phi.values[0]),
        "phi_top": float(st.phi.values[-1]),
    }
    row["peak_U"], row["y_peak_U"] = _steady_peak(st)
    row.update(_layer_measures(fine.phi.values, fine.y.values, p))
    return row


def _relax_summary(rx: xr.Dataset, p, profile: bool) -> dict:
    """Summary fields of a converged relaxation; with ``profile`` also the
    profile measures (peak U, phi at the plates, layers) from its last frame."""
    last = rx.isel(t=-1)
    row = {
        "relax_status": "converged",
        "relax_wall_time": float(rx.attrs["wall_time"]),
        "relax_steps": int(rx.attrs["steps"]),
        "relax_residual": float(rx.attrs["final_residual"]),
    }
    row["relax_peak_U"], row["relax_y_peak_U"] = _peak(
        last.U.values, last.y_face.values
    )
    if profile:
        row["peak_U"], row["y_peak_U"] = row["relax_peak_U"], row["relax_y_peak_U"]
        row["phi_bottom"] = float(last.phi.values[0])
        row["phi_top"] = float(last.phi.values[-1])
        row.update(_layer_measures(last.phi.values, last.y.values, p))
    return row


def _steady_peak(st: xr.Dataset) -> tuple[float, float]:
    """Peak velocity and its position from the solver's interpolant (not a grid)."""
    from scipy.interpolate import CubicHermiteSpline

    y = st["y"].values
    spline = CubicHermiteSpline(y, st["U"].values, st["dU_dy"].values)
    candidates = np.concatenate([spline.derivative().roots(extrapolate=False), y])
    i = int(np.argmax(spline(candidates)))
    return float(spline(candidates[i])), float(candidates[i])


def _peak(U: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    i = int(np.argmax(U))
    return float(U[i]), float(y[i])


def run_scene(
    scene: Scene,
    outdir: str | Path | None = None,
    *,
    force: bool = False,
    progress: bool | None = False,
    echo: bool = True,
) -> SceneResult:
    """Compute a scene and write its outputs.

    Args:
        scene: a validated scene (:func:`granpde.scene.load_scene`).
        outdir: output folder (default :func:`default_outdir`).
        force: recompute cases found in the cache.
        progress: progress bars for relaxations (None: when on a terminal).
        echo: print the summary table.

    Returns:
        A :class:`SceneResult`. Cases whose solver failed are reported in the
        summary (``steady_status`` / ``relax_status``) and left out of the
        NetCDF files; ``failed`` counts them.
    """
    out = Path(outdir) if outdir is not None else default_outdir(scene)
    out.mkdir(parents=True, exist_ok=True)
    cache = _Cache(out / "cache", force)
    swept = [k if k != "2M1+M2" else "M2" for k in scene.sweep]
    steady_cfg, relax_cfg, outputs = scene.steady, scene.relax, scene.outputs
    keep_traj = bool(
        outputs["trajectories"]
        or outputs["animation"]
        or outputs["spacetime"]
        or outputs["residual_plot"]
    )
    y_points = np.linspace(-1.0, 1.0, steady_cfg["points"])

    summary, steady_list, relaxed_list, trajectories = [], [], [], {}
    prev_steady = prev_relaxed = None
    failed = 0
    for i, p in enumerate(scene.cases):
        row: dict = {"case": i, "label": scene.label(i)}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ParameterWarning)
            Params(**p.as_dict())  # re-validate: the scene loader hid the warnings
        if caught:
            row["warnings"] = [str(w.message) for w in caught]
            if echo:
                for w in caught:
                    print(
                        f"warning: case {i} ({row['label']}): {w.message}",
                        file=sys.stderr,
                    )
        row.update({k: v[i] for k, v in scene.sweep.items()})
        st = rx = None
        if "steady" in scene.solvers:
            key = case_key("steady", p, {"tol": steady_cfg["tol"]})
            st = cache.get(key)
            row["steady_cached"] = st is not None
            if st is None:
                warm = _use_warm(scene, prev_steady, p, swept)
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        st = solve_steady(
                            p,
                            tol=steady_cfg["tol"],
                            initial=prev_steady if warm else None,
                        )
                    cache.put(key, st)
                    row["steady_warm_start"] = warm
                except SteadyStateError as err:
                    row["steady_status"] = f"failed: {err.reason}"
                    failed += 1
            if st is not None:
                prev_steady = st
                fine = resample_steady(st, y_points)
                row.update(_steady_summary(st, fine, p))
                steady_list.append((i, fine))
        if "relax" in scene.solvers:
            settings = dict(relax_cfg, trajectory=keep_traj)
            key = case_key("relax", p, settings)
            rx = cache.get(key)
            row["relax_cached"] = rx is not None
            if rx is None:
                warm = not keep_traj and _use_warm(scene, prev_relaxed, p, swept)
                try:
                    rx = relax(
                        p,
                        **scene.relax_kwargs(),
                        keep_trajectory=keep_traj,
                        initial=prev_relaxed if warm else None,
                        progress=progress,
                    )
                    cache.put(key, rx)
                    row["relax_warm_start"] = warm
                except RelaxationError as err:
                    row["relax_status"] = f"failed: {err}"
                    failed += 1
            if rx is not None:
                prev_relaxed = rx
                row.update(_relax_summary(rx, p, profile="steady" not in scene.solvers))
                relaxed_list.append((i, _final_state(rx)))
                if keep_traj:
                    trajectories[i] = rx
        if st is not None and rx is not None:
            c = compare(rx, st)
            row["diff_max_rel_U"] = float(c.max_rel_dU)
            row["diff_max_phi"] = float(c.max_abs_dphi)
            row["diff_rms_phi"] = float(c.rms_dphi)
        summary.append(row)

    files: list[Path] = []
    steady_all = _along_case(scene, steady_list)
    relaxed_all = _along_case(scene, relaxed_list)
    if steady_all is not None and outputs["profiles"]:
        files.append(write_netcdf(steady_all, out / "profiles.nc", overwrite=True))
    if relaxed_all is not None and outputs["profiles"]:
        files.append(write_netcdf(relaxed_all, out / "relaxed.nc", overwrite=True))
    if outputs["trajectories"]:
        for i, rx in trajectories.items():
            path = out / "trajectories" / f"case-{i}.nc"
            files.append(write_netcdf(rx, path, overwrite=True))
    if outputs["figure"] and (steady_all is not None or relaxed_all is not None):
        from .plotting import plot_profiles

        labels = [scene.label(i) for i in _cases_of(steady_all, relaxed_all)]
        files.append(
            plot_profiles(
                steady_all,
                relaxed_all
                if steady_all is None
                or relaxed_all is None
                or relaxed_all.sizes["case"] == steady_all.sizes["case"]
                else None,
                labels=labels,
                title=scene.title or scene.name,
                path=out / f"{scene.name}.png",
                phi_c=scene.base.phi_c if "phi_c" not in scene.sweep else None,
            )
        )
    watch = trajectories.get(scene.watch_index)
    if watch is not None:
        files.extend(write_watch_outputs(scene, watch, out))
    summary_path = out / "summary.json"
    summary_path.write_text(
        json.dumps(
            {
                "scene": scene.name,
                "title": scene.title,
                "granpde": __version__,
                "cases": summary,
            },
            indent=2,
            default=_json_default,
        )
    )
    files.append(summary_path)
    if echo:
        print(format_summary(scene, summary))
    return SceneResult(scene, out, summary, steady_all, relaxed_all, files, failed)


def write_watch_outputs(scene: Scene, traj: xr.Dataset, out: Path) -> list[Path]:
    """Animation, space-time image and residual plot of one trajectory, as asked."""
    from . import plotting

    files = []
    outputs = scene.outputs
    stem = f"{scene.name}-case-{scene.watch_index}"
    if outputs["animation"]:
        files.append(
            plotting.write_animation(traj, out / f"{stem}.{outputs['animation']}")
        )
    if outputs["spacetime"]:
        files.append(plotting.plot_spacetime(traj, out / f"{stem}-spacetime.png"))
    if outputs["residual_plot"]:
        files.append(plotting.plot_residual(traj, out / f"{stem}-residual.png"))
    return files


#: phi above phi_c - SEDIMENT_MARGIN counts as the packed (sedimentation) layer
SEDIMENT_MARGIN = 0.05


def _layer_measures(phi: np.ndarray, y: np.ndarray, p) -> dict:
    """phi_max, the packed-layer thickness and the RMS of phi - N (uniform y)."""
    dy = np.gradient(y)
    packed = phi > p.phi_c - SEDIMENT_MARGIN
    return {
        "phi_max": float(phi.max()),
        "sediment_thickness": float(np.sum(dy[packed])),
        "phi_rms": float(np.sqrt(np.sum(dy * (phi - p.N) ** 2) / np.sum(dy))),
    }


def _use_warm(scene: Scene, prev, p, swept) -> bool:
    if prev is None or scene.warm_start is False:
        return False
    if scene.warm_start is True:
        return True
    return _close(Params.from_attrs(prev.attrs), p, swept)


def _final_state(rx: xr.Dataset) -> xr.Dataset:
    last = rx.isel(t=-1)
    keep = ["U", "phi", "dU_dy", "viscosity", "tau", "Tyy", "N1", "N2", "h"]
    ds = last[[v for v in keep if v in last]].drop_vars("t")
    ds.attrs = dict(rx.attrs)
    return ds


def _cases_of(*datasets) -> list[int]:
    for ds in datasets:
        if ds is not None:
            return [int(c) for c in ds["case"].values]
    return []


def _along_case(scene: Scene, items: list) -> xr.Dataset | None:
    if not items:
        return None
    index = [i for i, _ in items]
    ds = xr.concat([d for _, d in items], dim="case", combine_attrs="drop_conflicts")
    ds = ds.assign_coords(case=("case", index, {"long_name": "case of the sweep"}))
    for key, values in scene.sweep.items():
        name = key if key != "2M1+M2" else "c_normal"
        ds = ds.assign_coords(
            {
                name: (
                    "case",
                    [values[i] for i in index],
                    {"long_name": key, "units": "1"},
                )
            }
        )
    # swept parameters differ between cases: drop_conflicts removed them
    ds.attrs["swept"] = ",".join(scene.sweep) if scene.sweep else ""
    ds.attrs["scene"] = scene.name
    return ds


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value)


def format_summary(scene: Scene, summary: list[dict]) -> str:
    """The summary as an aligned text table."""
    head = [
        "case",
        "steady",
        "t_st[ms]",
        "relax",
        "t_rx[ms]",
        "peak U",
        "y(peak)",
        "phi(-1)",
        "phi(1)",
        "dU/Umax",
        "dphi",
    ]
    rows = []
    for r in summary:

        def f(key, spec, scale=1.0, row=r):
            v = row.get(key)
            return "-" if v is None else format(v * scale, spec)

        rows.append(
            [
                r["label"],
                ("cached" if r.get("steady_cached") else r.get("steady_status", "-"))[
                    :9
                ],
                f("steady_wall_time", ".1f", 1e3),
                ("cached" if r.get("relax_cached") else r.get("relax_status", "-"))[:9],
                f("relax_wall_time", ".1f", 1e3),
                f("peak_U", ".5g"),
                f("y_peak_U", ".3f"),
                f("phi_bottom", ".4f"),
                f("phi_top", ".4f"),
                f("diff_max_rel_U", ".1e"),
                f("diff_max_phi", ".1e"),
            ]
        )
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=False)]
    lines = [f"scene {scene.name}: {scene.title}"]
    for line in [head, *rows]:
        lines.append(
            "  ".join(str(x).rjust(w) for x, w in zip(line, widths, strict=True))
        )
    return "\n".join(lines)
