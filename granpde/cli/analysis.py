"""``granpde sensitivity``, ``granpde fit``, ``granpde stability`` and
``granpde branch``: the analyses of the steady state, each writing its
NetCDF file and figure as one output set, its sizes checked against the
memory before the solver's imports."""

from __future__ import annotations

from collections.abc import Sequence

from ..core.checks import (
    BRANCH_TIME,
    check_branch,
    check_request,
    check_stability,
)
from ..settings.relax import RelaxSettings
from .exits import EXIT_NUMERICAL, EXIT_OK
from .options import (
    add_count_option,
    add_n_option,
    add_param_options,
    finish_command,
    integer,
    params_of,
    settings_of,
)

__all__ = ["add_calibration_parsers", "add_stability_parsers"]


# -- calibration: sensitivity and fit ------------------------------------------------
def _calibration_outputs(
    out_dir: str, names: Sequence[str], overwrite: bool, owner: str
):
    """The outputs of ``fit`` or ``sensitivity`` in folder ``out_dir``, as a set
    (:class:`granpde.io.transaction.OutputSet`): locked, checked and proved writable
    on entering, before any work; written together by its ``commit``."""
    from ..io.transaction import OutputSet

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

    from ..analysis.sensitivity.finite_volume import sensitivity
    from ..io.netcdf import netcdf_bytes
    from ..plotting.calibration import plot_sensitivity

    p = params_of(args)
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
    errors = _relative_errors(ds)
    head = "  parameter   max|norm. dU|  max|norm. dphi|"
    print(head + ("  est. error dU  est. error dphi" if errors else ""))
    for i, (q, a, b) in enumerate(zip(ds["param"].values, peak, peak_phi, strict=True)):
        row = f"  {q:10s}  {a:12.4g}  {b:14.4g}"
        if errors:
            row += f"  {errors[0][i]:>13s}  {errors[1][i]:>15s}"
        print(row)
    if errors:
        print(
            "  est. error: the collocation's estimate of max|error| of dX/dp "
            "over max|dX/dp| (-: dX/dp = 0)"
        )
    for var in ("dU_dp_normalised", "dphi_dp_normalised"):
        if "comment" in ds[var].attrs:  # max|X| = 0: not divided by it
            print(f"  note: {ds[var].attrs['long_name']}: {ds[var].attrs['comment']}")
    print(f"wrote {nc} and {png}")
    return EXIT_OK


def _relative_errors(ds) -> tuple[list[str], list[str]] | None:
    """Per parameter, the estimated error of dU/dp and of dphi/dp over the
    derivative's max (text; "-" where the derivative is 0), or None where the
    Dataset has no estimates (finite volume)."""
    import numpy as np

    if "dU_dp_error" not in ds:
        return None
    out = []
    for var, dim in (("dU_dp", "y_face"), ("dphi_dp", "y")):
        peak = np.abs(ds[var]).max(dim).values
        err = ds[f"{var}_error"].values
        out.append(
            [f"{e / m:.2g}" if m > 0 else "-" for e, m in zip(err, peak, strict=True)]
        )
    return out[0], out[1]


def _cmd_fit(args) -> int:
    _check_cells("fit", args)
    names = ["fit.json", "fit.nc", "fit.png"]
    with _calibration_outputs(args.out, names, args.overwrite, "fit") as outputs:
        return _fit(args, outputs)


def _fit(args, outputs) -> int:
    from ..analysis.fit import fit
    from ..io.netcdf import netcdf_bytes
    from ..plotting.calibration import plot_fit

    start = params_of(args)
    if args.bounds:
        bounds = _parse_bounds(args.bounds)
    else:
        bounds = None
    result = fit(
        args.data,
        args.free,
        start,
        bounds=bounds,
        n=args.n,
        method=args.method,
        starts=args.starts,
    )
    outputs.write_bytes("fit.json", (result.to_json() + "\n").encode())
    outputs.write_bytes("fit.nc", netcdf_bytes(result.to_dataset()))
    outputs.write_with("fit.png", lambda path: plot_fit(result, path))
    js, nc, png = outputs.commit()
    print(result)
    print(f"wrote {js}, {nc} and {png}")
    return EXIT_OK if result.success else EXIT_NUMERICAL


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


