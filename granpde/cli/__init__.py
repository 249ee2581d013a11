"""Command line: ``granpde steady | relax | compare | run | watch | sweep |
bench | stress``.

Every model parameter is an option named exactly like the parameter
(``--B31 1 --alpha_deg 80``), and every solver setting one named like its
field of :class:`~granpde.SteadySettings` / :class:`~granpde.RelaxSettings`
(``--tol``, ``--n``, ``--method``); options left out keep the defaults of those
objects. Exit statuses (also in the README):

* 0: success;
* 1: numerical failure, reported with what failed, where and when;
* 2: the command or its inputs must change (bad value, bad or foreign file,
  path not writable, folder busy, too large);
* 3: environment (scheduler unreachable, out of memory);
* 130, 143, 129: interrupted by Ctrl-C (SIGINT), SIGTERM or SIGHUP (128 +
  the signal); what was stored stays readable, marked
  ``status = "interrupted"``;
* 70: an internal error (a bug in granpde; ``--debug`` shows the traceback).

Every non-zero exit prints one line naming the thing and what is allowed, and
no traceback (``--debug`` shows one).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import re
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._version import __version__
from ..core.checks import (
    BRANCH_TIME,
    check_branch,
    check_relax,
    check_request,
    check_stability,
)

# Only light modules here (these import no numpy, numba, py-pde, xarray,
# scipy, dask or matplotlib), so that ``granpde --help`` and a bad option
# answer at once: measured 0.05-0.1 s over ``python -c pass`` (best of 5),
# against 1.5-3.7 s when every module was imported first (and 0.15-0.3 s with
# numpy). Each command imports its modules (and numpy) in its function: that
# is the reason for the imports found there.
from ..core.errors import NumericalError
from ..core.interrupt import exit_status, signal_name, terminate_as_interrupt
from ..core.params import C_NORMAL, PARAM_INFO, Params
from ..io.files import recording_command
from ..settings.specs import RelaxSettings, SteadySettings
from ..studies.executor import MAX_CASES, ExecutorError
from .warmup import PARTS

#: where a scene's outputs go without --out (runner.default_out_dir)
OUT_DIR_RULE = (
    "out/{name}/ beside a scene file; runs/out/{name}/ under the working "
    "folder for a packaged scene"
)

__all__ = ["main", "make_parser", "EXIT_OK", "EXIT_NUMERICAL", "EXIT_USAGE"]

EXIT_OK, EXIT_NUMERICAL, EXIT_USAGE, EXIT_ENVIRONMENT = 0, 1, 2, 3
EXIT_INTERRUPTED = 130
EXIT_INTERNAL = 70  # a bug in granpde (sysexits' EX_SOFTWARE): please report it


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, like every other error
    of the command, and which reads ``-1.2e1`` and ``-inf`` as values."""

    #: argparse (3.11) takes "-1.2e1" or "-1e-3" for an option, as it matches
    #: only plain negative decimals; none of granpde's options looks like this
    _NEGATIVE = re.compile(
        r"^-(\d+(_\d+)*(\.(\d+(_\d+)*)?)?|\.\d+(_\d+)*)([eE][+-]?\d+)?$"
        r"|^-(inf|infinity|nan)$",
        re.IGNORECASE,
    )

    def __init__(self, *args, **kwargs):
        # exact option names only: a prefix (--alpha for --alpha_deg) is refused,
        # as Python refuses alpha= (sub-commands' parsers are of this class too)
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self._NEGATIVE

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but an unknown option names its sub-command."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = getattr(parsed, "command", None)
            prog = f"{self.prog} {command}" if command else self.prog
            self._one_line(prog, f"unrecognized arguments: {' '.join(extras)}")
        return parsed

    def error(self, message: str):
        """One line on stderr, exit status 2 (argparse prints the usage too)."""
        self._one_line(self.prog, message)

    def _one_line(self, prog: str, message: str):
        self.exit(
            EXIT_USAGE,
            f"{prog}: error: {message} ('{prog} --help' lists the options)\n",
        )


def _integer(text: str) -> int:
    """An integer option: ``128``, ``1e3`` or ``128.0``, not ``1.5``."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value.is_integer():
        msg = f"{text!r} is not an integer"
        raise argparse.ArgumentTypeError(msg)
    return int(value)


def _add_param_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("model parameters (dimensionless)")
    defaults = Params().as_dict()
    for name, meaning in PARAM_INFO.items():
        group.add_argument(
            f"--{name}",
            type=float,
            default=None,
            metavar="X",
            help=f"{meaning}; default {defaults[name]:g}",
        )


def _add_settings_options(parser, cls, skip: Sequence[str] = ()) -> None:
    """One option per field of a settings class, named like the field, with
    the field's help text; the default (None) keeps the class's default.

    Dict-valued fields (``solver_options``) take ``KEY=VALUE`` pairs, pair
    fields (``check_every``) ``X`` or ``X,Y``.
    """
    group = parser.add_argument_group(f"{cls.__name__} (solver settings)")
    for name in cls.names():
        if name in skip:
            continue
        kind, help_text = cls.spec(name).kind, cls.help(name)
        option = f"--{name}"
        if kind is bool:
            group.add_argument(
                option, action=argparse.BooleanOptionalAction, help=help_text
            )
        elif kind is tuple:
            group.add_argument(
                option,
                type=_key_value,
                nargs="+",
                action="extend",
                metavar="KEY=VALUE",
                help=help_text,
            )
        elif kind is object:
            group.add_argument(option, type=_numbers, metavar="X[,Y]", help=help_text)
        else:
            kind = _integer if kind is int else kind
            group.add_argument(option, type=kind, metavar="X", help=help_text)


def _key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE``, VALUE read as JSON (numbers, true/false, lists) or else
    as a string: ``adaptive=false``, ``method=BDF``."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        msg = f"{text!r} is not KEY=VALUE"
        raise argparse.ArgumentTypeError(msg)
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


def _numbers(text: str) -> float | tuple[float, ...]:
    """``X`` or ``X,Y``: a number or a pair of numbers."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        msg = f"{text!r} is not a number or a pair X,Y of numbers"
        raise argparse.ArgumentTypeError(msg) from None
    return values[0] if len(values) == 1 else values


