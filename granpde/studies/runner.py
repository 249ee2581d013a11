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

The outputs are one set (:class:`granpde.io.transaction.OutputSet`): before any
work the folder is locked (a second run into it exits 2, "busy") and the
outputs of an earlier run there (those its ``summary.json`` lists, and every
name this run may write) are refused unless ``overwrite``; they are staged
and renamed into place together at the end, and with ``overwrite`` the
earlier run's outputs that this one does not write again are removed, so
that only this run's remain. A failed or interrupted run leaves the earlier
outputs as they were.

Work that a scene does not need is skipped: no relaxation when only steady
profiles are asked, no trajectory kept when only the final state is, and a case
computed before with identical parameters and settings is read back from
``<out>/cache/`` (content hash) unless ``force``. Neighbouring sweep members
start from each other's solution where they are close (``warm_start``).
"""

from __future__ import annotations

import hashlib
import json
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import xarray as xr

from .._version import __version__
from ..core.deprecation import renamed_keyword
from ..core.params import C_NORMAL, C_NORMAL_NAME, ParameterWarning, Params
from ..io.netcdf import netcdf_bytes, var_attrs, write_netcdf
from ..io.transaction import OutputSet
from ..plotting.animation import write_animation
from ..plotting.profiles import plot_profiles
from ..plotting.spacetime import plot_residual, plot_spacetime
from ..steady.solve import SteadyInterpolant
from .case import CaseResult, finite_or_none, run_case
from .scene import Scene
from .warmup import compile_kernels

__all__ = ["run_scene", "SceneResult", "default_out_dir", "case_key", "code_version"]

#: sweep members closer than this (relative change of every swept value) are
#: started from their neighbour; farther ones are faster from the default start
WARM_START_DISTANCE = 0.25


@dataclass
class SceneResult:
    """What :func:`run_scene` produced.

    Attributes:
        scene: the scene.
        out_dir: the output folder (``outdir``: its deprecated name).
        summary: one dict per case (see module docstring).
        steady: steady profiles along ``case`` (None if not computed).
        relaxed: final relaxed states along ``case`` (None if not computed).
        files: every file written.
        failed: number of cases where a solver failed.
    """

    scene: Scene
    out_dir: Path
    summary: list[dict]
    steady: xr.Dataset | None
    relaxed: xr.Dataset | None
    files: list[Path]
    failed: int

    @property
    def outdir(self) -> Path:
        """Deprecated name of :attr:`out_dir`."""
        warnings.warn(
            "SceneResult.outdir is deprecated; use out_dir",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.out_dir


def default_out_dir(scene: Scene, *, sweep: bool = False) -> Path:
    """``out/<name>`` beside the scene file; ``runs/out/<name>`` under the
    working folder for a scene built in Python or shipped with granpde (the
    package's folder is not the user's). The command line's help says so
    (``granpde.cli.OUT_DIR_RULE``).

    Args:
        scene: the scene.
        sweep: the folder of ``granpde sweep``: ``<name>-sweep`` (``<name>``
            when the name already says sweep, as ``sweep-alpha-G``).
    """
    name = scene.name
    if sweep and "sweep" not in name.split("-"):
        name = f"{name}-sweep"
    if scene.path is None or scene.packaged:
        return Path("runs") / "out" / name
    return scene.path.parent / "out" / name


@cache
def code_version() -> str:
    """The package version and a hash of the solver sources: a result computed
    by other code is never taken from the cache."""
    digest = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    return f"{__version__}+{digest.hexdigest()[:12]}"


def case_key(solver: str, params: Params, settings: dict) -> str:
    """Content hash of one computation: solver, parameters, settings, code."""
    blob = json.dumps(
        {
            "solver": solver,
            "params": params.as_dict(),
            "settings": settings,
            "version": code_version(),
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


def _param_warnings(scene: Scene, i: int, p: Params, echo: bool) -> list[str]:
    """The ParameterWarnings of case ``i`` (the scene loader held them back)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ParameterWarning)
        Params(**p.as_dict())
    messages = [str(w.message) for w in caught if w.category is ParameterWarning]
    if echo:
        for m in messages:
            print(f"warning: case {i} ({scene.label(i)}): {m}", file=sys.stderr)
    return messages


