"""Work-precision and cost measurements of every solver path (``granpde bench``).

For the Figure 2 base case and the Figure 5 case (2 M1 + M2 = 100, alpha =
80 deg) this measures wall time against max error, where the error is
``max(max |U - U_ref| / max U_ref, max |phi - phi_ref|)`` against the steady
solution at tol 1e-10 (about 1e-12 accurate), of

* the steady solver over tolerances;
* the relaxation over grid sizes (n = 32 ... 2048) with granpde's solvers
  (``ros2``, the default, and ``ptc``), and over steady-state tolerances;
* py-pde's own solvers on the same PDE: adaptive explicit Runge-Kutta, and
  ``ScipySolver`` BDF with and without the banded sparsity pattern.

The relaxation's error at a given n is its discretisation error, so "equal
error" means the same n; the summary gives each py-pde solver's time over
granpde's default at the same n. py-pde recompiles its stepper per solve; that
compilation is *excluded* from its times, to the baseline's advantage. Runs that
exceed a wall-time cap are stopped and reported as lower bounds.

It also measures how the cost grows with n (time per step) and with stiffness
(S, |Br|). Outputs: ``workprecision.csv``, ``cost.csv``, one PNG per case and
``summary.md``.
"""

from __future__ import annotations

import csv
import math
import multiprocessing as mp
import statistics
import time
import warnings
from pathlib import Path

import numpy as np

from .compare import compare
from .params import Params
from .relax import relax
from .steady import solve_steady

__all__ = ["run_bench", "CASES", "error_against", "sparsity_pattern"]

CASES = {"fig2": Params(), "fig5": Params(M2=94.0, alpha_deg=80.0)}
REF_TOL = 1e-10


def error_against(ds, ref) -> tuple[float, float]:
    """(max |dU| / max U, max |dphi|) of a steady or relaxed result vs ``ref``."""
    if "t" in ds.dims or "y_face" in ds.dims:
        c = compare(ds, ref)
        return float(c.max_rel_dU), float(c.max_abs_dphi)
    from .steady import resample_steady

    y = np.linspace(-1, 1, 2001)
    a, b = resample_steady(ds, y), resample_steady(ref, y)
    umax = float(np.max(np.abs(b.U)))
    dU = float(np.max(np.abs(a.U - b.U))) / umax if umax > 0 else 0.0
    return dU, float(np.max(np.abs(a.phi - b.phi)))


def sparsity_pattern(p: Params, n: int):
    """Jacobian sparsity of the py-pde state (2, n), found by probing the rate."""
    from scipy.sparse import lil_matrix

    from .discretization import coefficients
    from .pde import _rate_data

    coef = coefficients(p)
    rng = np.random.default_rng(0)
    data = np.empty((2, n))
    data[0] = rng.uniform(0.2, 0.6, n)
    data[1] = rng.uniform(0.0, 0.05, n)
    data[1, 0] = 0.0
    f0 = _rate_data(data, coef).ravel()
    pattern = lil_matrix((2 * n, 2 * n), dtype=np.int8)
    for j in range(2 * n):
        d = data.copy().ravel()
        d[j] += 1e-6
        rows = np.nonzero(_rate_data(d.reshape(2, n), coef).ravel() - f0)[0]
        for r in rows:
            pattern[r, j] = 1
    return pattern.tocsr()


def _median(fn, repeats: int) -> tuple[float, object]:
    result = fn()  # warm-up (and numba compilation)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def _child(queue, p, n, method, options, tol):
    from pde.trackers.interrupts import GeometricInterrupts

    try:
        ds = relax(
            p,
            n=n,
            method=method,
            solver_options=options,
            tol=tol,
            check_every=GeometricInterrupts(1e-2, 2.0),
            keep_trajectory=False,
            progress=False,
        )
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


def _pypde_run(p, n, method, options, tol, cap):
    """One py-pde relaxation in a child process, stopped after ``cap`` seconds."""
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(queue, p, n, method, options, tol))
    start = time.perf_counter()
    proc.start()
    try:
        status, seconds, steps, payload = queue.get(timeout=cap)
    except Exception:
        proc.kill()
        proc.join()
        return "timeout", time.perf_counter() - start, 0, None
    proc.join()
    return status, seconds, steps, payload