def _add_io_options(parser, out_help: str, *, overwrite=True, quiet="no progress bar"):
    """The --out, --overwrite and --quiet options most commands share."""
    parser.add_argument("--out", help=out_help)
    if overwrite:
        parser.add_argument(
            "--overwrite", action="store_true", help="replace --out if it exists"
        )
    if quiet:
        parser.add_argument("--quiet", action="store_true", help=quiet)


def _params(args: argparse.Namespace) -> Params:
    changes = {k: getattr(args, k) for k in PARAM_INFO if getattr(args, k) is not None}
    return Params().replace(**changes)


def _settings(args: argparse.Namespace, cls, **forced):
    given = {k: getattr(args, k, None) for k in cls.names()}
    return cls(**{k: v for k, v in given.items() if v is not None}, **forced)


def _check_out(path: str | None, overwrite: bool) -> None:
    if path is None:
        return
    from ..io.files import check_output_path

    if Path(path).suffix not in (".nc", ".nc4", ".netcdf"):
        msg = f"--out {path!r}: expected a NetCDF file name ending in .nc"
        raise ValueError(msg)
    check_output_path(path, overwrite, probe=True)


def _summary(ds, label: str) -> list[str]:
    import numpy as np

    from ..io.netcdf import last_frame

    U, phi = last_frame(ds, "U"), last_frame(ds, "phi")
    yU = U[U.dims[0]].values
    i = int(np.argmax(U.values))
    return [
        f"{label}: status={ds.attrs.get('status', 'converged')}  "
        f"time={ds.attrs['wall_time'] * 1e3:.1f} ms",
        f"  peak U = {float(U.values[i]):.6g} at y = {yU[i]:.4f}",
        f"  phi at plates: bottom {float(phi.values[0]):.6g}, "
        f"top {float(phi.values[-1]):.6g}"
        f" (first/last point, y = {float(phi[phi.dims[0]][0]):.4f}/"
        f"{float(phi[phi.dims[0]][-1]):.4f})",
        f"  mean phi = {_mean_phi(ds, phi):.12g}",
    ]


def _mean_phi(ds, phi) -> float:
    import numpy as np

    if "dphi_dy" in ds:  # steady mesh: integrate the solver's C1 cubic exactly
        from ..steady.solve import SteadyInterpolant

        return SteadyInterpolant(ds).mean_phi()
    return float(np.mean(phi.values))  # cell averages of the relaxation grid


def _cmd_steady(args) -> int:
    from ..io.netcdf import write_netcdf
    from ..steady.solve import solve_steady

    p = _params(args)
    settings = _settings(args, SteadySettings)
    _check_out(args.out, args.overwrite)
    initial = _initial(args.initial, "steady")
    _compile(["steady"])
    ds = solve_steady(p, settings, initial=initial)
    print("\n".join(_summary(ds, "steady")))
    if args.out:
        write_netcdf(ds, args.out, overwrite=args.overwrite)
        print(f"wrote {args.out}")
    return 0


def _cmd_relax(args) -> int:
    p = _params(args)
    settings = _settings(args, RelaxSettings)
    # before the solver's imports: refused at once (relax checks it again)
    check_relax(settings.n, settings.max_frames if settings.keep_trajectory else 1)
    from ..relaxation.relax import relax

    _check_out(args.out, args.overwrite)
    initial = _initial(args.initial, "relax")
    _compile(["relax", "steady"] if args.compare else ["relax"])
    ds = relax(
        p,
        settings,
        initial=initial,
        out=args.out,
        overwrite=args.overwrite,
        progress=False if args.quiet else None,
    )
    lines = _summary(ds, f"relax (n={settings.n}, {settings.resolved_method})")
    lines.append(
        f"  residual {ds.attrs['final_residual']:.3g} "
        f"at t = {ds.attrs['t_final']:.4g}, "
        f"{ds.attrs['steps']} steps, {ds.sizes['t']} frames"
    )
    print("\n".join(lines))
    if args.out:
        print(f"wrote {args.out}")
    if args.compare:
        from ..analysis.compare import compare

        c = compare(ds)
        print(
            f"  vs steady: max |dU|/max U = {float(c.diff_max_rel_U):.3g}, "
            f"max |dphi| = {float(c.diff_max_phi):.3g}"
        )
    return 0


