"""Benchmark of :func:`granpde.solve_steady`: the targets of the collocation
method, and ``method="bvp"`` against plain ``solve_bvp``.

Run on purpose (it is not a test)::

    python benchmarks/steady.py              # the target table (issue 15)
    python benchmarks/steady.py --quick      # the target table, base case only
    python benchmarks/steady.py --plain      # bvp vs plain solve_bvp, figure cases
    python benchmarks/steady.py --repeats 9
    python benchmarks/steady.py --stress     # granpde stress, steady solver only
    python benchmarks/steady.py --stress --quick   # its 60-case sample
    python benchmarks/steady.py --levels     # issue 28: levels and ratios to ptc

**Target table** (default). For the figure cases (base, Fig. 5, Fig. 6,
alpha = 0 and 90, phi_c = 0.6, k = 0) and the hard corners (G = 10, S = 3000,
N = 0.6, k = 1000 at alpha = 80, Br = -1000): the error of the default
``solve_steady`` (collocation, tol 1e-10) against an independent reference
(``method="bvp"`` at tol 1e-11, or 1e-10, where it converges, else a
collocation solve at tol 1e-13 re-solved with degree + 8, marked "self"),
its ``error_estimate``, and its median warm time divided by the median warm
time of
``relax(method="ptc", n=256)`` measured in the same run, the two calls
alternated (targets: error <=
1e-9; ratio <= 1.0 on the figure cases, <= 3.0 at the hard corners). Then
tol = 1e-12 on the figure cases, checked by self-convergence against that
finer solve.

**--levels** (issue 28). Strong normal stresses at a steep angle, 2 M1 + M2
in (10, 50, 100, 200, 500, 1000) at alpha = 80 (M1 = 2 M1 + M2, M2 = -M1, the
defaults' split; the rest the base case), and the figure cases
(:data:`granpde.studies.cases.FIGURE_CASES`): levels, nodes, Newton
iterations, the error estimate and the same-run ratio of the default
``solve_steady`` to the issue's ``relax(p, method="ptc", n=256,
progress=False)`` (CPU times of this thread, the calls alternated, medians;
the ratio to the same relaxation with ``keep_trajectory=False``, as in the
target table, beside it). Targets: at most 1.5x on the 2 M1 + M2 grid, at
most 1x on the figure cases, Fig. 5 at most 0.8x. The exit status is 1 when
one is missed (as for the target table).

**--plain**. For each case and each tolerance (1e-5 and the default 1e-7)
of ``method="bvp"`` it reports the
median wall time of several warm runs, the max error in U/max(U) and in phi
against a tol = 1e-10 granpde solution (all compared at 2001 common points
through the solvers' interpolants), and the time of a *plain*
``scipy.integrate.solve_bvp`` call on the same equations -- numpy right-hand
side in the [U, U', phi, Q] formulation written from the paper's expanded
eqs. (24)-(25), no ``fun_jac`` (finite differences), the trivial first guess
(11 nodes, U = 0, U' = 0, phi = N, Q = N (y + 1)) -- with its tolerance tuned
to the loosest one whose error is no larger than granpde's. The ratio
plain / granpde is the speed-up at equal accuracy.

**--stress**. The steady solver alone on the cases of ``granpde stress``
(:func:`granpde.studies.stress.sample_cases`, 213 cases; 73 with ``--quick``) with the
harness's settings (``max_nodes = 50,000``), collocation and ``method="bvp"``
alternated case by case in one process: total times, outcome counts, the
slowest cases and every failure.

granpde's own work-precision over tolerances (and against the relaxation and
py-pde) is ``granpde bench``; this script is the comparison against plain
``solve_bvp``, which needs granpde's time and error measured in the same run.
The process is pinned to one core and BLAS/OpenMP threads are set to 1 so
that timings are comparable between machines and runs (``_common``).
"""

from __future__ import annotations

# first: one thread per library and one core, before numpy is imported
from _common import environment, median_time, profile_error, verdict

