"""Work-precision and cost measurements of every solver path (``granpde bench``).

For the Figure 2 base case and the Figure 5 case (2 M1 + M2 = 100, alpha =
80 deg) this measures wall time against max error, where the error is
``max(max |U - U_ref| / max U_ref, max |phi - phi_ref|)`` against the steady
solution by collocation at tol 1e-13 (its error estimate below 1e-13), of

* the steady solver over tolerances: the default ``collocation`` (1e-4 ...
  1e-12) and ``bvp`` (1e-4 ... 1e-9);
* the relaxation over grid sizes (n = 32 ... 2048) with granpde's solvers
  (``ros2``, the default, and ``ptc``), and over steady-state tolerances;
* py-pde's own solvers on the same PDE: adaptive explicit Runge-Kutta, and
  ``ScipySolver`` BDF with and without the banded sparsity pattern.

The relaxation's error at a given n is its discretisation error, so "equal
error" means the same n; the summary gives each py-pde solver's time over
granpde's default at the same n. py-pde recompiles its stepper per solve; that
compilation is *excluded* from its times, to the baseline's advantage. Runs that
exceed a wall-time cap are stopped and reported as lower bounds (status
``timeout``); a run whose process dies without a result (a segfault, the OOM
killer) is reported at once as ``crashed``
(:func:`~granpde.studies.capped.run_capped`).

It also measures how the cost grows with n (time per step) and with stiffness
(S, |Br|). A relaxation that several of these series need (the base case at
n = 256, tol 1e-8 is in all of them) is timed once (:class:`RelaxTimer`).
Outputs: ``workprecision.csv``, ``cost.csv``, one PNG per case
(:func:`granpde.plotting.bench.plot_work_precision`) and ``summary.md``.

The timing and error helpers (:func:`median_time`, :func:`error_against`, on
top of :func:`granpde.core.norms.profile_error`) also serve the developer
benchmarks in ``benchmarks/``, which compare against baselines outside granpde.
"""

from __future__ import annotations

import functools
import itertools
import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..analysis.comparison import compare
from ..core.deprecation import renamed_keyword
from ..core.norms import profile_error
from ..core.params import Params
from ..io.atomic import csv_bytes
from ..io.transaction import OutputSet
from ..plotting.bench import plot_work_precision
from ..relaxation.discretization import coefficients
from ..relaxation.pde import rate_data
from ..relaxation.run import relax
from ..settings.relax import RelaxSettings
from ..steady import collocation as C
from ..steady.solve import make_profile_dataset, resample_steady, solve_steady
from .capped import run_capped
from .cases import BENCH_CASES, CASES

__all__ = [
    "run_bench",
    "RelaxTimer",
    "error_against",
    "median_time",
    "sparsity_pattern",
    "cost_growth",
    "format_summary",
]

#: tolerance of the reference solution (collocation: its error estimate)
REF_TOL = 1e-13
#: settings of granpde's timed relaxations (the series change n, method, tol)
TIMED_RELAX = RelaxSettings(method="ros2", keep_trajectory=False)
#: settings of py-pde's timed relaxations (the series change n, method and
#: solver_options); geometric checks: py-pde's ScipySolver restarts per check
PYPDE_RELAX = RelaxSettings(
    method="py-pde:euler", keep_trajectory=False, check_every=(1e-2, 2.0)
)
#: grid sizes of the relaxation's work-precision series
GRIDS = (32, 64, 128, 256, 512, 1024, 2048)

T = TypeVar("T")


def reference_solution(p: Params):
    """The accuracy reference of the error columns: the collocation solve at
    :data:`REF_TOL` re-solved with degree + 8 on its edges, so that it
    differs from every solve it is compared with (a tol = 1e-12 solve can end
    on the same mesh as the tol = 1e-13 one, and its error would read 0)."""
    sol = C.solve_z(p, REF_TOL)
    mesh = C.Mesh(sol.problem.mesh.edges, sol.problem.mesh.degree + 8)
    fine = C.make_problem(p, mesh)
    v = fine.interpolant(C.newton(fine, sol.problem.transfer(sol.z, fine), p))
    attrs = {"element_edges": mesh.edges.copy(), "degree": mesh.degree}
    return make_profile_dataset(
        p, mesh.nodes, v["U"], v["phi"], v["dU_dy"], v["dphi_dy"], attrs
    )