def add_calibration_parsers(sub) -> None:
    """The ``sensitivity`` and ``fit`` sub-commands."""
    se = sub.add_parser(
        "sensitivity", help="derivatives of the steady profiles by every parameter"
    )
    add_param_options(se)
    se.add_argument(
        "--names",
        default=None,
        help="comma-separated parameters (default: all twelve), e.g. B31,Br",
    )
    add_n_option(
        se,
        "cells of the output grid (collocation) or of the discrete model "
        "(finite-volume); 256",
    )
    se.add_argument(
        "--method",
        choices=("collocation", "finite-volume"),
        default="collocation",
        help="the discretisation differentiated: the spectral-element "
        "collocation (the default: evaluated on the n-cell grid, with "
        "per-derivative error estimates), or the relaxation's n cells (the "
        "second opinion, second order in 1/n)",
    )
    finish_command(se, "runs/out/sensitivity", _cmd_sensitivity)

    ft = sub.add_parser("fit", help="fit parameters to measured steady profiles")
    ft.add_argument(
        "data", help="NetCDF or CSV file with y, U and/or phi (U_sigma, phi_sigma)"
    )
    ft.add_argument(
        "--free", required=True, help="comma-separated parameters to fit, e.g. B31,Br"
    )
    add_param_options(ft)
    ft.add_argument(
        "--bounds", default=None, help="extra bounds NAME:LOW:HIGH,... e.g. Br:-50:0"
    )
    add_n_option(
        ft,
        "cells of the grid of the model profiles (collocation) or of the "
        "discrete model (finite-volume); 256",
    )
    ft.add_argument(
        "--method",
        choices=("collocation", "finite-volume"),
        default="collocation",
        help="the model fitted: the collocation solution at the data's points "
        "(the default; --n: the grid of the model profiles written), or the "
        "relaxation's steady state at n cells interpolated to them",
    )
    add_count_option(
        ft,
        "--starts",
        1,
        "number of starts, 1 to 100 (1; >1 scatters them around the start)",
    )
    finish_command(ft, "runs/out/fit", _cmd_fit)


# -- stability and branches ------------------------------------------------------
def _cmd_stability(args) -> int:
    p = params_of(args)
    settings = settings_of(args, RelaxSettings, method="ptc", keep_trajectory=False)
    # the sizes before the solver's imports: refused at once (stability
    # checks them again, for Python's callers)
    check_stability(settings.n, args.modes, True)
    import numpy as np

    from ..analysis.linear_stability import stability
    from ..io.netcdf import netcdf_bytes
    from ..plotting.stability import plot_stability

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
    return EXIT_OK


def _cmd_branch(args) -> int:
    p = params_of(args)
    # the sizes before the solver's imports: refused at once (branch checks
    # them again, for Python's callers)
    cells = args.stability_n or 0
    if args.method == "finite-volume":
        cells = max(cells, 256 if args.n is None else args.n)
    check_branch(args.points, args.max_points, cells)
    import numpy as np

    from ..analysis.branch import BranchError, branch
    from ..io.netcdf import netcdf_bytes
    from ..plotting.stability import plot_branch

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
    return EXIT_OK


def add_stability_parsers(sub) -> None:
    """``granpde stability`` and ``granpde branch``."""
    sb = sub.add_parser(
        "stability", help="eigenvalues of the relaxation at the steady state"
    )
    add_param_options(sb)
    group = sb.add_argument_group("RelaxSettings (the steady state and the grid)")
    for name in ("n", "mobility", "tol"):
        kind = RelaxSettings.spec(name).kind
        group.add_argument(
            f"--{name}",
            type=integer if kind is int else kind,
            metavar="X",
            help=RelaxSettings.help(name),
        )
    add_count_option(sb, "--modes", 6, "number of eigenvalues, slowest first (6)")
    finish_command(sb, "runs/out/stability", _cmd_stability)

    br = sub.add_parser(
        "branch", help="steady states as one parameter moves (continuation, folds)"
    )
    br.add_argument(
        "--name", required=True, help="the parameter that moves, e.g. alpha_deg"
    )
    br.add_argument("--stop", required=True, type=float, help="its end value")
    add_param_options(br)
    br.add_argument(
        "--method",
        default="auto",
        help="steady discretisation: auto (collocation if available), collocation "
        "or finite-volume",
    )
    br.add_argument(
        "--n",
        type=integer,
        default=None,
        help="cells of --method finite-volume (256; a warning with another method)",
    )
    br.add_argument(
        "--stability_n",
        type=integer,
        default=128,
        help="cells of the growth-rate grid (128; 0: no growth rates)",
    )
    br.add_argument("--points", type=integer, default=201, help="profile points (201)")
    br.add_argument(
        "--max_points",
        type=integer,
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
    finish_command(br, "runs/out/branch", _cmd_branch)