# isort: split
import argparse
import math
import os
import statistics
import sys
import time

import numpy as np
import xarray as xr
from scipy.integrate import solve_bvp

from granpde import Params, SteadyStateError, relax, solve_steady
from granpde.steady.collocation import solve_z
from granpde.studies.cases import FIGURE_CASES, STEADY_FIGURES, STEADY_HARD

Y = np.linspace(-1.0, 1.0, 2001)
TOLS = (1e-5, 1e-7)
REF_TOL = 1e-10  # of bvp (tol 1e-11 fails on some cases)
#: plain tolerances tried, loosest first, four per decade
PLAIN_TOLS = tuple(10.0 ** (-q / 4) for q in range(12, 41))
MAX_NODES = 200_000


def figure_cases() -> dict[str, Params]:
    base = Params()

    def c(value, **kw):
        return base.replace(M2=value - 2 * base.M1, **kw)

    cases = {"base": base}
    for v in (-0.1, -1.0, -100.0):
        cases[f"fig2 Br={v:g}"] = base.replace(Br=v)
    for v in (0.6, 0.64, 0.72):
        cases[f"fig3 phi_c={v:g}"] = base.replace(phi_c=v)
    for v in (0.0, 10.0, 30.0):
        cases[f"fig4 c={v:g}"] = c(v)
    for v in (0.0, 3.0, 30.0, 100.0):
        cases[f"fig5 c={v:g} a=80"] = c(v, alpha_deg=80.0)
    for b31, b32 in ((0.5, 1.0), (1.0, 1.0), (1.5, 20.0)):
        cases[f"fig6 B={b31:g},{b32:g} a=80"] = base.replace(
            B31=b31, B32=b32, alpha_deg=80.0
        )
    for v in (0.0, 1.0, 100.0):
        cases[f"fig7 k={v:g} a=80"] = base.replace(k=v, alpha_deg=80.0)
    for v in (10.0, 45.0, 80.0):
        cases[f"fig8 alpha={v:g}"] = base.replace(alpha_deg=v)
    for v in (0.5, 1.0, 5.0):
        cases[f"fig9 G={v:g}"] = base.replace(G=v)
    for v in (0.2, 0.3, 0.5):
        cases[f"fig10 N={v:g}"] = base.replace(N=v)
    return cases


# ---------------------------------------------------------------------------------
# the "plain" solver: what one would write first with scipy alone
# ---------------------------------------------------------------------------------
def plain_rhs(p: Params):
    B31, B32, k, Bp, Br = p.B31, p.B32, p.k, p.Bp, p.Br
    c, S, pc = p.c_normal, p.S, p.phi_c
    gs, gc = p.G * math.sin(p.alpha), p.G * math.cos(p.alpha)

    def fun(y, z):
        w, phi = z[1], z[2]
        g = np.abs(w)
        L = np.log1p(k * g)
        Pi = (1 + L) / (1 + k * g)
        dPi = -k * L / (1 + k * g) ** 2  # dPi/dGamma
        h = 0.5 * (1 + np.tanh(S * (phi - pc)))
        dh = 2 * S * h * (1 - h)  # dh/dphi
        m, dm = phi + phi**2, 1 + 2 * phi
        # eq. (24):  a11 U'' + a12 phi' = -phi G sin(alpha)
        a11 = 2 * m * (B31 + B32 * Pi + B32 * g * dPi)
        a12 = 2 * dm * (B31 + B32 * Pi) * w
        # eq. (25):  a21 U'' + a22 phi' = phi G cos(alpha)
        a21 = 2 * c * m * w
        a22 = Bp + 2 * Br * phi * h + Br * phi**2 * dh + c * dm * w**2
        r1, r2 = -phi * gs, phi * gc
        det = a11 * a22 - a12 * a21
        return np.vstack(
            [w, (r1 * a22 - a12 * r2) / det, (a11 * r2 - a21 * r1) / det, phi]
        )

    return fun