class _CaseRunner:
    """Runs the cases of a scene in order, with cache and warm starts."""

    def __init__(self, scene: Scene, cache: _Cache, progress):
        self.scene, self.cache, self.progress = scene, cache, progress
        self.steady = scene.steady if "steady" in scene.solvers else None
        self.relax = scene.relax if "relax" in scene.solvers else None
        self.swept = [k if k != C_NORMAL else "M2" for k in scene.sweep]
        self.previous: dict[str, xr.Dataset] = {}

    def _warm(self, solver: str, p: Params) -> xr.Dataset | None:
        prev = self.previous.get(solver)
        if prev is None or self.scene.warm_start is False:
            return None
        if solver == "relax" and self.scene.keeps_trajectory:
            return None  # a stored trajectory starts from the uniform state
        if self.scene.warm_start is True:
            return prev
        return prev if _close(Params.from_attrs(prev.attrs), p, self.swept) else None

    def run(self, i: int, p: Params) -> tuple[dict, CaseResult]:
        row: dict = {"case": i, "label": self.scene.label(i)}
        row.update({k: v[i] for k, v in self.scene.sweep.items()})
        keys, known = {}, {}
        for solver, settings in (("steady", self.steady), ("relax", self.relax)):
            if settings is None:
                continue
            keys[solver] = case_key(solver, p, settings.as_dict())
            hit = self.cache.get(keys[solver])
            row[f"{solver}_cached"] = hit is not None
            if hit is not None:
                known[solver] = hit
        warm = {s: self._warm(s, p) for s in ("steady", "relax") if s not in known}
        case = run_case(
            p,
            self.steady,
            self.relax,
            points=self.scene.points,
            initial=warm,
            progress=self.progress,
            known=known,
        )
        for solver, ds in (("steady", case.steady), ("relax", case.relaxed)):
            if ds is None:
                continue
            self.previous[solver] = ds
            if solver not in known:
                row[f"{solver}_warm_start"] = warm.get(solver) is not None
                self.cache.put(keys[solver], ds)
        row.update(case.row)
        return row, case


def run_scene(
    scene: Scene,
    out_dir: str | Path | None = None,
    *,
    force: bool = False,
    progress: bool | None = None,
    echo: bool = True,
    outdir: str | Path | None = None,
    overwrite: bool | None = None,
) -> SceneResult:
    """Compute a scene and write its outputs (one set: see the module).

    The numba kernels of the scene's solvers are compiled (or loaded) first,
    as the command line does (:func:`granpde.studies.warmup.compile_kernels`,
    one line on stderr when it compiles): the solvers' times in the summary
    are their own, never compilation.

    Args:
        scene: a validated scene (:func:`granpde.studies.scene.load_scene`).
        out_dir: output folder (default :func:`default_out_dir`).
        force: recompute cases found in the cache, and (unless ``overwrite``
            says otherwise) replace the outputs of an earlier run in
            ``out_dir`` (the deprecated ``granpde run --force``).
        progress: progress bars for relaxations (None: when on a terminal).
        echo: print the summary table.
        outdir: deprecated name of ``out_dir``.
        overwrite: replace the outputs of an earlier run in ``out_dir``
            (None: as ``force``); ``overwrite=True, force=False`` replaces
            them and still reads cached cases.

    Raises:
        FileExistsError: ``out_dir`` holds outputs of an earlier run and
            ``overwrite`` is false (before any work).
        FolderBusyError: another run writes into ``out_dir``.

    Returns:
        A :class:`SceneResult`. Cases whose solver failed are reported in the
        summary (``steady_status`` / ``relax_status``) and left out of the
        NetCDF files; ``failed`` counts them.
    """
    out_dir = renamed_keyword("run_scene", "outdir", outdir, "out_dir", out_dir)
    out = Path(out_dir) if out_dir is not None else default_out_dir(scene)
    overwrite = force if overwrite is None else bool(overwrite)
    outputs = OutputSet(
        out,
        ["summary.json"],
        overwrite,
        owner="run",
        optional=_output_names(scene),
        replaces=lambda: _earlier_outputs(out),
    )
    try:
        outputs.__enter__()
    except FileExistsError as err:
        found = [n for n in outputs.names + outputs.optional if (out / n).exists()]
        found += [n for n in outputs.replaces if n not in found]
        msg = (
            f"out={str(out)!r} holds the outputs of an earlier run "
            f"({', '.join(found[:3])}{' ...' if len(found) > 3 else ''}); pass "
            "overwrite=True to replace them"
        )
        raise FileExistsError(msg) from err
    try:
        return _run_scene(scene, out, force, progress, echo, outputs)
    finally:
        outputs.__exit__(None, None, None)