def run_bench(
    out: str | Path = "runs/out/bench", *, quick: bool = False, echo: bool = True
) -> dict:
    """Measure, write the outputs into ``out`` and return the rows."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    reps = 3 if quick else 5
    grids = [32, 64, 128, 256, 512, 1024, 2048]
    cap = 25.0 if quick else 120.0
    rows: list[dict] = []

    def add(case, series, solver, n, tol, seconds, err, status="converged", steps=0):
        rows.append(
            {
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
        )
        if echo:
            print(
                f"  {case:5s} {series:16s} {solver:22s} n={n!s:5s} tol={tol:.0e} "
                f"{seconds * 1e3:10.2f} ms  error={max(err):.2e}  {status}"
            )

    for case, p in CASES.items():
        ref = solve_steady(p, tol=REF_TOL)
        for tol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
            t, ds = _median(lambda tol=tol, p=p: solve_steady(p, tol=tol), reps)
            add(case, "steady", "solve_bvp", "", tol, t, error_against(ds, ref))
        for method in ("ros2", "ptc"):
            for n in grids:
                t, ds = _median(
                    lambda n=n, m=method, p=p: relax(
                        p, n=n, method=m, keep_trajectory=False
                    ),
                    reps if n <= 512 else 1,
                )
                add(
                    case,
                    "relax grid",
                    f"granpde {method}",
                    n,
                    1e-8,
                    t,
                    error_against(ds, ref),
                    steps=ds.attrs["steps"],
                )
        for tol in (1e-4, 1e-6, 1e-8, 1e-10):
            t, ds = _median(
                lambda tol=tol, p=p: relax(p, tol=tol, keep_trajectory=False), reps
            )
            add(
                case,
                "relax tolerance",
                "granpde ros2",
                256,
                tol,
                t,
                error_against(ds, ref),
                steps=ds.attrs["steps"],
            )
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
                status, seconds, steps, payload = _pypde_run(
                    p, n, method, opts, 1e-8, cap
                )
                err = error_against(payload, ref) if status == "ok" else (math.nan,) * 2
                add(
                    case,
                    "py-pde",
                    label,
                    n,
                    1e-8,
                    seconds,
                    err,
                    "converged" if status == "ok" else status,
                    steps,
                )

    cost = _cost_growth(reps, echo)
    _write_csv(out / "workprecision.csv", rows)
    _write_csv(out / "cost.csv", cost)
    figures = [_plot_case(case, rows, out) for case in CASES]
    summary = _summary(rows, cost, quick)
    (out / "summary.md").write_text(summary)
    if echo:
        print(summary)
    return {"rows": rows, "cost": cost, "figures": figures, "summary": summary}


def _cost_growth(reps: int, echo: bool) -> list[dict]:
    """Time per step against n, and run time against stiffness (S, |Br|)."""
    rows = []
    p = Params()
    for n in (64, 128, 256, 512, 1024, 2048):
        t, ds = _median(lambda n=n: relax(p, n=n, keep_trajectory=False), reps)
        rows.append(
            {
                "study": "grid",
                "value": n,
                "time_s": t,
                "steps": ds.attrs["steps"],
                "time_per_step_s": t / max(ds.attrs["steps"], 1),
            }
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, values in (
            ("S", (100.0, 300.0, 1000.0, 3000.0)),
            ("Br", (-1.0, -10.0, -100.0, -1000.0)),
        ):
            for v in values:
                q = p.replace(**{name: v})
                t, ds = _median(lambda q=q: relax(q, keep_trajectory=False), reps)
                rows.append(
                    {
                        "study": name,
                        "value": v,
                        "time_s": t,
                        "steps": ds.attrs["steps"],
                        "time_per_step_s": t / max(ds.attrs["steps"], 1),
                    }
                )
    if echo:
        for r in rows:
            print(
                f"  cost {r['study']:4s} {r['value']:8g} {r['time_s'] * 1e3:9.2f} ms "
                f"{r['steps']:6d} steps"
            )
    return rows


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _plot_case(case: str, rows: list[dict], out: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    series = {}
    for r in rows:
        if r["case"] != case or r["status"] != "converged":
            continue
        key = r["solver"] if r["series"] != "relax tolerance" else "ros2 n=256, tol"
        series.setdefault(key, []).append(r)
    for key, rs in series.items():
        ax.loglog([r["error"] for r in rs], [r["time_s"] for r in rs], "o-", label=key)
        if key.startswith("granpde") or key.startswith("py-pde"):
            for r in rs:
                ax.annotate(
                    str(r["n"]),
                    (r["error"], r["time_s"]),
                    fontsize=6,
                    xytext=(2, 2),
                    textcoords="offset points",
                )
    timeouts = [r for r in rows if r["case"] == case and r["status"] == "timeout"]
    for r in timeouts:
        ax.axhline(r["time_s"], ls=":", color="gray")
        ax.text(
            ax.get_xlim()[0],
            r["time_s"],
            f" {r['solver']} n={r['n']}: > cap",
            fontsize=7,
            va="bottom",
        )
    ax.set_xlabel("max error vs steady solution (tol 1e-10)")
    ax.set_ylabel("wall time [s] (median of warm runs)")
    ax.set_title(f"work-precision, {case} (labels: n)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    path = out / f"workprecision-{case}.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def _summary(rows: list[dict], cost: list[dict], quick: bool) -> str:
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
            x
            for x in rows
            if x["case"] == r["case"]
            and x["n"] == r["n"]
            and x["solver"] == "granpde ros2"
            and x["series"] == "relax grid"
        )
        ratio = r["time_s"] / ours["time_s"]
        prefix = ">= " if r["status"] == "timeout" else ""
        err = (
            f"{r['error']:.2e} vs {ours['error']:.2e}"
            if r["status"] == "converged"
            else r["status"]
        )
        lines.append(
            f"| {r['case']} | {r['solver']} | {r['n']} | {prefix}"
            f"{r['time_s']:.3g} s | {ours['time_s'] * 1e3:.2f} ms | "
            f"{prefix}{ratio:.0f}x | {err} |"
        )
    lines += [
        "",
        "## Work-precision table",
        "",
        "| case | series | solver | n | tol | time [ms] | error | steps |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['series']} | {r['solver']} | {r['n']} | "
            f"{r['tol']:.0e} | {r['time_s'] * 1e3:.2f} | {r['error']:.2e} | "
            f"{r['steps']} |"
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