def plain_solve(p: Params, tol: float):
    y0 = np.linspace(-1.0, 1.0, 11)
    z0 = np.vstack([0 * y0, 0 * y0, np.full_like(y0, p.N), p.N * (y0 + 1)])

    def bc(za, zb):
        return np.array([za[0], zb[0], za[3], zb[3] - 2 * p.N])

    with np.errstate(all="ignore"):
        sol = solve_bvp(plain_rhs(p), bc, y0, z0, tol=tol, max_nodes=MAX_NODES)
    return sol if sol.status == 0 and np.all(np.isfinite(sol.y)) else None


# ---------------------------------------------------------------------------------
def errors(U, phi, ref) -> tuple[float, float, float]:
    """(max error, U error, phi error) at the points Y against ``ref``."""
    eU, ephi = profile_error(U, phi, ref.U.values, ref.phi.values)
    return max(eU, ephi), eU, ephi


def bench_case(p: Params, repeats: int) -> list[dict]:
    ref = solve_steady(p, method="bvp", tol=REF_TOL, y=Y)
    # plain solver: error and time at each tolerance, computed lazily
    plain: dict[float, tuple[float, object]] = {}

    def plain_at(tol):
        if tol not in plain:
            t0 = time.perf_counter()
            sol = plain_solve(p, tol)
            dt = time.perf_counter() - t0
            if sol is None:
                plain[tol] = (math.inf, None, dt)
            else:
                z = sol.sol(Y)
                plain[tol] = (errors(z[0], z[2], ref)[0], sol, dt)
        return plain[tol]

    rows = []
    for tol in TOLS:
        ds = solve_steady(p, method="bvp", tol=tol, y=Y)
        err, eU, ephi = errors(ds.U.values, ds.phi.values, ref)
        t_g, _ = median_time(
            lambda tol=tol: solve_steady(p, method="bvp", tol=tol), repeats
        )
        row = {
            "tol": tol,
            "nodes": ds.attrs["nodes"],
            "time_ms": 1e3 * t_g,
            "err_U": eU,
            "err_phi": ephi,
            "plain_tol": None,
            "plain_err": math.nan,
            "plain_ms": math.nan,
            "ratio": math.nan,
        }
        for ptol in PLAIN_TOLS:
            perr, _, pdt = plain_at(ptol)
            if perr <= err:
                # fewer repeats when the plain call is slow
                reps = max(1, min(repeats, int(2.0 / max(pdt, 1e-3))))
                t_p, _ = median_time(lambda ptol=ptol: plain_solve(p, ptol), reps)
                row.update(
                    plain_tol=ptol, plain_err=perr, plain_ms=1e3 * t_p, ratio=t_p / t_g
                )
                break
        rows.append(row)
    return rows


def fmt(v, spec):
    return (
        "-"
        if v is None or (isinstance(v, float) and not math.isfinite(v))
        else format(v, spec)
    )


#: the target table's cases
TARGET_FIGURES = dict(STEADY_FIGURES)
TARGET_HARD = dict(STEADY_HARD)


def _ptc(p: Params):
    return relax(p, n=256, method="ptc", keep_trajectory=False, progress=False)


def _reference(p: Params):
    """(Dataset on Y, kind): bvp at 1e-11 where it converges, else collocation."""
    for tol in (1e-11, 1e-10):
        try:
            return solve_steady(p, method="bvp", tol=tol, y=Y), f"bvp {tol:.0e}"
        except SteadyStateError:
            continue
    return _finer(p), "self, finer"


def _finer(p: Params):
    """U, phi on Y of the tol 1e-13 solve re-solved with degree + 8 on its
    edges: finer than any solve it is compared with."""
    from granpde.steady import collocation as C

    sol = C.solve_z(p, 1e-13)
    mesh = C.Mesh(sol.problem.mesh.edges, sol.problem.mesh.degree + 8)
    fine = C.make_problem(p, mesh)
    U, phi = fine.profiles(C.newton(fine, sol.problem.transfer(sol.z, fine)), Y)
    return xr.Dataset({"U": ("y", U), "phi": ("y", phi)}, coords={"y": Y})