def _run_scene(scene, out, force, progress, echo, outputs) -> SceneResult:
    # the kernels first, as the command line does: the times of the table are
    # the solvers' own, never numba's compilation (one line on stderr if so)
    compile_kernels(sorted(scene.solvers), stream=sys.stderr)
    runner = _CaseRunner(scene, _Cache(out / "cache", force), progress)
    if echo:  # first, so that the cases' warnings follow the scene they belong to
        print(f"scene {scene.name}: {scene.title}", flush=True)
    summary, results = [], []
    for i, p in enumerate(scene.cases):
        warned = _param_warnings(scene, i, p, echo)
        row, case = runner.run(i, p)
        if warned:
            row["warnings"] = warned
        summary.append(row)
        results.append(case)
    steady_all = _along_case(
        scene,
        [(i, c.steady) for i, c in enumerate(results) if c.steady is not None],
        lambda ds: SteadyInterpolant(ds).resample(np.linspace(-1, 1, scene.points)),
    )
    relaxed_all = _along_case(
        scene,
        [(i, c.relaxed) for i, c in enumerate(results) if c.relaxed is not None],
        _final_state,
    )
    files = _write_outputs(scene, outputs, steady_all, relaxed_all, results)
    files.append(_write_summary(scene, outputs, summary, files))
    outputs.commit()
    if echo:
        print(format_summary(scene, summary, title=False))
    failed = sum(c.failed for c in results)
    return SceneResult(scene, out, summary, steady_all, relaxed_all, files, failed)


def _output_names(scene: Scene) -> list[str]:
    """Every output a run of ``scene`` may write but ``summary.json``
    (relative to its folder): a case that fails writes fewer."""
    outputs = scene.outputs
    names = []
    if outputs["profiles"]:
        names += ["profiles.nc", "relaxed.nc"]
    if outputs["trajectories"]:
        names += [f"trajectories/case-{i}.nc" for i in range(len(scene.cases))]
    if outputs["figure"]:
        names.append(f"{scene.name}.png")
    if scene.keeps_trajectory:
        names += [name for name, _ in _watch_jobs(scene)]
    return names


def _earlier_outputs(out: Path) -> list[str]:
    """The outputs of an earlier run in ``out``: its ``summary.json`` and the
    files it lists (those inside ``out`` only)."""
    previous = out / "summary.json"
    if not previous.is_file():
        return []
    names = ["summary.json"]
    try:
        listed = json.loads(previous.read_text()).get("files", [])
    except (OSError, ValueError, AttributeError):
        return names
    root = out.resolve()
    for name in listed if isinstance(listed, list) else []:
        path = (out / str(name)).resolve()
        if path.is_relative_to(root) and path != root and path.is_file():
            names.append(str(path.relative_to(root)))
    return names


def _write_outputs(scene, outputs, steady_all, relaxed_all, results) -> list[Path]:
    """Stage profiles.nc, relaxed.nc, trajectories, the figure and the watch
    outputs in ``outputs`` (an :class:`~granpde.io.transaction.OutputSet`); the paths
    they will have."""
    asked = scene.outputs
    files: list[Path] = []

    def nc(name: str, ds: xr.Dataset) -> None:
        files.append(outputs.write_bytes(name, netcdf_bytes(ds)))

    if steady_all is not None and asked["profiles"]:
        nc("profiles.nc", steady_all)
    if relaxed_all is not None and asked["profiles"]:
        nc("relaxed.nc", relaxed_all)
    trajectories = {
        i: c.relaxed for i, c in enumerate(results) if c.relaxed is not None
    }
    if asked["trajectories"]:
        for i, rx in trajectories.items():
            nc(f"trajectories/case-{i}.nc", rx)
    if asked["figure"] and (steady_all is not None or relaxed_all is not None):
        files.append(
            outputs.write_with(
                f"{scene.name}.png",
                lambda path: _figure(scene, path, steady_all, relaxed_all),
            )
        )
    watch = trajectories.get(scene.watch_index) if scene.keeps_trajectory else None
    if watch is not None:
        files.extend(write_watch_outputs(scene, watch, outputs.folder, outputs))
    return files


def _figure(scene, path, steady_all, relaxed_all) -> Path:
    labels = [scene.label(i) for i in _cases_of(steady_all, relaxed_all)]
    same_cases = (
        steady_all is None
        or relaxed_all is None
        or relaxed_all.sizes["case"] == steady_all.sizes["case"]
    )
    return plot_profiles(
        steady_all,
        relaxed_all if same_cases else None,
        labels=labels,
        title=scene.title or scene.name,
        path=path,
        phi_c=scene.base.phi_c if "phi_c" not in scene.sweep else None,
    )