def _initial(path: str | None, command: str):
    """The ``--initial`` file: a granpde trajectory (its last frame) or steady
    file, read whole (so that ``--out`` may replace it); a trajectory that
    stopped early (interrupted, failed) is a valid restart."""
    if path is None:
        return None
    ds = _load(path, "--initial")
    missing = [v for v in ("U", "phi") if v not in ds]
    if missing:
        msg = (
            f"--initial file {path!r} is not a granpde trajectory or steady file: "
            f"it lacks {' and '.join(missing)}"
        )
        raise ValueError(msg)
    if command == "steady" and "y_face" in ds.dims:
        msg = (
            f"--initial file {path!r} is a relaxation trajectory; 'granpde steady' "
            "starts from a steady file ('granpde steady --out'), 'granpde relax "
            "--initial' from either"
        )
        raise ValueError(msg)
    return ds


def _load(path: str, what: str):
    """The NetCDF file ``path`` read whole; ``what`` names it in the errors."""
    import xarray as xr

    if not Path(path).is_file():
        msg = f"{what} file {path!r} does not exist"
        raise FileNotFoundError(msg)
    try:
        return xr.load_dataset(path)
    except Exception as err:
        msg = f"{what} file {path!r} is not a readable NetCDF file: {err}"
        raise ValueError(msg) from err


def _compile(parts) -> None:
    """The kernels of the solver parts compiled (or loaded) before the timed
    work, with a line on stderr when they are compiled."""
    from .warmup import compile_kernels

    compile_kernels(sorted(parts))


#: the solver parts whose kernels a command compiles before its work
_PARTS = {"steady": ["steady"], "run": PARTS, "sweep": PARTS, "warmup": PARTS}


def _announce(args) -> None:
    """The compiling notice at once (milliseconds, before the imports) when
    the command's kernels are not in numba's cache yet."""
    from .warmup import announce

    parts = _PARTS.get(args.command, [])
    if args.command == "relax":
        parts = ["relax", "steady"] if args.compare else ["relax"]
    if parts:
        announce(parts)


def _cmd_warmup(args) -> int:
    from .warmup import compile_kernels

    result = compile_kernels(PARTS)
    what = ", ".join(result["compiled"]) or "nothing (all cached)"
    print(f"compiled {what} in {result['seconds']:.1f} s")
    return 0


def _open(path: str, what: str):
    """A granpde result file, checked: it exists, is NetCDF, has U and phi and
    the parameters, and is converged."""
    ds = _load(path, what)
    missing = [v for v in ("U", "phi") if v not in ds]
    missing += [p for p in Params.names() if p not in ds.attrs]
    if missing:
        msg = (
            f"{what} file {path!r} is not a granpde result: it lacks "
            f"{', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}"
        )
        raise ValueError(msg)
    if not int(ds.attrs.get("converged", 0)):
        msg = f"{what} file {path!r} is not a converged result (converged = 0)"
        raise ValueError(msg)
    return ds


def _cmd_compare(args) -> int:
    from ..analysis.compare import compare

    relaxed = _open(args.relaxed, "relaxed")
    steady = _open(args.steady, "steady") if args.steady else None
    if "y_face" not in relaxed.dims:
        msg = f"relaxed file {args.relaxed!r} is not a 'granpde relax' result"
        raise ValueError(msg)
    c = compare(relaxed, steady)
    for name in c.data_vars:
        print(f"{name:14s} {float(c[name]):.6g}   ({c[name].attrs['long_name']})")
    return 0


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
    _compile({part for scene in scenes for part in scene.solvers})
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

    from ..plotting.figures import ProfilePlotTracker, case_caption
    from ..relaxation.relax import relax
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
        out_dir=folder, interrupts=interrupts, case=case_caption(p.as_dict())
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


def _cmd_bench(args) -> int:
    from ..studies.bench import run_bench

    start = time.perf_counter()
    result = run_bench(
        args.out, quick=args.quick, echo=not args.quiet, overwrite=args.overwrite
    )
    print(
        f"wrote {args.out}: workprecision.csv, cost.csv, "
        f"{len(result['figures'])} PNG, summary.md "
        f"({time.perf_counter() - start:.0f} s)"
    )
    return EXIT_OK


def _cmd_stress(args) -> int:
    from ..studies.executor import Executor
    from ..studies.stress import run_stress

    executor = Executor(workers=args.workers, progress=False)
    run_stress(
        args.out,
        quick=args.quick,
        executor=executor,
        echo=not args.quiet,
        overwrite=args.overwrite,
    )
    print(f"wrote {args.out}: stress.csv, stress-map.png, stress.md")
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
    from ..plotting.figures import plot_sweep_maps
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
    _compile(scene.solvers)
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


# -- calibration: sensitivity and fit ------------------------------------------------
def _calibration_outputs(
    out_dir: str, names: Sequence[str], overwrite: bool, owner: str
):
    """The outputs of ``fit`` or ``sensitivity`` in folder ``out_dir``, as a set
    (:class:`granpde.io.files.OutputSet`): locked, checked and proved writable
    on entering, before any work; written together by its ``commit``."""
    from ..io.files import OutputSet

    return OutputSet(out_dir, list(names), overwrite, owner=owner)


def _check_cells(kind: str, args) -> None:
    """``--n`` of ``sensitivity`` or ``fit`` against the memory before the
    solver's imports: refused at once (the functions check it again, with
    the data's rows for fit)."""
    n = RelaxSettings().n if args.n is None else args.n
    n = RelaxSettings.check_field("n", n, kind)
    check_request(kind, f"n={n}", n=n, names=12, free=1, rows=0)