def _paired_times(p: Params, repeats: int) -> tuple[float, float, int]:
    """(median ptc seconds, median collocation seconds, nodes), CPU time of
    this thread, the two calls alternated so that both medians see the same
    load of a shared machine (timing them one series after the other made
    the ratio swing by 2x between runs; wall times there include the
    slices other processes held the core, about 4 ms at random)."""
    _ptc(p)  # compile and warm
    nodes = solve_steady(p).attrs["nodes"]
    t_ptc, t_col = _alternated((lambda: _ptc(p), lambda: solve_steady(p)), repeats)
    return t_ptc, t_col, nodes


def _alternated(calls, repeats: int) -> tuple[float, ...]:
    """Median CPU seconds of this thread of each call, the calls alternated
    ``repeats`` times so that every median sees the same load."""
    times: tuple[list, ...] = tuple([] for _ in calls)
    for _ in range(repeats):
        for call, out in zip(calls, times, strict=True):
            t0 = time.thread_time()
            call()
            out.append(time.thread_time() - t0)
    return tuple(statistics.median(t) for t in times)


def target_row(name: str, p: Params, repeats: int, limit: float) -> dict:
    ds = solve_steady(p, y=Y)
    ref, kind = _reference(p)
    err = errors(ds.U.values, ds.phi.values, ref)[0]
    t_ptc, t_col, nodes = _paired_times(p, repeats)
    t_bvp, _ = median_time(lambda: solve_steady(p, method="bvp"), max(1, repeats // 2))
    ratio = t_col / t_ptc
    ok = err <= 1e-9 and ratio <= limit
    return {
        "case": name,
        "nodes": nodes,
        "error": err,
        "estimate": ds.attrs["error_estimate"],
        "reference": kind,
        "ms": 1e3 * t_col,
        "ptc_ms": 1e3 * t_ptc,
        "ratio": ratio,
        "limit": limit,
        "bvp_ms": 1e3 * t_bvp,
        "verdict": verdict(ok),
    }


def targets(repeats: int, quick: bool) -> int:
    header = environment(repeats)
    print(header)
    groups = [(TARGET_FIGURES, 1.0), (TARGET_HARD, 3.0)]
    if quick:
        groups = [({"base": TARGET_FIGURES["base"]}, 1.0)]
    cols = (
        "case",
        "nodes",
        "error",
        "estimate",
        "reference",
        "ms",
        "ptc n=256 ms",
        "ratio",
        "target",
        "bvp default ms",
        "",
    )
    line = "| " + " | ".join(["{}"] * len(cols)) + " |"
    rows = []
    print(line.format(*cols))
    print("|" + "|".join("---" for _ in cols) + "|")
    for cases, limit in groups:
        for name, p in cases.items():
            r = target_row(name, p, repeats, limit)
            rows.append(r)
            print(
                line.format(
                    r["case"],
                    r["nodes"],
                    f"{r['error']:.1e}",
                    f"{r['estimate']:.1e}",
                    r["reference"],
                    f"{r['ms']:.2f}",
                    f"{r['ptc_ms']:.2f}",
                    f"{r['ratio']:.2f}",
                    f"<= {limit:g}",
                    f"{r['bvp_ms']:.1f}",
                    r["verdict"],
                ),
                flush=True,
            )
    print()
    print("| case | tol | error vs a finer solve | estimate | ms |")
    print("|---|---|---|---|---|")
    worst = 0.0
    for name, p in (groups[0][0]).items():
        ref = _finer(p)
        ds = solve_steady(p, tol=1e-12, y=Y)
        err = errors(ds.U.values, ds.phi.values, ref)[0]
        worst = max(worst, err)
        t, _ = median_time(lambda p=p: solve_steady(p, tol=1e-12), repeats)
        print(
            f"| {name} | 1e-12 | {err:.1e} | {ds.attrs['error_estimate']:.1e} "
            f"| {1e3 * t:.2f} |",
            flush=True,
        )
    passed = sum(r["verdict"] == "PASS" for r in rows)
    print(
        f"\n{passed} of {len(rows)} cases meet their targets; tol 1e-12 worst "
        f"self-convergence error {worst:.1e}\n{header}"
    )
    return 0 if passed == len(rows) else 1


#: issue 28's cases and targets: (name, params, the largest ratio to ptc)
STRONG = tuple(
    (f"2M1+M2={c:g} alpha 80", Params(M1=float(c), M2=-float(c), alpha_deg=80.0), 1.5)
    for c in (10, 50, 100, 200, 500, 1000)
)
FIGURES = tuple(
    (name, p, 0.8 if name == "fig5" else 1.0) for name, p in FIGURE_CASES.items()
)


def _issue_times(p: Params, repeats: int) -> tuple[float, float, float]:
    """Median CPU seconds of this thread of (the issue's ptc call
    ``relax(p, method="ptc", n=256, progress=False)``, the same with
    ``keep_trajectory=False``, the default ``solve_steady(p)``), the three
    calls alternated."""
    calls = (
        lambda: relax(p, method="ptc", n=256, progress=False),
        lambda: _ptc(p),
        lambda: solve_steady(p),
    )
    for call in calls:
        call()  # compile and warm
    return _alternated(calls, repeats)


def levels(repeats: int, quick: bool) -> int:
    """The issue-28 table; exit status 1 when a target is missed.

    The ratio of the target is the issue's: the default ``solve_steady``
    over ``relax(p, method="ptc", n=256, progress=False)`` (which keeps its
    trajectory, 11 states); the ratio to the same relaxation with
    ``keep_trajectory=False`` (as in the target table) is printed beside it.
    """
    header = environment(repeats)
    print(header)
    print(f"load average {', '.join(f'{v:.1f}' for v in os.getloadavg())}")
    cases = STRONG + FIGURES
    if quick:
        cases = (STRONG[2], FIGURES[4])
    cols = ("case", "levels", "nodes", "Newton", "estimate", "ms", "ptc ms")
    cols += ("ratio", "target", "", "ptc ms (no trajectory)", "ratio to it")
    print("| " + " | ".join(cols) + " |")
    print("|" + "|".join("---" for _ in cols) + "|")
    missed = 0
    for name, p, limit in cases:
        sol = solve_z(p)
        t_ptc, t_bare, t_col = _issue_times(p, repeats)
        ratio = t_col / t_ptc
        ok = ratio <= limit and sol.error_estimate <= 1e-10
        missed += not ok
        cells = (name, sol.levels, sol.problem.M, sol.newton_iterations)
        cells += (f"{sol.error_estimate:.1e}", f"{1e3 * t_col:.2f}")
        cells += (f"{1e3 * t_ptc:.2f}", f"{ratio:.2f}", f"<= {limit:g}", verdict(ok))
        cells += (f"{1e3 * t_bare:.2f}", f"{t_col / t_bare:.2f}")
        print("| " + " | ".join(map(str, cells)) + " |", flush=True)
    print(f"\n{len(cases) - missed} of {len(cases)} cases meet their targets")
    print(f"load average {', '.join(f'{v:.1f}' for v in os.getloadavg())}")
    return 0 if missed == 0 else 1


def stress(quick: bool) -> int:
    """Both steady methods on the stress sample, alternated case by case."""
    import collections
    import warnings

    from granpde.core.params import PhysicalRangeWarning
    from granpde.steady.solve import ToleranceWarning
    from granpde.studies.case import classify_steady
    from granpde.studies.stress import STEADY, case_params, sample_cases

    print(environment(1))
    cases = sample_cases(60 if quick else 200)
    methods = ("collocation", "bvp")
    total = dict.fromkeys(methods, 0.0)
    counts = {m: collections.Counter() for m in methods}
    runs = []
    for values in cases:
        p = case_params(values)
        for method in methods:
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                # recorded as outcomes / in the estimate
                warnings.simplefilter("ignore", PhysicalRangeWarning)
                warnings.simplefilter("ignore", ToleranceWarning)
                try:
                    result = solve_steady(p, STEADY.replace(method=method))
                except SteadyStateError as err:
                    result = err
            dt = time.perf_counter() - t0
            outcome = classify_steady(result)
            total[method] += dt
            counts[method][outcome] += 1
            runs.append((dt, method, outcome, values))
    print(f"{len(cases)} cases, max_nodes = {STEADY.max_nodes}")
    for m in methods:
        print(f"{m}: {total[m]:.1f} s, {dict(counts[m])}")
    print(f"bvp / collocation: {total['bvp'] / total['collocation']:.1f}x")
    print("slowest:")
    for dt, m, outcome, values in sorted(runs, key=lambda r: -r[0])[:10]:
        print(f"  {dt:7.2f} s {m:11s} {outcome:18s} {values}")
    for _dt, m, outcome, values in runs:
        if outcome not in ("converged", "phi leaves [0, 1]"):
            print(f"  failed: {m} {outcome} {values}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    switches = {
        "--quick": "base case only",
        "--plain": "method=bvp against plain solve_bvp",
        "--stress": "the stress cases, steady solver only",
        "--levels": "issue 28: strong normal stresses at alpha 80 and the figure cases",
    }
    for flag, text in switches.items():
        ap.add_argument(flag, action="store_true", help=text)
    ap.add_argument("--repeats", type=int, default=7, help="timed warm runs per call")
    args = ap.parse_args(argv)
    if args.levels:
        return levels(args.repeats, args.quick)
    if args.stress:
        return stress(args.quick)
    if not args.plain:
        return targets(args.repeats, args.quick)

    cases = figure_cases()
    if args.quick:
        cases = {"base": cases["base"]}

    header = environment(args.repeats)
    print(header)
    cols = (
        "case",
        "tol",
        "nodes",
        "ms",
        "err U/Umax",
        "err phi",
        "plain tol",
        "plain err",
        "plain ms",
        "plain/granpde",
    )
    table = []
    line = "{:<24} {:>6} {:>6} {:>8} {:>10} {:>9} {:>9} {:>9} {:>9} {:>13}"
    print(line.format(*cols))
    for name, p in cases.items():
        try:
            rows = bench_case(p, args.repeats)
        except SteadyStateError as exc:
            print(f"{name}: granpde failed: {exc.reason}")
            continue
        for r in rows:
            cells = (
                name,
                f"{r['tol']:.0e}",
                str(r["nodes"]),
                f"{r['time_ms']:.1f}",
                f"{r['err_U']:.1e}",
                f"{r['err_phi']:.1e}",
                fmt(r["plain_tol"], ".1e") if r["plain_tol"] else "failed",
                fmt(r["plain_err"], ".1e"),
                fmt(r["plain_ms"], ".1f"),
                fmt(r["ratio"], ".1f"),
            )
            table.append(cells)
            print(line.format(*cells), flush=True)

    # summary over cases at each tolerance
    print()
    for tol in TOLS:
        sel = [c for c in table if c[1] == f"{tol:.0e}"]
        ratios = [float(c[9]) for c in sel if c[9] != "-"]
        worst = max(max(float(c[4]), float(c[5])) for c in sel)
        msg = (
            f"tol {tol:.0e}: {len(sel)} cases, worst error {worst:.1e}, "
            f"median time {statistics.median(float(c[3]) for c in sel):.1f} ms"
        )
        if ratios:
            msg += (
                f", plain/granpde median {statistics.median(ratios):.1f} "
                f"(min {min(ratios):.1f}, max {max(ratios):.1f}; "
                f"plain failed on {len(sel) - len(ratios)})"
            )
        print(msg)

    print("\n" + header + "\n")
    print("| " + " | ".join(cols) + " |")
    print("|" + "|".join("---" for _ in cols) + "|")
    for cells in table:
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