def error_against(ds, ref) -> tuple[float, float]:
    """(max |dU| / max U, max |dphi|) of a steady or relaxed result vs ``ref``.

    A relaxation is compared on its own grid (:func:`granpde.compare`), a steady
    result through the solvers' interpolants at 2001 common points.
    """
    if "t" in ds.dims or "y_face" in ds.dims:
        c = compare(ds, ref)
        return float(c.diff_max_rel_U), float(c.diff_max_phi)
    y = np.linspace(-1, 1, 2001)
    a, b = resample_steady(ds, y), resample_steady(ref, y)
    return profile_error(a.U.values, a.phi.values, b.U.values, b.phi.values)


def sparsity_pattern(p: Params, n: int):
    """Jacobian sparsity of the py-pde state (2, n), found by probing the rate."""
    from scipy.sparse import lil_matrix

    coef = coefficients(p)
    rng = np.random.default_rng(0)
    data = np.empty((2, n))
    data[0] = rng.uniform(0.2, 0.6, n)
    data[1] = rng.uniform(0.0, 0.05, n)
    data[1, 0] = 0.0
    f0 = rate_data(data, coef).ravel()
    pattern = lil_matrix((2 * n, 2 * n), dtype=np.int8)
    for j in range(2 * n):
        d = data.copy().ravel()
        d[j] += 1e-6
        rows = np.nonzero(rate_data(d.reshape(2, n), coef).ravel() - f0)[0]
        for r in rows:
            pattern[r, j] = 1
    return pattern.tocsr()


def median_time(fn: Callable[[], T], repeats: int) -> tuple[float, T]:
    """Median wall time of ``repeats`` warm calls of ``fn``, and its last result.

    One call before the timed ones warms up (numba compilation, caches).

    Args:
        fn: the work to time, without arguments.
        repeats: timed calls, at least 1.

    Returns:
        (median seconds, the result of the last call).

    Raises:
        ValueError: ``repeats`` is below 1.
    """
    if repeats < 1:
        msg = f"repeats must be at least 1, got {repeats}"
        raise ValueError(msg)
    result = fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


class RelaxTimer:
    """Warm median timings of :func:`granpde.relax`, each setting measured once.

    The work-precision series, the tolerance series and the cost study ask for
    some of the same runs (the base case at n = 256, tol 1e-8 in all three):
    each (params, settings) is timed on its first request and reused.

    Attributes:
        repeats: timed runs per measurement up to n = 512 (one above).
        measured: the measurements so far, by (params, settings).
    """

    def __init__(self, repeats: int, run: Callable[..., Any] | None = None):
        """Set up the timer.

        Args:
            repeats: timed runs per measurement up to n = 512.
            run: the relaxation to time (default :func:`granpde.relax` without
                a progress bar), called as ``run(p, settings)``.
        """
        self.repeats = repeats
        self._run = functools.partial(relax, progress=False) if run is None else run
        self.measured: dict[tuple, tuple[float, Any]] = {}

    def __call__(
        self, p: Params, settings: RelaxSettings | None = None, **overrides: Any
    ) -> tuple[float, Any]:
        """(median seconds, result) of the relaxation of ``p`` with ``settings``
        (default :data:`TIMED_RELAX`), changed by ``overrides`` (its fields)."""
        s = TIMED_RELAX if settings is None else settings
        s = s.replace(**overrides) if overrides else s
        key = (p, s)
        if key not in self.measured:
            self.measured[key] = median_time(
                lambda: self._run(p, s), self.repeats if s.n <= 512 else 1
            )
        return self.measured[key]


def _child(queue, p, settings):
    try:
        ds = relax(p, settings, progress=False)
        queue.put(
            (
                "ok",
                ds.attrs["wall_time"] - ds.attrs["compile_time"],
                ds.attrs["steps"],
                ds,
            )
        )
    except Exception as err:  # report any failure to the parent
        queue.put(("failed", math.nan, 0, repr(err)))


