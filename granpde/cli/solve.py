"""``granpde steady``, ``granpde relax`` and ``granpde compare``: one case
solved, relaxed, or the two results compared; their summaries and the
checks of their files (``--out``, ``--initial``, the compared results)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..core.checks import check_relax
from ..core.params import Params
from ..settings.relax import RelaxSettings
from ..settings.steady import SteadySettings
from .exits import EXIT_OK
from .options import (
    add_io_options,
    add_param_options,
    add_settings_options,
    params_of,
    settings_of,
)

__all__ = ["add_solver_parsers", "add_compare_parser"]


def _check_out(path: str | None, overwrite: bool) -> None:
    if path is None:
        return
    from ..io.atomic import check_output_path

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
    # the options checked before the solver's imports (1 s of CPU): a wrong
    # one is refused at once, as by relax
    p = params_of(args)
    settings = settings_of(args, SteadySettings)
    _check_out(args.out, args.overwrite)
    initial = _initial(args.initial, "steady")
    from ..io.netcdf import write_netcdf
    from ..steady.solve import solve_steady
    from ..studies.warmup import compile_kernels

    compile_kernels(["steady"], stream=sys.stderr)
    ds = solve_steady(p, settings, initial=initial)
    print("\n".join(_summary(ds, "steady")))
    if args.out:
        write_netcdf(ds, args.out, overwrite=args.overwrite)
        print(f"wrote {args.out}")
    return EXIT_OK


def _cmd_relax(args) -> int:
    p = params_of(args)
    settings = settings_of(args, RelaxSettings)
    # before the solver's imports: refused at once (relax checks it again)
    check_relax(settings.n, settings.max_frames if settings.keep_trajectory else 1)
    from ..relaxation.run import relax

    _check_out(args.out, args.overwrite)
    initial = _initial(args.initial, "relax")
    parts = ["relax", "steady"] if args.compare else ["relax"]
    from ..studies.warmup import compile_kernels

    compile_kernels(parts, stream=sys.stderr)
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
        from ..analysis.comparison import compare

        c = compare(ds)
        print(
            f"  vs steady: max |dU|/max U = {float(c.diff_max_rel_U):.3g}, "
            f"max |dphi| = {float(c.diff_max_phi):.3g}"
        )
    return EXIT_OK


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
    from ..analysis.comparison import compare

    relaxed = _open(args.relaxed, "relaxed")
    steady = _open(args.steady, "steady") if args.steady else None
    if "y_face" not in relaxed.dims:
        msg = f"relaxed file {args.relaxed!r} is not a 'granpde relax' result"
        raise ValueError(msg)
    c = compare(relaxed, steady)
    for name in c.data_vars:
        print(f"{name:14s} {float(c[name]):.6g}   ({c[name].attrs['long_name']})")
    return EXIT_OK


def add_solver_parsers(sub) -> None:
    """``granpde steady`` and ``granpde relax``."""
    st = sub.add_parser("steady", help="solve the steady boundary-value problem")
    add_param_options(st)
    add_settings_options(st, SteadySettings)
    add_io_options(st, "write the profiles to this NetCDF file", quiet="")
    st.add_argument(
        "--initial",
        metavar="FILE.nc",
        help="start Newton from a steady file (granpde steady --out), e.g. a "
        "neighbouring case",
    )
    st.set_defaults(func=_cmd_steady)

    rx = sub.add_parser("relax", help="relax from a uniform state to steady state")
    add_param_options(rx)
    add_settings_options(rx, RelaxSettings)
    add_io_options(rx, "write the trajectory to this NetCDF file")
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


def add_compare_parser(sub) -> None:
    """``granpde compare``."""
    cp = sub.add_parser("compare", help="compare a relaxed result with the steady one")
    cp.add_argument("relaxed", help="NetCDF file written by 'granpde relax'")
    cp.add_argument(
        "steady",
        nargs="?",
        help="NetCDF file written by 'granpde steady' (solved if omitted)",
    )
    cp.set_defaults(func=_cmd_compare)
