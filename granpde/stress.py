"""Stability stress: both solvers over the corners of parameter space.

``granpde stress`` runs the steady solver and the relaxation on a sample of the
grid S x (2 M1 + M2) x alpha x G x N x Br x k (:data:`LEVELS`): every level of
every parameter with the others at the base case (one at a time), plus a
balanced random sample in which each level of each parameter appears equally
often. Each case ends converged or with a classified failure:

steady: ``node limit`` (mesh needs more than ``max_nodes``), ``no steady
solution`` (Newton/continuation failed), ``phi leaves [0, 1]`` (a converged
profile with phi > 1: outside the physical range);
relax: ``blow-up`` (non-finite or phi <= 0 that no step avoids), ``residual
stall`` (not steady within the step or time limit), ``phi leaves [0, 1]``.

Never a silent NaN: both solvers raise on numerical failure, and the
classification is recorded. Outputs: ``stress.csv``, ``stress-map.png`` (share
of each outcome per parameter level, per solver) and ``stress.md``.
"""

from __future__ import annotations

import csv
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

import numpy as np

from .params import Params

__all__ = ["LEVELS", "sample_cases", "run_case", "run_stress", "classify_steady"]

LEVELS: dict[str, list[float]] = {
    "S": [100.0, 1000.0, 3000.0],
    "2M1+M2": [0.0, 3.0, 30.0, 100.0],
    "alpha_deg": [0.0, 10.0, 45.0, 80.0, 90.0],
    "G": [0.5, 2.5, 10.0],
    "N": [0.05, 0.4, 0.65],
    "Br": [-0.1, -10.0, -1000.0],
    "k": [0.0, 10.0, 1000.0],
}
OUTCOMES = (
    "converged",
    "node limit",
    "no steady solution",
    "blow-up",
    "residual stall",
    "phi leaves [0, 1]",
    "error",
)


def _params(values: dict) -> Params:
    changes = dict(values)
    c = changes.pop("2M1+M2", None)
    if c is not None:
        changes["M2"] = c - 2 * Params().M1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Params().replace(**changes)