def _pypde_run(p, settings: RelaxSettings, cap):
    """One py-pde relaxation in a child process, stopped after ``cap`` seconds."""
    return run_capped(_child, (p, settings), cap)


def _row(case, series, solver, n, tol, seconds, err, status="converged", steps=0):
    """One work-precision row; the error of a run that did not converge is NaN."""
    return {
        "case": case,
        "series": series,
        "solver": solver,
        "n": n,
        "tol": tol,
        "time_s": seconds,
        "error_U": err[0],
        "error_phi": err[1],
        "error": max(err) if status == "converged" else math.nan,
        "steps": steps,
        "status": status,
    }


def _steady_rows(case: str, p: Params, ref, reps: int):
    """The steady solver over tolerances: collocation (the default) and bvp."""
    for tol in (1e-4, 1e-6, 1e-8, 1e-10, 1e-12):
        t, ds = median_time(lambda tol=tol: solve_steady(p, tol=tol), reps)
        yield _row(case, "steady", "collocation", "", tol, t, error_against(ds, ref))
    for tol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
        t, ds = median_time(
            lambda tol=tol: solve_steady(p, method="bvp", tol=tol), reps
        )
        yield _row(case, "steady", "solve_bvp", "", tol, t, error_against(ds, ref))


def _relax_rows(case: str, p: Params, ref, timer: RelaxTimer):
    """granpde's relaxation over grids (ros2, ptc) and over tolerances (ros2)."""
    tol = TIMED_RELAX.tol
    runs = [("relax grid", m, n, tol) for m in ("ros2", "ptc") for n in GRIDS]
    n = TIMED_RELAX.n
    runs += [("relax tolerance", "ros2", n, tol) for tol in (1e-4, 1e-6, 1e-8, 1e-10)]
    for series, method, n, tol in runs:
        t, ds = timer(p, n=n, method=method, tol=tol)
        err = error_against(ds, ref)
        steps = ds.attrs["steps"]
        yield _row(case, series, f"granpde {method}", n, tol, t, err, steps=steps)


def _pypde_rows(case: str, p: Params, ref, quick: bool, cap: float):
    """py-pde's own solvers on the same PDE, each run capped at ``cap`` seconds."""
    pypde = [
        (
            "py-pde runge-kutta",
            "py-pde:runge-kutta",
            {"adaptive": True, "tolerance": 1e-6},
            [32] if quick else [32, 64],
        ),
        (
            "py-pde BDF dense",
            "py-pde:scipy",
            {"method": "BDF"},
            [32, 64, 128] if quick else [32, 64, 128, 256],
        ),
        (
            "py-pde BDF sparse",
            "py-pde:scipy",
            {"method": "BDF", "sparse": True},
            [32, 64, 128, 256] if quick else [32, 64, 128, 256, 512],
        ),
    ]
    for label, method, options, ns in pypde:
        for n in ns:
            opts = dict(options)
            if opts.pop("sparse", False):
                opts["jac_sparsity"] = sparsity_pattern(p, n)
            settings = PYPDE_RELAX.replace(n=n, method=method, solver_options=opts)
            status, seconds, steps, payload = _pypde_run(p, settings, cap)
            err = error_against(payload, ref) if status == "ok" else (math.nan,) * 2
            status = "converged" if status == "ok" else status
            tol = settings.tol
            yield _row(case, "py-pde", label, n, tol, seconds, err, status, steps)


def _echo_row(r: dict) -> None:
    print(
        f"  {r['case']:5s} {r['series']:16s} {r['solver']:22s} n={r['n']!s:5s} "
        f"tol={r['tol']:.0e} {r['time_s'] * 1e3:10.2f} ms  "
        f"error={max(r['error_U'], r['error_phi']):.2e}  {r['status']}"
    )


