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
classification is recorded. Where the relaxation converged, the column
``growth_rate`` holds the leading growth rate of its linearisation
(:func:`granpde.stability`). Outputs: ``stress.csv``, ``stress-map.png``
(share of each outcome per parameter level, per solver) and ``stress.md``.
"""

from __future__ import annotations

import time
import warnings
from functools import partial
from pathlib import Path

import numpy as np

from ..analysis.linear_stability import stability
from ..core.deprecation import renamed_keyword
from ..core.errors import CONVERGED, OUTCOMES, NumericalError
from ..core.params import C_NORMAL, ParameterWarning, Params, PhysicalRangeWarning
from ..io.atomic import csv_bytes
from ..io.rows import Column
from ..io.transaction import OutputSet
from ..plotting.bench import plot_stress_map
from ..relaxation.fv_steady import ptc_settings
from ..relaxation.grid import interleave
from ..settings.relax import RelaxSettings
from ..settings.steady import SteadySettings
from ..steady.solve import solve_steady
from .case import run_case
from .executor import Executor

__all__ = [
    "LEVELS",
    "COLUMNS",
    "sample_cases",
    "run_batch",
    "run_stress",
    "report",
    "solve_times",
    "case_params",
]

LEVELS: dict[str, list[float]] = {
    "S": [100.0, 1000.0, 3000.0],
    C_NORMAL: [0.0, 3.0, 30.0, 100.0],
    "alpha_deg": [0.0, 10.0, 45.0, 80.0, 90.0],
    "G": [0.5, 2.5, 10.0],
    "N": [0.05, 0.4, 0.65],
    "Br": [-0.1, -10.0, -1000.0],
    "k": [0.0, 10.0, 1000.0],
}


def case_params(values: dict) -> Params:
    """The parameters of one stress case (a dict of :data:`LEVELS` keys).

    ``c_normal`` sets M2 = c_normal - 2 M1 at the default M1; the other keys
    are :class:`~granpde.Params` fields. Corners outside the physical range
    are built without a warning: they are there on purpose.
    """
    changes = dict(values)
    c = changes.pop(C_NORMAL, None)
    if c is not None:
        changes["M2"] = c - 2 * Params().M1
    with warnings.catch_warnings():
        # the corners are outside the physical range on purpose
        warnings.simplefilter("ignore", ParameterWarning)
        return Params().replace(**changes)


def sample_cases(n_random: int, seed: int = 0) -> list[dict]:
    """One-at-a-time corners plus a balanced random sample of the full grid."""
    base = Params()
    base_values = {
        "S": base.S,
        C_NORMAL: base.c_normal,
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


#: the harness's entries beyond a case's row (:data:`granpde.io.rows.ROW`)
COLUMNS = (
    Column(
        "growth_rate",
        "leading growth rate of the relaxation's linearisation (NaN where the "
        "relaxation did not converge)",
    ),
)

#: solver settings of the stress harness: a coarser grid and tighter limits
#: than the defaults, so that every corner ends (converged or classified) fast
STEADY = SteadySettings(max_nodes=50_000)
RELAX = RelaxSettings(n=128, keep_trajectory=False, max_steps=50_000)


def run_batch(batch: list[dict], steady: SteadySettings, relax: RelaxSettings) -> list:
    """Both solvers on each case of a batch; the classified outcomes."""
    rows = []
    for values in batch:
        with warnings.catch_warnings():
            # recorded as the outcome "phi leaves [0, 1]"
            warnings.simplefilter("ignore", PhysicalRangeWarning)
            case = run_case(case_params(values), steady, relax, progress=False)
        row = dict(values)
        row.update(case.row)  # the row's own keys (granpde.io.rows.ROW)
        row["growth_rate"] = _growth_rate(case, relax)
        rows.append(row)
    return rows


def _warm_up(steady: SteadySettings, relax: RelaxSettings) -> bool:
    """Load (or compile) the kernels of both solvers, the steady solver's last
    resort and the spectrum once per worker, before the timed cases:
    otherwise each worker's first case carried the load in its solve times
    (0.45-0.50 s of steady solve, 0.003 s after it)."""
    # the base case (Params' defaults: the homotopy's easy end, which
    # converges directly)
    run_batch([{}], steady, relax)
    # and the kernel of solve_bvp's right-hand side, which the steady
    # solver's last resort loads at its first use
    solve_steady(Params(), method="bvp")
    return True


def _growth_rate(case, relax: RelaxSettings) -> float:
    """Leading growth rate of the relaxation at the case's relaxed state
    (:func:`granpde.stability`, Newton from that state; NaN if the relaxation
    or the spectrum failed)."""
    ds = case.relaxed
    if ds is None or case.row.get("relax_status") != "converged":
        return float("nan")
    z = interleave(ds["phi"].values[-1], ds["U"].values[-1])
    try:
        # the spectrum's steady state is ptc's whatever the stress run's method
        st = stability(
            case.params,
            settings=ptc_settings(relax, "stress"),
            initial=z,
            modes=1,
            check_convergence=False,
        )
    except NumericalError:
        return float("nan")
    return float(st["growth_rate"][0])


def run_stress(
    out_dir: str | Path | None = None,
    *,
    quick: bool = False,
    executor: Executor | None = None,
    steady: SteadySettings = STEADY,
    relax: RelaxSettings = RELAX,
    echo: bool = True,
    out: str | Path | None = None,
    overwrite: bool = False,
) -> list[dict]:
    """Run the sample (60 random cases if ``quick``, else 200) and write outputs.

    Args:
        out_dir: output folder (created; default ``runs/out/stress``).
        quick: 60 random cases instead of 200.
        executor: where to run (default: a LocalCluster of 2 workers).
        steady: settings of the steady solver (default the harness's coarser
            :data:`STEADY`).
        relax: settings of the relaxation (default :data:`RELAX`).
        echo: print each case and the report.
        out: deprecated name of ``out_dir``.
        overwrite: replace the outputs of an earlier run (``stress.csv``,
            ``stress-map.png``, ``stress.md``: one set, see
            :class:`granpde.io.transaction.OutputSet`; refused before any work).

    Returns:
        One row per case: its parameter levels and the row of
        :func:`granpde.run_case` (``granpde.io.rows.ROW``).
    """
    out_dir = renamed_keyword("run_stress", "out", out, "out_dir", out_dir)
    out = Path("runs/out/stress" if out_dir is None else out_dir)
    names = ["stress.csv", "stress-map.png", "stress.md"]
    with OutputSet(out, names, overwrite, owner="stress") as outputs:
        return _run_stress(outputs, quick, executor, steady, relax, echo)


def _run_stress(outputs, quick, executor, steady, relax, echo) -> list[dict]:
    cases = sample_cases(60 if quick else 200)
    start = time.perf_counter()
    rows: list[dict] = []

    def collect(result):
        rows.extend(result)
        if echo:
            for row in result:
                print(
                    f"  [{len(rows):3d}/{len(cases)}] "
                    f"steady={row['steady_status']:18s} "
                    f"relax={row['relax_status']:18s} "
                    + " ".join(f"{k}={row[k]:g}" for k in LEVELS)
                )

    executor = Executor(workers=2) if executor is None else executor
    executor.map(
        run_batch,
        cases,
        kwargs={"steady": steady, "relax": relax},
        on_result=collect,
        warm_up=partial(_warm_up, steady, relax),
    )
    order = {tuple(c[k] for k in LEVELS): i for i, c in enumerate(cases)}
    rows.sort(key=lambda r: order[tuple(r[k] for k in LEVELS)])
    fields = sorted({k for r in rows for k in r}, key=lambda k: (k not in LEVELS, k))
    outputs.write_bytes("stress.csv", csv_bytes(rows, fields))
    outputs.write_with(
        "stress-map.png",
        lambda path: plot_stress_map(
            rows,
            path,
            levels=LEVELS,
            outcomes=OUTCOMES,
            solvers=("steady_status", "relax_status"),
        ),
    )
    text = report(rows, time.perf_counter() - start, n=relax.n)
    outputs.write_bytes("stress.md", text.encode())
    outputs.commit()
    if echo:
        print(text)
    return rows


def solve_times(rows: list[dict]) -> dict:
    """The solve times of a stress run: ``steady`` and ``relax`` (seconds
    summed over the cases, each solver's own ``wall_time``), their
    ``ratio``, and the slowest steady case (``slowest``, its ``row``; None
    without rows). :func:`run_stress` has each worker load the kernels
    before its first timed case (:func:`_warm_up`)."""
    steady = [float(r.get("steady_wall_time", np.nan)) for r in rows]
    relax = [float(r.get("relax_wall_time", np.nan)) for r in rows]
    sum_s, sum_r = float(np.nansum(steady)), float(np.nansum(relax))
    worst = int(np.nanargmax(steady)) if rows and not np.all(np.isnan(steady)) else 0
    return {
        "steady": sum_s,
        "relax": sum_r,
        "ratio": sum_s / sum_r if sum_r > 0 else float("nan"),
        "slowest": steady[worst] if rows else float("nan"),
        "row": rows[worst] if rows else None,
    }


def _time_lines(rows: list[dict]) -> list[str]:
    """The report's paragraph on the solve times (:func:`solve_times`)."""
    t = solve_times(rows)
    if t["row"] is None or not np.isfinite(t["slowest"]):
        return []
    case = ", ".join(f"{k} = {t['row'][k]:g}" for k in LEVELS)
    return [
        "",
        f"Solve times summed over the cases: steady {t['steady']:.2f} s, "
        f"relaxation {t['relax']:.2f} s ({t['ratio']:.2f}x); the slowest "
        f"steady solve {t['slowest']:.2f} s ({case}: "
        f"{t['row']['steady_status']}).",
    ]


def report(rows: list[dict], seconds: float, *, n: int = RELAX.n) -> str:
    """The Markdown report of a stress run (``stress.md``).

    Args:
        rows: the rows of :func:`run_batch` (or :func:`run_stress`).
        seconds: the wall time of the run, for the header.
        n: cells of the relaxation the rows were computed with.

    Returns:
        The outcomes counted per solver, the largest differences where both
        converged, the solve times (:func:`solve_times`), the range of the
        leading growth rates and a table of the failed cases.
    """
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
            f"| {outcome} | {sum(r['steady_status'] == outcome for r in rows)} | "
            f"{sum(r['relax_status'] == outcome for r in rows)} |"
        )
    both = [
        r
        for r in rows
        if r["steady_status"] == r["relax_status"] == CONVERGED
        and "diff_max_rel_U" in r
        and np.isfinite(r["diff_max_rel_U"])
    ]
    if both:
        lines += [
            "",
            f"Where both converged ({len(both)} cases) the relaxation "
            f"(n = {n}) and the steady solver differ by at most "
            f"{max(r['diff_max_rel_U'] for r in both):.2e} in U/max U and "
            f"{max(r['diff_max_phi'] for r in both):.2e} in phi (median "
            f"{np.median([r['diff_max_phi'] for r in both]):.2e}).",
        ]
    lines += _time_lines(rows)
    rates = [
        r["growth_rate"] for r in rows if np.isfinite(r.get("growth_rate", np.nan))
    ]
    if rates:
        lines += [
            "",
            f"Leading growth rate of the relaxation (`granpde.stability`, "
            f"{len(rates)} cases): from {min(rates):.4g} to {max(rates):.4g}; "
            f"{sum(g >= 0 for g in rates)} cases with growth rate >= 0.",
        ]
    lines += [
        "",
        "## Failures",
        "",
        "| " + " | ".join(LEVELS) + " | steady | relax |",
        "| " + " | ".join("---" for _ in LEVELS) + " | --- | --- |",
    ]
    for r in rows:
        if r["steady_status"] != CONVERGED or r["relax_status"] != CONVERGED:
            lines.append(
                "| "
                + " | ".join(f"{r[k]:g}" for k in LEVELS)
                + f" | {r['steady_status']} | {r['relax_status']} |"
            )
    return "\n".join(lines) + "\n"