def _write_summary(scene, outputs, summary: list[dict], files: list[Path]) -> Path:
    out = outputs.folder
    text = json.dumps(
        {
            "scene": scene.name,
            "title": scene.title,
            "granpde": code_version(),
            "files": [str(f.relative_to(out)) for f in files],
            "cases": [{k: finite_or_none(v) for k, v in r.items()} for r in summary],
        },
        indent=2,
        default=_json_default,
        allow_nan=False,
    )
    return outputs.write_bytes("summary.json", text.encode())


def _watch_jobs(scene: Scene) -> list[tuple[str, Callable]]:
    """The outputs of the watched case asked for: each its name (in the
    scene's folder) and the function that draws it from a trajectory into a
    path (animation, space-time image, residual plot)."""
    asked = scene.outputs
    stem = f"{scene.name}-case-{scene.watch_index}"
    jobs = []
    if asked["animation"]:
        jobs.append((f"{stem}.{asked['animation']}", write_animation))
    if asked["spacetime"]:
        jobs.append((f"{stem}-spacetime.png", plot_spacetime))
    if asked["residual_plot"]:
        jobs.append((f"{stem}-residual.png", plot_residual))
    return jobs


def write_watch_outputs(
    scene: Scene, traj: xr.Dataset, out_dir: Path, outputs: OutputSet | None = None
) -> list[Path]:
    """Animation, space-time image and residual plot of one trajectory, as
    asked; staged in ``outputs`` if given (their folder is ``out_dir``), else
    each written atomically into ``out_dir``."""
    files = []
    for name, draw in _watch_jobs(scene):
        if outputs is not None:
            files.append(outputs.write_with(name, lambda p, d=draw: d(traj, p)))
        else:
            files.append(draw(traj, Path(out_dir) / name))
    return files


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


def _along_case(scene: Scene, items: list, convert) -> xr.Dataset | None:
    """The converted Datasets of the cases, along a ``case`` dimension."""
    if not items:
        return None
    index = [i for i, _ in items]
    ds = xr.concat(
        [convert(d) for _, d in items], dim="case", combine_attrs="drop_conflicts"
    )
    ds = ds.assign_coords(case=("case", index, {"long_name": "case of the sweep"}))
    for key, values in scene.sweep.items():
        name = key if key != C_NORMAL else C_NORMAL_NAME
        values = [values[i] for i in index]
        attrs = {**var_attrs(name), "long_name": key}  # the scene's spelling
        ds = ds.assign_coords({name: ("case", values, attrs)})
    # swept parameters differ between cases: drop_conflicts removed them
    ds.attrs["swept"] = ",".join(scene.sweep) if scene.sweep else ""
    ds.attrs["scene"] = scene.name
    return ds


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return finite_or_none(value.item())
    return str(value)


def format_summary(scene: Scene, summary: list[dict], *, title: bool = True) -> str:
    """The summary as an aligned text table, statuses in full.

    A solver's result taken from the cache shows its status and ``cached`` in
    place of its time (the time of the run that computed it is in
    summary.json); ``title``: the ``scene NAME: TITLE`` line first.
    """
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

        def timed(solver, row=r):
            if row.get(f"{solver}_cached"):
                return "cached"
            return f(f"{solver}_wall_time", ".1f", 1e3)

        rows.append(
            [
                r["label"],
                r.get("steady_status", "-"),
                timed("steady"),
                r.get("relax_status", "-"),
                timed("relax"),
                f("peak_U", ".5g"),
                f("y_peak_U", ".3f"),
                f("phi_bottom", ".4f"),
                f("phi_top", ".4f"),
                f("diff_max_rel_U", ".1e"),
                f("diff_max_phi", ".1e"),
            ]
        )
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=False)]
    lines = [f"scene {scene.name}: {scene.title}"] if title else []
    for line in [head, *rows]:
        lines.append(
            "  ".join(str(x).rjust(w) for x, w in zip(line, widths, strict=True))
        )
    return "\n".join(lines)


def __getattr__(name: str):
    # PEP 562: the old name of default_out_dir still works, with a warning
    if name == "default_outdir":
        warnings.warn(
            "granpde.studies.runner.default_outdir is deprecated; use default_out_dir",
            DeprecationWarning,
            stacklevel=2,
        )
        return default_out_dir
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)