def run_bench(
    out_dir: str | Path | None = None,
    *,
    quick: bool = False,
    echo: bool = True,
    out: str | Path | None = None,
    overwrite: bool = False,
) -> dict:
    """Measure, write the outputs into ``out_dir`` and return the rows.

    The outputs are one set (:class:`granpde.io.transaction.OutputSet`): the folder is
    locked and each output refused if it exists (without ``overwrite``)
    before any measurement; they are staged and renamed into place together.

    Args:
        out_dir: output folder (created; default ``runs/out/bench``).
        quick: fewer repetitions, smaller n for py-pde, a 25 s cap (else 120 s).
        echo: print each measurement and the summary.
        out: deprecated name of ``out_dir``.
        overwrite: replace the outputs of an earlier run.

    Returns:
        ``rows`` (work-precision), ``cost``, ``figures`` (paths), ``summary``.

    Raises:
        FileExistsError: an output exists and ``overwrite`` is false.
        FolderBusyError: another run writes into ``out_dir``.
    """
    out_dir = renamed_keyword("run_bench", "out", out, "out_dir", out_dir)
    out = Path("runs/out/bench" if out_dir is None else out_dir)
    pngs = [f"workprecision-{case}.png" for case in BENCH_CASES]
    names = ["workprecision.csv", "cost.csv", *pngs, "summary.md"]
    with OutputSet(out, names, overwrite, owner="bench") as outputs:
        return _run_bench(outputs, quick, echo)


def _run_bench(outputs, quick: bool, echo: bool) -> dict:
    reps = 3 if quick else 5
    cap = 25.0 if quick else 120.0
    timer = RelaxTimer(reps)
    rows: list[dict] = []
    for case in BENCH_CASES:
        p = CASES[case]
        ref = reference_solution(p)
        for row in itertools.chain(
            _steady_rows(case, p, ref, reps),
            _relax_rows(case, p, ref, timer),
            _pypde_rows(case, p, ref, quick, cap),
        ):
            rows.append(row)
            if echo:
                _echo_row(row)

    cost = cost_growth(timer, echo)
    outputs.write_bytes("workprecision.csv", csv_bytes(rows))
    outputs.write_bytes("cost.csv", csv_bytes(cost))
    figures = [
        outputs.write_with(
            f"workprecision-{case}.png",
            lambda path, case=case: plot_work_precision(
                rows, case, path, params=CASES[case]
            ),
        )
        for case in BENCH_CASES
    ]
    summary = format_summary(rows, cost, quick=quick)
    outputs.write_bytes("summary.md", summary.encode())
    outputs.commit()
    if echo:
        print(summary)
    return {"rows": rows, "cost": cost, "figures": figures, "summary": summary}


def cost_growth(timer: RelaxTimer, echo: bool = True) -> list[dict]:
    """Time per step against n, and run time against stiffness (S, |Br|).

    The rows of ``cost.csv``. Runs of the base case measured for the
    work-precision series (n = 64 ... 2048; S = 100 and Br = -10 are the base
    case at n = 256) are reused: ``timer`` measures each setting once.

    Args:
        timer: the :class:`RelaxTimer` of the bench run.
        echo: print each measurement.

    Returns:
        One row per run: ``study`` (``grid``, ``S`` or ``Br``), ``value``,
        ``time_s``, ``steps`` and ``time_per_step_s``.
    """
    p = Params()
    studies = [("grid", n, p, n) for n in (64, 128, 256, 512, 1024, 2048)]
    studies += [("S", v, p.replace(S=v), 256) for v in (100.0, 300.0, 1000.0, 3000.0)]
    studies += [("Br", v, p.replace(Br=v), 256) for v in (-1.0, -10.0, -100.0, -1000.0)]
    rows = []
    for study, value, q, n in studies:
        t, ds = timer(q, n=n)
        steps = ds.attrs["steps"]
        rows.append(
            {
                "study": study,
                "value": value,
                "time_s": t,
                "steps": steps,
                "time_per_step_s": t / max(steps, 1),
            }
        )
        if echo:
            print(f"  cost {study:4s} {value:8g} {t * 1e3:9.2f} ms {steps:6d} steps")
    return rows