def _cmd_sensitivity(args) -> int:
    _check_cells("sensitivity", args)
    names = ["sensitivity.nc", "sensitivity.png"]
    with _calibration_outputs(args.out, names, args.overwrite, "sensitivity") as out:
        return _sensitivity(args, out)


def _sensitivity(args, outputs) -> int:
    import numpy as np

    from ..analysis.sensitivity import sensitivity
    from ..io.netcdf import netcdf_bytes
    from ..plotting.figures import plot_sensitivity

    p = _params(args)
    ds = sensitivity(p, args.names, n=args.n, method=args.method)
    outputs.write_bytes("sensitivity.nc", netcdf_bytes(ds))
    outputs.write_with("sensitivity.png", lambda path: plot_sensitivity(ds, path))
    nc, png = outputs.commit()
    peak = np.abs(ds["dU_dp_normalised"]).max("y_face").values
    peak_phi = np.abs(ds["dphi_dp_normalised"]).max("y").values
    n = ds.sizes["y"]
    print(
        f"sensitivity ({ds.attrs['method']}) at n = {n} "
        f"({ds.attrs['wall_time'] * 1e3:.0f} ms)"
    )
    print("  parameter   max|norm. dU|  max|norm. dphi|")
    for q, a, b in zip(ds["param"].values, peak, peak_phi, strict=True):
        print(f"  {q:10s}  {a:12.4g}  {b:14.4g}")
    for var in ("dU_dp_normalised", "dphi_dp_normalised"):
        if "comment" in ds[var].attrs:  # max|X| = 0: not divided by it
            print(f"  note: {ds[var].attrs['long_name']}: {ds[var].attrs['comment']}")
    print(f"wrote {nc} and {png}")
    return 0


def _cmd_fit(args) -> int:
    _check_cells("fit", args)
    names = ["fit.json", "fit.nc", "fit.png"]
    with _calibration_outputs(args.out, names, args.overwrite, "fit") as outputs:
        return _fit(args, outputs)


def _fit(args, outputs) -> int:
    from ..analysis.fit import fit
    from ..io.netcdf import netcdf_bytes
    from ..plotting.figures import plot_fit

    start = _params(args)
    if args.bounds:
        bounds = _parse_bounds(args.bounds)
    else:
        bounds = None
    result = fit(
        args.data, args.free, start, bounds=bounds, n=args.n, starts=args.starts
    )
    outputs.write_bytes("fit.json", (result.to_json() + "\n").encode())
    outputs.write_bytes("fit.nc", netcdf_bytes(result.to_dataset()))
    outputs.write_with("fit.png", lambda path: plot_fit(result, path))
    js, nc, png = outputs.commit()
    print(result)
    print(f"wrote {js}, {nc} and {png}")
    return 0 if result.success else 1


def _parse_bounds(text: str) -> dict:
    """``"Br:-50:0,phi_c:0.6:"`` -> {"Br": (-50, 0), "phi_c": (0.6, None)}.

    An empty end is open; NaN, an inverted pair and a name given twice are
    refused (fit checks the names and the physical ranges).
    """
    import math

    out = {}
    for item in text.split(","):
        parts = [s.strip() for s in item.strip().split(":")]
        if len(parts) != 3:
            msg = f"--bounds {item!r}: expected NAME:LOW:HIGH (either may be empty)"
            raise ValueError(msg)
        name, lo, hi = parts
        if name in out:
            msg = f"--bounds: {name!r} is given twice ({text!r}); give each name once"
            raise ValueError(msg)
        try:
            pair = (float(lo) if lo else None, float(hi) if hi else None)
        except ValueError as err:
            msg = f"--bounds {item!r}: LOW and HIGH must be numbers or empty"
            raise ValueError(msg) from err
        if any(v is not None and math.isnan(v) for v in pair):
            msg = f"--bounds {item!r}: NaN is not a bound; leave an open end empty"
            raise ValueError(msg)
        if None not in pair and not pair[0] < pair[1]:
            msg = f"--bounds {item!r}: LOW {pair[0]:g} must be below HIGH {pair[1]:g}"
            raise ValueError(msg)
        out[name] = pair
    return out


def _add_n_option(parser) -> None:
    """``--n`` of the discrete model, with RelaxSettings' help and default."""
    parser.add_argument(
        "--n", type=_integer, default=None, metavar="X", help=RelaxSettings.help("n")
    )


def _add_calibration_parsers(sub) -> None:
    """The ``sensitivity`` and ``fit`` sub-commands."""
    se = sub.add_parser(
        "sensitivity", help="derivatives of the steady profiles by every parameter"
    )
    _add_param_options(se)
    se.add_argument(
        "--names",
        default=None,
        help="comma-separated parameters (default: all twelve), e.g. B31,Br",
    )
    _add_n_option(se)
    se.add_argument(
        "--method",
        choices=("finite-volume", "collocation"),
        default="finite-volume",
        help="the discretisation differentiated: the relaxation's n cells, or "
        "the spectral-element collocation (evaluated on the n-cell grid, with "
        "per-derivative error estimates)",
    )
    se.add_argument("--out", default="runs/out/sensitivity", help="output folder")
    se.add_argument("--overwrite", action="store_true", help="replace outputs")
    se.set_defaults(func=_cmd_sensitivity)

    ft = sub.add_parser("fit", help="fit parameters to measured steady profiles")
    ft.add_argument(
        "data", help="NetCDF or CSV file with y, U and/or phi (U_sigma, phi_sigma)"
    )
    ft.add_argument(
        "--free", required=True, help="comma-separated parameters to fit, e.g. B31,Br"
    )
    _add_param_options(ft)
    ft.add_argument(
        "--bounds", default=None, help="extra bounds NAME:LOW:HIGH,... e.g. Br:-50:0"
    )
    _add_n_option(ft)
    ft.add_argument(
        "--starts",
        type=_integer,
        default=1,
        help="number of starts, 1 to 100 (1; >1 scatters them around the start)",
    )
    ft.add_argument("--out", default="runs/out/fit", help="output folder")
    ft.add_argument("--overwrite", action="store_true", help="replace outputs")
    ft.set_defaults(func=_cmd_fit)