def sample_cases(n_random: int, seed: int = 0) -> list[dict]:
    """One-at-a-time corners plus a balanced random sample of the full grid."""
    base = Params()
    base_values = {
        "S": base.S,
        "2M1+M2": base.c_normal,
        "alpha_deg": base.alpha_deg,
        "G": base.G,
        "N": base.N,
        "Br": base.Br,
        "k": base.k,
    }
    cases, seen = [], set()

    def add(values):
        key = tuple(values[k] for k in LEVELS)
        if key not in seen:
            seen.add(key)
            cases.append(dict(values))

    for name, levels in LEVELS.items():
        for v in levels:
            add(dict(base_values, **{name: v}))
    rng = np.random.default_rng(seed)
    columns = {}
    for name, levels in LEVELS.items():
        reps = -(-n_random // len(levels))
        columns[name] = rng.permutation(np.tile(levels, reps)[:n_random])
    for i in range(n_random):
        add({name: float(columns[name][i]) for name in LEVELS})
    return cases


def classify_steady(err_or_ds) -> str:
    """Outcome class of a steady solve (a Dataset or the error it raised)."""
    if isinstance(err_or_ds, Exception):
        return (
            "node limit"
            if "maximum number of mesh nodes" in str(err_or_ds)
            else ("no steady solution")
        )
    phi = err_or_ds.phi.values
    return "phi leaves [0, 1]" if phi.max() > 1 or phi.min() < 0 else "converged"


def run_case(
    values: dict,
    *,
    n: int = 128,
    max_nodes: int = 50_000,
    max_steps: int = 50_000,
    method: str = "ros2",
) -> dict:
    """Both solvers on one case (relax with ``method``); the classified outcome."""
    from .compare import compare
    from .pde import RelaxationError
    from .relax import relax
    from .steady import SteadyStateError, solve_steady

    p = _params(values)
    row = dict(values)
    t = time.perf_counter()
    st = None
    try:
        st = solve_steady(p, max_nodes=max_nodes)
        row["steady"] = classify_steady(st)
        row["steady_nodes"] = int(st.attrs["nodes"])
    except SteadyStateError as err:
        row["steady"] = classify_steady(err)
        row["steady_detail"] = err.reason
    except Exception as err:  # a bug, not a numerical outcome: record it loudly
        row["steady"] = "error"
        row["steady_detail"] = repr(err)
    row["steady_time"] = time.perf_counter() - t
    t = time.perf_counter()
    try:
        rx = relax(
            p,
            n=n,
            method=method,
            keep_trajectory=False,
            max_steps=max_steps,
            progress=False,
        )
        phi = rx.phi.values
        row["relax"] = "phi leaves [0, 1]" if phi.max() > 1 else "converged"
        row["relax_steps"] = int(rx.attrs["steps"])
        if st is not None:
            c = compare(rx, st)
            row["diff_U"] = float(c.max_rel_dU)
            row["diff_phi"] = float(c.max_abs_dphi)
    except RelaxationError as err:
        row["relax"] = (
            "blow-up" if err.reason in ("blow-up", "NaN") else "residual stall"
        )
        row["relax_detail"] = str(err)
    except Exception as err:  # a bug, not a numerical outcome: record it loudly
        row["relax"] = "error"
        row["relax_detail"] = repr(err)
    row["relax_time"] = time.perf_counter() - t
    return row


def run_stress(
    out: str | Path = "runs/out/stress",
    *,
    quick: bool = False,
    workers: int = 2,
    echo: bool = True,
    method: str = "ros2",
) -> list[dict]:
    """Run the sample (60 random cases if ``quick``, else 200) and write outputs.

    ``method`` is the relaxation's method (see :func:`granpde.relax`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = sample_cases(60 if quick else 200)
    start = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for i, row in enumerate(
            pool.map(partial(run_case, method=method), cases, chunksize=2)
        ):
            rows.append(row)
            if echo:
                print(
                    f"  [{i + 1:3d}/{len(cases)}] steady={row['steady']:18s} "
                    f"relax={row['relax']:18s} "
                    + " ".join(f"{k}={row[k]:g}" for k in LEVELS)
                )
    fields = sorted({k for r in rows for k in r}, key=lambda k: (k not in LEVELS, k))
    with (out / "stress.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    _plot_map(rows, out / "stress-map.png")
    report = _report(rows, time.perf_counter() - start)
    (out / "stress.md").write_text(report)
    if echo:
        print(report)
    return rows


def _plot_map(rows: list[dict], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(16, 6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(LEVELS), sharey=True)
    colors = dict(
        zip(
            OUTCOMES,
            [
                "tab:green",
                "tab:orange",
                "tab:red",
                "black",
                "tab:purple",
                "tab:blue",
                "magenta",
            ],
            strict=True,
        )
    )
    for r_i, solver in enumerate(("steady", "relax")):
        for c_i, (name, levels) in enumerate(LEVELS.items()):
            ax = axes[r_i, c_i]
            bottom = np.zeros(len(levels))
            for outcome in OUTCOMES:
                share = np.array(
                    [
                        np.mean(
                            [r[solver] == outcome for r in rows if r[name] == v] or [0]
                        )
                        for v in levels
                    ]
                )
                ax.bar(
                    range(len(levels)),
                    share,
                    bottom=bottom,
                    color=colors[outcome],
                    label=outcome if (r_i, c_i) == (0, 0) else None,
                )
                bottom += share
            ax.set_xticks(range(len(levels)), [f"{v:g}" for v in levels], fontsize=7)
            ax.set_title(f"{solver}: {name}", fontsize=9)
    axes[0, 0].set_ylabel("share of cases")
    axes[1, 0].set_ylabel("share of cases")
    fig.legend(loc="lower center", ncol=len(OUTCOMES), fontsize=8)
    fig.savefig(path, dpi=110, bbox_inches="tight")


def _report(rows: list[dict], seconds: float) -> str:
    lines = [
        "# granpde stress",
        "",
        f"{len(rows)} cases, both solvers, {seconds:.0f} s wall time.",
        "",
        "| outcome | steady | relax |",
        "| --- | --- | --- |",
    ]
    for outcome in OUTCOMES:
        lines.append(
            f"| {outcome} | {sum(r['steady'] == outcome for r in rows)} | "
            f"{sum(r['relax'] == outcome for r in rows)} |"
        )
    both = [
        r
        for r in rows
        if r["steady"] == r["relax"] == "converged"
        and "diff_U" in r
        and np.isfinite(r["diff_U"])
    ]
    if both:
        lines += [
            "",
            f"Where both converged ({len(both)} cases) the relaxation "
            f"(n = 128) and the steady solver differ by at most "
            f"{max(r['diff_U'] for r in both):.2e} in U/max U and "
            f"{max(r['diff_phi'] for r in both):.2e} in phi (median "
            f"{np.median([r['diff_phi'] for r in both]):.2e}).",
        ]
    lines += [
        "",
        "## Failures",
        "",
        "| " + " | ".join(LEVELS) + " | steady | relax |",
        "| " + " | ".join("---" for _ in LEVELS) + " | --- | --- |",
    ]
    for r in rows:
        if r["steady"] != "converged" or r["relax"] != "converged":
            lines.append(
                "| "
                + " | ".join(f"{r[k]:g}" for k in LEVELS)
                + f" | {r['steady']} | {r['relax']} |"
            )
    return "\n".join(lines) + "\n"