def _speedup_row(r: dict, ours: dict | None) -> str:
    """A baseline's line of the speed-up table against granpde's ros2 run.

    A ratio only where it means something: at equal error (both converged),
    or a lower bound where the baseline hit the time cap; a baseline that
    crashed or failed has its outcome instead of a time and a ratio.
    """
    head = f"| {r['case']} | {r['solver']} | {r['n']} | "
    if ours is None or ours["status"] != "converged":
        # no equal-error comparison against a ros2 run that is missing or
        # did not converge (its time is not a cost either)
        theirs = f"{r['time_s']:.3g} s" if r["status"] == "converged" else "-"
        what = "no ros2 run" if ours is None else f"ros2 {ours['status']}"
        return head + f"{theirs} | - | - | {r['status']}, {what} |"
    ours_ms = f"{ours['time_s'] * 1e3:.2f} ms"
    if r["status"] not in ("converged", "timeout"):
        return head + f"- | {ours_ms} | - | {r['status']} |"
    prefix = ">= " if r["status"] == "timeout" else ""
    ratio = r["time_s"] / ours["time_s"]
    err = (
        f"{r['error']:.2e} vs {ours['error']:.2e}"
        if r["status"] == "converged"
        else r["status"]
    )
    return (
        head
        + f"{prefix}{r['time_s']:.3g} s | {ours_ms} | {prefix}{ratio:.0f}x | {err} |"
    )


def format_summary(rows: list[dict], cost: list[dict], *, quick: bool = False) -> str:
    """The Markdown summary of a bench run (``summary.md``).

    Args:
        rows: the work-precision rows (``workprecision.csv``): ``case``,
            ``series``, ``solver``, ``n``, ``tol``, ``time_s``, ``error``,
            ``steps`` and ``status``.
        cost: the cost rows (``cost.csv``, :func:`cost_growth`).
        quick: the run was ``--quick`` (said in the heading).

    Returns:
        The speed-up table against granpde's ros2 (a ratio only at equal
        error or, for a timed-out baseline, as a lower bound; a crashed or
        failed run shows its outcome instead of a time; none against a ros2
        run that did not converge or is missing), the work-precision
        table and the cost growth with its fitted exponent.
    """
    lines = ["# granpde bench" + (" (quick)" if quick else ""), ""]
    lines += [
        "## Speed-up of the default relaxation (ros2) at equal error (same n)",
        "",
        "| case | baseline | n | baseline time | ros2 time | ratio | errors |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        if r["series"] != "py-pde":
            continue
        ours = next(
            (
                x
                for x in rows
                if x["case"] == r["case"]
                and x["n"] == r["n"]
                and x["solver"] == "granpde ros2"
                and x["series"] == "relax grid"
            ),
            None,
        )
        lines.append(_speedup_row(r, ours))
    lines += [
        "",
        "## Work-precision table",
        "",
        "| case | series | solver | n | tol | time [ms] | error | steps |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        # a run that did not converge has no error, and its time is not a cost
        done = r["status"] == "converged"
        time_ms = f"{r['time_s'] * 1e3:.2f}" if done else "-"
        error = f"{r['error']:.2e}" if done else r["status"]
        lines.append(
            f"| {r['case']} | {r['series']} | {r['solver']} | {r['n']} | "
            f"{r['tol']:.0e} | {time_ms} | {error} | {r['steps']} |"
        )
    grid = [c for c in cost if c["study"] == "grid"]
    slope = np.polyfit(
        np.log([c["value"] for c in grid]),
        np.log([c["time_per_step_s"] for c in grid]),
        1,
    )[0]
    lines += [
        "",
        "## Cost growth (base case, ros2)",
        "",
        f"Time per step grows as n^{slope:.2f} (target O(n)).",
        "",
        "| study | value | time [ms] | steps | time/step [us] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for c in cost:
        lines.append(
            f"| {c['study']} | {c['value']:g} | {c['time_s'] * 1e3:.2f} | "
            f"{c['steps']} | {c['time_per_step_s'] * 1e6:.2f} |"
        )
    return "\n".join(lines) + "\n"
