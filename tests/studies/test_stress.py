"""``granpde stress`` records the leading growth rate of each converged case."""

import math

import pytest
from helpers.signals import (
    assert_quiet_interrupt,
    ctrl_c_while_computing,
    start_group,
)

from granpde import Params
from granpde.analysis.linear_stability import stability
from granpde.io.rows import ROW
from granpde.studies.stress import LEVELS, RELAX, STEADY, report, run_batch


def test_stress_rows_have_the_growth_rate():
    corners = (
        [100.0, 3.0, 20.0, 2.5, 0.4, -10.0, 10.0],  # the base case
        [100.0, 3.0, 20.0, 2.5, 0.4, -0.1, 10.0],  # phi leaves [0, 1]
    )
    rows = run_batch(
        [dict(zip(LEVELS, v, strict=True)) for v in corners], STEADY, RELAX
    )
    expected = float(
        stability(Params(), n=RELAX.n, check_convergence=False)["growth_rate"][0]
    )
    assert rows[0]["growth_rate"] == pytest.approx(expected, rel=1e-9)
    assert rows[0]["growth_rate"] == pytest.approx(-1.0565, abs=1e-3)
    assert rows[1]["relax_status"] != "converged" and math.isnan(rows[1]["growth_rate"])
    text = report(rows, 1.0)
    assert "Leading growth rate" in text and "1 cases" in text
    # the report names the grid the rows were computed on, not a fixed one
    assert f"the relaxation (n = {RELAX.n}) and" in text
    assert "the relaxation (n = 64) and" in report(rows, 1.0, n=64)


# --- moved from test_vocabulary.py ---


def test_stress_rows_use_the_row_keys():
    from granpde.studies.stress import COLUMNS, LEVELS, RELAX, STEADY, run_batch

    base = [100.0, 3.0, 20.0, 2.5, 0.4, -10.0, 10.0]
    (row,) = run_batch([dict(zip(LEVELS, base, strict=True))], STEADY, RELAX)
    assert set(row) - set(LEVELS) <= {c.name for c in (*ROW, *COLUMNS)}
    assert row["steady_status"] == row["relax_status"] == "converged"
    for old in ("steady", "relax", "steady_time", "relax_time"):
        assert old not in row


# --- moved from test_interrupts.py ---


def test_ctrl_c_stress_is_quiet(tmp_path):
    # one worker (each costs its imports); two: the sweep test above
    out = str(tmp_path / "st")
    proc = start_group("stress", "--quick", "--workers", "1", "--out", out, "--quiet")
    code, _, err = ctrl_c_while_computing(proc, 2.0, workers=1)
    assert_quiet_interrupt(code, err)


def test_every_worker_loads_the_kernels_before_its_timed_cases(monkeypatch, tmp_path):
    """run_stress hands the executor a warm-up that runs one case through
    both solvers (and the spectrum), so that no case's solve time carries
    the kernels' load (0.45-0.50 s of steady solve in each worker's first
    case before)."""
    from granpde.studies import stress

    calls = {}

    class Recorded(Exception):
        pass

    class Recording:
        def map(self, func, items, *, kwargs, on_result, warm_up=None):
            calls.update(warm_up=warm_up, cases=len(items))
            raise Recorded  # no cases: the warm-up is what this test checks

    seen = []
    monkeypatch.setattr(
        stress, "run_batch", lambda batch, s, r: seen.append(batch) or []
    )
    with pytest.raises(Recorded):
        stress.run_stress(
            tmp_path / "out", quick=True, executor=Recording(), echo=False
        )
    assert calls["cases"] == 78 and callable(calls["warm_up"])
    assert calls["warm_up"]() is True
    (batch,) = seen
    p = stress.case_params(batch[0])
    # the homotopy's easy end, which converges directly
    assert (p.S, p.c_normal, p.Br, p.k, p.G) == (100.0, 3.0, -10.0, 10.0, 2.5)


def test_the_report_gives_the_solve_times_and_the_slowest_case():
    """stress.md sums each solver's own wall times and names the slowest
    steady case with its outcome (the issue's measure: the steady solves
    against the relaxations)."""
    from granpde.studies.stress import solve_times

    base = [100.0, 3.0, 20.0, 2.5, 0.4, -10.0, 10.0]
    rows = [dict(zip(LEVELS, base, strict=True)) for _ in range(2)]
    for r, (s, x) in zip(rows, [(0.5, 0.25), (1.5, 0.75)], strict=True):
        r.update(
            steady_wall_time=s,
            relax_wall_time=x,
            steady_status="converged",
            relax_status="converged",
        )
    rows[1]["S"] = 3000.0
    t = solve_times(rows)
    assert (t["steady"], t["relax"], t["ratio"]) == (2.0, 1.0, 2.0)
    assert t["slowest"] == 1.5 and t["row"] is rows[1]
    text = report(rows, 1.0)
    assert "steady 2.00 s, relaxation 1.00 s (2.00x)" in text
    assert "slowest steady solve 1.50 s (S = 3000, " in text