def _add_solver_parsers(sub) -> None:
    """``granpde steady`` and ``granpde relax``."""
    st = sub.add_parser("steady", help="solve the steady boundary-value problem")
    _add_param_options(st)
    _add_settings_options(st, SteadySettings)
    _add_io_options(st, "write the profiles to this NetCDF file", quiet="")
    st.add_argument(
        "--initial",
        metavar="FILE.nc",
        help="start Newton from a steady file (granpde steady --out), e.g. a "
        "neighbouring case",
    )
    st.set_defaults(func=_cmd_steady)

    rx = sub.add_parser("relax", help="relax from a uniform state to steady state")
    _add_param_options(rx)
    _add_settings_options(rx, RelaxSettings)
    _add_io_options(rx, "write the trajectory to this NetCDF file")
    rx.add_argument(
        "--initial",
        metavar="FILE.nc",
        help="start from the last frame of a trajectory (granpde relax --out, "
        "also an interrupted one) or from a steady file; interpolated onto "
        "--n cells, phi rescaled to the mean N",
    )
    rx.add_argument(
        "--compare",
        action="store_true",
        help="also solve the steady problem and print the differences",
    )
    rx.set_defaults(func=_cmd_relax)


def _add_scene_parsers(sub) -> None:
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
    _add_io_options(wt, "folder for frames when there is no display", overwrite=False)
    wt.set_defaults(func=_cmd_watch)


def _add_study_parsers(sub) -> None:
    """``granpde bench``, ``granpde stress`` and ``granpde sweep``."""
    bn = sub.add_parser("bench", help="work-precision and cost of every solver path")
    bn.add_argument("--quick", action="store_true", help="fewer repetitions, smaller n")
    bn.add_argument("--out", default="runs/out/bench", help="output folder")
    bn.add_argument("--overwrite", action="store_true", help="replace outputs")
    bn.add_argument("--quiet", action="store_true", help="print only the summary")
    bn.set_defaults(func=_cmd_bench)

    ss = sub.add_parser("stress", help="both solvers over parameter-space corners")
    ss.add_argument("--quick", action="store_true", help="78 cases, not 213")
    ss.add_argument("--out", default="runs/out/stress", help="output folder")
    ss.add_argument("--overwrite", action="store_true", help="replace outputs")
    ss.add_argument("--workers", type=_integer, default=2, help="processes (2)")
    ss.add_argument("--quiet", action="store_true", help="print only the report")
    ss.set_defaults(func=_cmd_stress)

    sw = sub.add_parser("sweep", help="a Cartesian parameter study on Dask")
    sw.add_argument(
        "scene",
        help="scene file (or packaged scene) with a [grid] and/or [sweep] table",
    )
    sw.add_argument(
        "--workers",
        type=_integer,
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
        type=_integer,
        default=MAX_CASES,
        help=f"refuse larger studies ({MAX_CASES}); raise it on purpose",
    )
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=_cmd_sweep)


# -- stability and branches ------------------------------------------------------
def _cmd_stability(args) -> int:
    p = _params(args)
    settings = _settings(args, RelaxSettings, method="ptc", keep_trajectory=False)
    # the sizes before the solver's imports: refused at once (stability
    # checks them again, for Python's callers)
    check_stability(settings.n, args.modes, True)
    import numpy as np

    from ..analysis.stability import stability
    from ..io.netcdf import netcdf_bytes
    from ..plotting.figures import plot_stability

    names = ["stability.nc", "stability.png"]
    with _calibration_outputs(args.out, names, args.overwrite, "stability") as out:
        ds = stability(p, settings=settings, modes=args.modes)
        out.write_bytes("stability.nc", netcdf_bytes(ds))
        out.write_with("stability.png", lambda path: plot_stability(ds, path))
        nc, png = out.commit()
    a = ds.attrs
    print(
        f"stability at n = {a['n']}, mobility {a['mobility']:g} "
        f"({a['wall_time'] * 1e3:.0f} ms)"
    )
    # d ln(rate)/d ln(mobility): 1 for a phi (pseudo-time) mode, 0 for a U
    # (physical-time) mode; from left and right eigenvectors of a non-normal
    # matrix, so it may leave [0, 1] (1.001-1.059 measured on the base case)
    print("  mode   growth rate    frequency  dln(rate)/dln(mobility)")
    rate, freq = ds["growth_rate"].values, ds["frequency"].values

    def pair(i):  # modes i and i + 1 are complex conjugates
        return i + 1 < rate.size and freq[i] and freq[i + 1] == -freq[i]

    for i in range(ds.sizes["mode"]):
        if i and pair(i - 1):
            continue  # the conjugate of the pair printed on the row above
        f = f"+-{abs(freq[i]):.4g}" if freq[i] else "0"
        label = f"{i}-{i + 1}" if pair(i) else f"{i}"
        print(
            f"  {label:>4s}  {rate[i]:12.6g}  {f:>11s}  "
            f"{float(ds['pseudo_time_share'][i]):23.3f}"
        )
    if np.any(freq != 0):
        print("  +-: a complex-conjugate pair rate +- i frequency, one row")
    print(
        f"  relaxation time {float(ds['relaxation_time']):.6g}; leading growth "
        f"rate at 2n = {2 * a['n']}: {a['leading_growth_rate_2n']:.6g} "
        f"(change {a['growth_rate_change_2n']:.2g})"
    )
    print("  excluded: the conserved-mass mode (eigenvalue 0)")
    print(f"wrote {nc} and {png}")
    return 0


