"""``granpde run``, ``granpde watch`` and ``granpde sweep``: scene files (or
packaged scenes) run, one of their relaxations watched as it goes, and a
scene's Cartesian sweep on Dask."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from ..core.params import C_NORMAL
from ..studies.executor import MAX_CASES
from .exits import EXIT_NUMERICAL, EXIT_OK
from .options import add_io_options, integer

__all__ = ["OUT_DIR_RULE", "add_scene_parsers", "add_sweep_parser"]

#: where a scene's outputs go without --out (runner.default_out_dir)
OUT_DIR_RULE = (
    "out/{name}/ beside a scene file; runs/out/{name}/ under the working "
    "folder for a packaged scene"
)


def _load_scenes(paths: Sequence[str]):
    from ..studies.scene import load_scene

    scenes = [load_scene(path) for path in paths]  # validate all before running
    for scene in scenes:
        if scene.grid:
            msg = (
                f"{scene.path}: [grid] is a Cartesian sweep; run it with "
                f"'granpde sweep {scene.path}'"
            )
            raise ValueError(msg)
    names = [s.name for s in scenes]
    if len(set(names)) != len(names):
        msg = f"scene names must differ to share --out, got {names}"
        raise ValueError(msg)
    return scenes


def _cmd_run(args) -> int:
    from ..studies.runner import run_scene

    scenes = _load_scenes(args.scene)
    if args.force:
        print(
            "granpde run: warning: --force is deprecated; use --overwrite",
            file=sys.stderr,
        )
    progress = False if args.quiet else None
    parts = sorted({part for scene in scenes for part in scene.solvers})
    from ..studies.warmup import compile_kernels

    compile_kernels(parts, stream=sys.stderr)
    failed = 0
    for scene in scenes:
        out = args.out
        if out is not None and len(scenes) > 1:
            out = Path(out) / scene.name
        # --overwrite replaces an earlier run's outputs and reuses its cache;
        # the deprecated --force also recomputes the cached cases
        result = run_scene(
            scene,
            out,
            force=args.force,
            overwrite=args.overwrite or args.force,
            progress=progress,
        )
        if args.watch:
            _watch(scene, out, args.quiet)
        print(f"wrote {len(result.files)} files to {result.out_dir}\n")
        failed += result.failed
    if failed:
        print(f"{failed} case(s) failed; see summary.json", file=sys.stderr)
        return EXIT_NUMERICAL
    return EXIT_OK


def _watch(scene, out, quiet: bool) -> None:
    from pde.trackers.interrupts import GeometricInterrupts

    from ..plotting.labels import case_caption
    from ..plotting.tracker import ProfilePlotTracker
    from ..relaxation.run import relax
    from ..studies.runner import default_out_dir

    folder = (Path(out) if out else default_out_dir(scene)) / "watch"
    # frames at geometric times, as stored trajectories: a relaxation takes
    # milliseconds, so wall-clock interrupts would show almost nothing of it
    framed = scene.watch_settings()
    interrupts = GeometricInterrupts(
        framed.t_first, 10 ** (1 / framed.frames_per_decade)
    )
    p = scene.cases[scene.watch_index]
    tracker = ProfilePlotTracker(
        out_dir=folder,
        interrupts=interrupts,
        case=case_caption(p.as_dict()),
        params=p,
    )
    print(f"watching case {scene.watch_index}: {scene.label(scene.watch_index)}")
    relax(
        p,
        # watched, not stored: time-accurate (ros2 unless the scene says)
        framed.replace(keep_trajectory=False, method=framed.resolved_method),
        trackers=[tracker],
        progress=False if quiet else None,
    )
    if tracker.frames:
        print(f"wrote {len(tracker.frames)} frames to {folder}")


def _cmd_watch(args) -> int:
    from ..studies.scene import load_scene

    _watch(load_scene(args.scene), args.out, args.quiet)
    return EXIT_OK


def _sweep_grid(scene) -> dict:
    if C_NORMAL in scene.sweep:
        msg = f"{scene.path}: sweep: use M2 (at fixed M1) rather than '2M1+M2' here"
        raise ValueError(msg)
    grid: dict = {}
    if scene.sweep:
        names = tuple(scene.sweep)
        values = list(zip(*scene.sweep.values(), strict=True))
        grid[names if len(names) > 1 else names[0]] = (
            values if len(names) > 1 else [v[0] for v in values]
        )
    grid.update(scene.grid)
    if not grid:
        msg = f"{scene.path}: nothing to sweep: add a [grid] or [sweep] table"
        raise ValueError(msg)
    return grid


def _cmd_sweep(args) -> int:
    from ..plotting.sweep import plot_sweep_maps
    from ..studies.executor import Executor
    from ..studies.runner import default_out_dir
    from ..studies.scene import load_scene
    from ..studies.sweeps import sweep

    scene = load_scene(args.scene)
    grid = _sweep_grid(scene)
    out = Path(args.out) if args.out else default_out_dir(scene, sweep=True)
    executor = Executor(
        args.scheduler,
        args.workers,
        progress=False if args.quiet else None,
        max_cases=args.max_cases,
    )
    # the workers load the kernels this process compiled into numba's cache
    from ..studies.warmup import compile_kernels

    compile_kernels(sorted(scene.solvers), stream=sys.stderr)
    maps = []

    def draw(ds) -> None:  # beside sweep.nc, which it shows, under its lock
        if "U" in ds or "U_relax" in ds:  # else every case failed: nothing to map
            maps.append(plot_sweep_maps(ds, out / f"{scene.name}-sweep.png"))

    ds = sweep(
        scene.base,
        grid,
        steady=scene.steady if "steady" in scene.solvers else False,
        relax=scene.relax if "relax" in scene.solvers else False,
        points=scene.points,
        executor=executor,
        out_dir=out,
        resume=args.resume,
        then=draw,
    )
    wrote = f"{out / 'sweep.nc'}" + "".join(f" and {m}" for m in maps)
    status = ds["steady_status" if "steady_status" in ds else "relax_status"]
    rate = ds.attrs["cases_computed"] / max(ds.attrs["wall_time"], 1e-9)
    print(
        f"{status.size} cases ({ds.attrs['cases_computed']} computed) on "
        f"{ds.attrs['workers']} workers in {ds.attrs['wall_time']:.1f} s "
        f"({rate:.1f} cases/s); wrote {wrote}"
    )
    for var in ("steady_status", "relax_status"):
        if var in ds:
            bad = int((ds[var] != "converged").sum())
            if bad:
                print(f"  {bad} cases with {var} != converged", file=sys.stderr)
    return EXIT_OK


def add_scene_parsers(sub) -> None:
    """``granpde run`` and ``granpde watch``."""
    rn = sub.add_parser("run", help="run scene files, or packaged scenes by name")
    rn.add_argument(
        "scene",
        nargs="+",
        help="scene file(s), or names of packaged scenes (fig2 ... fig10, quickstart)",
    )
    rn.add_argument(
        "--out",
        help=f"output folder (default {OUT_DIR_RULE.format(name='<scene name>')}; "
        "with several scenes, one sub-folder per scene)",
    )
    rn.add_argument(
        "--overwrite",
        action="store_true",
        help="recompute the cases found in the output folder's cache and "
        "replace its outputs",
    )
    rn.add_argument(
        "--force", action="store_true", help="deprecated name of --overwrite"
    )
    rn.add_argument(
        "--watch",
        action="store_true",
        help="also show the scene's watch case as it relaxes",
    )
    rn.add_argument("--quiet", action="store_true", help="no progress bars")
    rn.set_defaults(func=_cmd_run)

    wt = sub.add_parser("watch", help="show one relaxation of a scene as it goes")
    wt.add_argument(
        "scene", help="scene file or packaged scene; its outputs.watch_case is shown"
    )
    add_io_options(wt, "folder for frames when there is no display", overwrite=False)
    wt.set_defaults(func=_cmd_watch)


def add_sweep_parser(sub) -> None:
    """``granpde sweep``."""
    sw = sub.add_parser("sweep", help="a Cartesian parameter study on Dask")
    sw.add_argument(
        "scene",
        help="scene file (or packaged scene) with a [grid] and/or [sweep] table",
    )
    sw.add_argument(
        "--workers",
        type=integer,
        default=None,
        help="LocalCluster worker processes (default: CPU count)",
    )
    sw.add_argument(
        "--scheduler",
        default=None,
        help="address of a running dask scheduler (tcp://host:port), "
        "or 'synchronous' to run in this process",
    )
    sw.add_argument(
        "--out",
        help="output folder (default "
        f"{OUT_DIR_RULE.format(name='<scene name>-sweep')})",
    )
    sw.add_argument(
        "--resume", action="store_true", help="continue an interrupted sweep in --out"
    )
    sw.add_argument(
        "--max_cases",
        type=integer,
        default=MAX_CASES,
        help=f"refuse larger studies ({MAX_CASES}); raise it on purpose",
    )
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=_cmd_sweep)