def _cmd_branch(args) -> int:
    p = _params(args)
    # the sizes before the solver's imports: refused at once (branch checks
    # them again, for Python's callers)
    cells = args.stability_n or 0
    if args.method == "finite-volume":
        cells = max(cells, 256 if args.n is None else args.n)
    check_branch(args.points, args.max_points, cells)
    import numpy as np

    from ..analysis.branch import BranchError, branch
    from ..io.netcdf import netcdf_bytes
    from ..plotting.figures import plot_branch

    names = ["branch.nc", "branch.png"]
    with _calibration_outputs(args.out, names, args.overwrite, "branch") as out:

        def write(ds):
            out.write_bytes("branch.nc", netcdf_bytes(ds))
            out.write_with("branch.png", lambda path: plot_branch(ds, path))
            return out.commit()

        try:
            ds = branch(
                p,
                args.name,
                args.stop,
                method=args.method,
                n=args.n,
                stability_n=None if args.stability_n == 0 else args.stability_n,
                points=args.points,
                max_points=args.max_points,
                max_time=args.max_time,
                max_memory=args.max_memory,
            )
        except BranchError as err:
            if err.partial is not None and err.partial.sizes["point"]:
                nc, _ = write(err.partial)
                print(f"wrote the branch up to the failure to {nc}")
            raise
        nc, png = write(ds)
    name = args.name
    print(
        f"branch in {name} from {ds.attrs['start']:g} to {ds.attrs['stop']:g} "
        f"({ds.attrs['method']}): {ds.sizes['point']} points, "
        f"{ds.attrs['fold_count']} fold(s) ({ds.attrs['wall_time'] * 1e3:.0f} ms)"
    )
    rate = ds["growth_rate"].values if "growth_rate" in ds else None
    print(f"  {name:>10s}      peak U  phi bottom     phi top  growth rate")
    for i in range(ds.sizes["point"]):
        g = f"{rate[i]:11.5g}" if rate is not None else "          -"
        mark = "  fold after this point" if bool(ds["fold"][i]) else ""
        if not bool(ds["physical"][i]):
            mark += "  phi outside [0, 1]"
        print(
            f"  {float(ds[name][i]):10.5g}  {float(ds['peak_U'][i]):10.5g}  "
            f"{float(ds['phi_bottom'][i]):10.5g}  {float(ds['phi_top'][i]):10.5g}  "
            f"{g}{mark}"
        )
    for value in np.atleast_1d(ds.attrs.get("fold_values", [])):
        print(f"  fold at {name} = {float(value):.10g}")
    print(f"wrote {nc} and {png}")
    return 0


def _add_stability_parsers(sub) -> None:
    """``granpde stability`` and ``granpde branch``."""
    sb = sub.add_parser(
        "stability", help="eigenvalues of the relaxation at the steady state"
    )
    _add_param_options(sb)
    group = sb.add_argument_group("RelaxSettings (the steady state and the grid)")
    for name in ("n", "mobility", "tol"):
        kind = RelaxSettings.spec(name).kind
        group.add_argument(
            f"--{name}",
            type=_integer if kind is int else kind,
            metavar="X",
            help=RelaxSettings.help(name),
        )
    sb.add_argument(
        "--modes",
        type=_integer,
        default=6,
        help="number of eigenvalues, slowest first (6)",
    )
    sb.add_argument("--out", default="runs/out/stability", help="output folder")
    sb.add_argument("--overwrite", action="store_true", help="replace outputs")
    sb.set_defaults(func=_cmd_stability)

    br = sub.add_parser(
        "branch", help="steady states as one parameter moves (continuation, folds)"
    )
    br.add_argument(
        "--name", required=True, help="the parameter that moves, e.g. alpha_deg"
    )
    br.add_argument("--stop", required=True, type=float, help="its end value")
    _add_param_options(br)
    br.add_argument(
        "--method",
        default="auto",
        help="steady discretisation: auto (collocation if available), collocation "
        "or finite-volume",
    )
    br.add_argument(
        "--n",
        type=_integer,
        default=None,
        help="cells of --method finite-volume (256; a warning with another method)",
    )
    br.add_argument(
        "--stability_n",
        type=_integer,
        default=128,
        help="cells of the growth-rate grid (128; 0: no growth rates)",
    )
    br.add_argument("--points", type=_integer, default=201, help="profile points (201)")
    br.add_argument(
        "--max_points",
        type=_integer,
        default=200,
        help="most points on the branch (200)",
    )
    br.add_argument(
        "--max_time",
        type=float,
        default=BRANCH_TIME,
        metavar="SECONDS",
        help=f"time budget: the branch ends where it is spent, with its points so "
        f"far and the reason, exit 1 ({BRANCH_TIME:g})",
    )
    br.add_argument(
        "--max_memory",
        type=float,
        default=None,
        metavar="BYTES",
        help="memory budget of the process, like --max_time (default: its memory "
        "now plus 80%% of the memory available)",
    )
    br.add_argument("--out", default="runs/out/branch", help="output folder")
    br.add_argument("--overwrite", action="store_true", help="replace outputs")
    br.set_defaults(func=_cmd_branch)


def make_parser() -> argparse.ArgumentParser:
    """The ``granpde`` argument parser."""
    parser = _Parser(
        prog="granpde",
        description="Gravity-driven granular flow between inclined plates "
        "(model of Wu, Aubry, Antaki & Massoudi).",
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of an error"
    )
    parser.add_argument("--version", action="version", version=f"granpde {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    _add_solver_parsers(sub)
    _add_scene_parsers(sub)
    _add_study_parsers(sub)
    cp = sub.add_parser("compare", help="compare a relaxed result with the steady one")
    cp.add_argument("relaxed", help="NetCDF file written by 'granpde relax'")
    cp.add_argument(
        "steady",
        nargs="?",
        help="NetCDF file written by 'granpde steady' (solved if omitted)",
    )
    cp.set_defaults(func=_cmd_compare)
    _add_calibration_parsers(sub)
    _add_stability_parsers(sub)
    wu = sub.add_parser(
        "warmup",
        help="compile the solvers' kernels into numba's cache (once per install; "
        "every command does it when needed)",
    )
    wu.set_defaults(func=_cmd_warmup)
    return parser


#: the commands whose --out is one file (the others write a folder)
_FILE_OUT = ("steady", "relax")


def _check_out_given(args: argparse.Namespace) -> None:
    """An empty ``--out`` is refused by every command alike (``fit --out ''``
    wrote into the working folder, ``steady --out ''`` was refused)."""
    out = getattr(args, "out", None)
    if out is not None and not str(out).strip():
        what = "file" if args.command in _FILE_OUT else "folder"
        msg = f"--out {out!r} is empty: give a {what} name"
        raise ValueError(msg)


def _folders_to_create(args: argparse.Namespace) -> list[Path]:
    """The folders of ``--out`` that do not exist yet, deepest first: a
    command that fails removes those it created and left empty (a failed
    ``steady --out a/b/s.nc`` left ``a/b``)."""
    out = getattr(args, "out", None)
    if not out or not str(out).strip():
        return []
    folder = Path(out)
    if args.command in _FILE_OUT:
        folder = folder.parent
    missing = []
    for path in (folder, *folder.parents):
        if path.exists() or path.is_symlink():
            break
        missing.append(path)
    return missing


def _remove_empty(folders: Sequence[Path]) -> None:
    """Remove the ``folders`` (deepest first) that exist and are empty."""
    import os

    for path in folders:
        try:
            os.rmdir(path)  # only an empty folder: what a failure wrote stays
        except OSError:
            pass


def _exit_status(err: BaseException) -> tuple[int, str]:
    """The exit status of an exception and the word that introduces it."""
    import errno

    if isinstance(err, NumericalError):
        return EXIT_NUMERICAL, "numerical failure"
    if isinstance(err, KeyboardInterrupt):
        status = exit_status(err)
        if status == EXIT_INTERRUPTED:
            return status, "interrupted"
        return status, f"interrupted ({signal_name(status - 128)})"
    if isinstance(err, (ExecutorError, MemoryError)) or _killed_worker(err):
        return EXIT_ENVIRONMENT, "environment"
    if isinstance(err, OSError) and err.errno in (errno.ENOMEM, errno.ENOSPC):
        return EXIT_ENVIRONMENT, "environment"
    if isinstance(err, (ValueError, TypeError, OverflowError, OSError)):
        return EXIT_USAGE, "error"
    return EXIT_INTERNAL, f"internal error ({type(err).__name__}; --debug shows where)"


def _killed_worker(err: BaseException) -> bool:
    """Dask's ``KilledWorker`` (its workers died running a task again and
    again), wherever it was not turned into an ExecutorError: known by its
    class, without importing distributed."""
    kind = type(err)
    return kind.__name__ == "KilledWorker" and kind.__module__.startswith("distributed")


#: the Python keywords in the library's messages, as the command's options
_OPTION_WORDS = re.compile(r"\b(overwrite|resume)=True\b")


def _message(err: BaseException) -> str:
    """The error's line, in the command's words (``--overwrite``, not
    ``overwrite=True``)."""
    return _OPTION_WORDS.sub(r"--\1", _error_text(err))


def _error_text(err: BaseException) -> str:
    if _killed_worker(err):
        from ..studies.executor import _killed

        return _killed(err)  # one line, not Dask's paragraph
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        if repr(str(err.filename)) in err.strerror:  # granpde's own: it names it
            return err.strerror
        return f"{err.filename}: {err.strerror}"
    text = str(err) or type(err).__name__
    kept = getattr(err, "partial_path", None)
    if kept is not None:
        text += f"; the frames so far are in {kept}"
    return text


def _warning_line(command: str):
    """A ``warnings.showwarning`` that prints one line, like the errors."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"granpde {command}: warning: {message}", file=sys.stderr)

    return show


class _QuietEnd:
    """The command's last line goes out whole, and a Ctrl-C (or SIGTERM,
    SIGHUP) after it ends the process at once and quietly.

    Once the last line is out, a Ctrl-C would otherwise land in whatever runs
    at interpreter exit (atexit, thread shutdown) as "Exception ignored ...
    KeyboardInterrupt" and be lost (exit 0); during the line it would cut it
    short. Now a Ctrl-C while the line is printed waits for it; after a
    success the process exits 130 (143 for SIGTERM, 129 for SIGHUP) with one
    line saying the outputs are complete; after a failure (whose line is
    printed) it keeps its status. The handlers are set as the command
    returns (:meth:`arm`), so no signal finds the default action on the way
    to the last line, and the program then ends here (:func:`os._exit`, after
    the exit handlers) rather than in the interpreter's shut-down, where it
    would find it again.
    Only for the program itself (``argv`` None, in the main thread): a Python
    caller keeps its own SIGINT handler.

    Args:
        command: the sub-command, for the line.
        program: whether ``main`` runs as the ``granpde`` program.
    """

    def __init__(self, command: str, *, program: bool):
        import threading

        self.active = program and threading.current_thread() is threading.main_thread()
        self.command, self.status = command, EXIT_OK
        self.printing, self.pending, self.armed = True, None, False

    @property
    def ok(self) -> bool:
        return self.status == EXIT_OK

    def arm(self) -> None:
        """From now on a signal waits for the last line (called as the
        command returns, still inside :func:`terminate_as_interrupt`, which
        then leaves these handlers in place: no moment with the default
        action, which would kill the process without a word)."""
        if self.active and not self.armed:
            import signal

            from ..core.interrupt import TERMINATING

            signal.signal(signal.SIGINT, self._handler)
            for signum in TERMINATING:
                if signal.getsignal(signum) is not signal.SIG_IGN:  # nohup
                    signal.signal(signum, self._handler)
            self.armed = True

    def __call__(self, status: int) -> _QuietEnd:
        """The exit status decided; then ``with`` around the last line."""
        self.status, self.printing = status, True
        return self

    def __enter__(self) -> _QuietEnd:
        self.arm()
        return self

    def __exit__(self, *exc) -> None:
        self.printing = False
        if self.pending is not None:
            self._exit(self.pending)
        if self.active and exc[0] is None:
            # the process ends here, not in the interpreter's shut-down: that
            # restores the default action of every signal before it tears
            # down the modules (numba, xarray, Dask: a second or more), and a
            # SIGTERM then killed a finished command without a word, its
            # exit status lost; the exit handlers (atexit) still run, with
            # the handlers above in place
            import atexit

            atexit._run_exitfuncs()
            self._exit(None)

    def _handler(self, signum, frame) -> None:
        if self.printing:
            self.pending = signum  # the line first
        else:
            self._exit(signum)

    def _exit(self, signum: int | None) -> None:
        """End the process: with ``status``, or stopped by ``signum``."""
        import os

        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except (OSError, ValueError, RuntimeError):
            pass
        status = self.status
        if signum is not None and self.ok:  # a success, stopped at its end
            status = 128 + int(signum)  # 128 + signal, one line
            what = "Ctrl-C" if status == EXIT_INTERRUPTED else signal_name(signum)
            word = "interrupted" + ("" if status == EXIT_INTERRUPTED else f" ({what})")
            line = (
                f"granpde {self.command}: {word}: {what} after the command had "
                "finished; its outputs are complete\n"
            )
            os.write(2, line.encode())  # not sys.stderr: it may be mid-write
        os._exit(status)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``granpde`` command; returns the exit status."""
    program = argv is None  # the granpde command, not a call from Python
    argv = sys.argv[1:] if argv is None else list(argv)
    args = make_parser().parse_args(argv)
    start = time.perf_counter()
    created = _folders_to_create(args)
    stops = terminate_as_interrupt() if program else contextlib.nullcontext()
    # the program ends in ``end`` (``os._exit`` once its last line is out)
    end = _QuietEnd(args.command, program=program)
    try:
        _check_out_given(args)
        with stops, warnings.catch_warnings(), recording_command(argv):
            warnings.simplefilter("default")  # show each warning once
            # as Python's own filters do: a developer's diagnostic (an
            # iterator a signal left unclosed), not the user's
            warnings.simplefilter("ignore", ResourceWarning)
            warnings.showwarning = _warning_line(args.command)
            _announce(args)
            try:
                code = args.func(args)
            except BaseException:
                _remove_empty(created)
                raise
            finally:
                end.arm()
        with end(code):
            print(f"total {time.perf_counter() - start:.2f} s")
            sys.stdout.flush()
    except BrokenPipeError:
        # the reader went away (``granpde ... | head``): not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        with end(141):
            return 141
    except (Exception, KeyboardInterrupt) as err:
        if getattr(args, "debug", False):
            raise
        status, kind = _exit_status(err)
        with end(status):
            print(f"granpde {args.command}: {kind}: {_message(err)}", file=sys.stderr)
        return status
    return code


if __name__ == "__main__":
    sys.exit(main())
