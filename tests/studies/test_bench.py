"""The bench and stress harnesses: error measure on a known answer, classification."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
import xarray as xr
from helpers.steady import LINEAR, exact_linear

from granpde import Params, PhysicalRangeWarning, relax, solve_steady
from granpde.steady.solve import make_profile_dataset
from granpde.studies.bench import (
    RelaxTimer,
    cost_growth,
    error_against,
    format_summary,
    median_time,
    sparsity_pattern,
)
from granpde.studies.capped import run_capped
from granpde.studies.stress import LEVELS, RELAX, STEADY, run_batch, sample_cases


@pytest.fixture(scope="module")
def known():
    """The closed-form solution (c = 0, Br = 0, B32 = 0) as a reference Dataset."""
    p = Params(alpha_deg=30, **LINEAR)
    y = np.linspace(-1, 1, 20001)
    U, phi = exact_linear(p, y)
    dU = np.gradient(U, y, edge_order=2)
    dphi = p.g_y / p.Bp * phi
    return p, make_profile_dataset(p, y, U, phi, dU, dphi, {"converged": 1})


def _range_warning(ref):
    """The PhysicalRangeWarning of a solve of the closed-form case, whose
    phi (no compaction stress) exceeds 1 at the bottom plate."""
    assert ref.phi.max() > 1
    return pytest.warns(PhysicalRangeWarning, match=r"phi leaves \[0, 1\]")


def test_error_measure_on_known_answer_relaxation(known):
    p, ref = known
    with _range_warning(ref):
        ds = relax(p, n=64, keep_trajectory=False)
    eU, ephi = error_against(ds, ref)
    U_exact, _ = exact_linear(p, ds.y_face.values)
    _, phi_exact = exact_linear(p, ds.y.values)
    direct_U = np.max(np.abs(ds.U.isel(t=-1).values - U_exact)) / U_exact.max()
    direct_phi = np.max(np.abs(ds.phi.isel(t=-1).values - phi_exact))
    # the reference's interpolant adds its own error: measured 7.9e-5 of eU
    # (3.0e-4), deterministic (interpolation of a closed form, no iteration);
    # 1e-4 asks it to stay an order below the error it measures
    assert eU == pytest.approx(direct_U, rel=1e-4)
    assert ephi == pytest.approx(direct_phi, rel=1e-4)
    assert 1e-6 < ephi < 1e-2  # a discretisation error, not zero


def test_error_measure_on_known_answer_steady(known):
    p, ref = known
    with _range_warning(ref):
        ds = solve_steady(p, tol=1e-5)
    eU, ephi = error_against(ds, ref)
    assert eU < 1e-6 and ephi < 1e-6
    assert error_against(ref, ref) == (0.0, 0.0)


def test_sparsity_pattern_is_banded_and_complete():
    p = Params()
    n = 16
    pattern = sparsity_pattern(p, n).toarray()
    assert pattern.shape == (2 * n, 2 * n)
    assert pattern.sum() < 12 * 2 * n  # banded: a few entries per row
    assert pattern[:n, n + 1 :].any() and pattern[n:, :n].any()  # U-phi coupling
    assert not pattern[n].any()  # the bottom-plate velocity never changes


def _blocks(queue) -> None:
    threading.Event().wait()  # never puts a result


def _answers(queue, value) -> None:
    queue.put(("ok", 1.5, 7, value))


def test_capped_runs_are_stopped_or_return_the_childs_result():
    status, seconds, steps, payload = run_capped(_blocks, (), cap=0.2)
    assert (status, steps, payload) == ("timeout", 0, None)
    assert seconds >= 0.2  # waited the whole cap: a lower bound of the run time
    assert run_capped(_answers, ("done",), cap=60.0) == ("ok", 1.5, 7, "done")


def test_median_time_warms_up_and_returns_the_last_result():
    calls = []
    seconds, result = median_time(lambda: calls.append(1) or len(calls), 3)
    assert calls == [1] * 4 and result == 4 and seconds >= 0.0
    with pytest.raises(ValueError, match="repeats"):
        median_time(lambda: None, 0)


class _FakeRelax:
    """Stands in for relax(): counts its calls, steps = n + 10 * S."""

    def __init__(self):
        self.calls = []

    def __call__(self, p, settings):
        self.calls.append((p, settings))
        return xr.Dataset(attrs={"steps": settings.n + 10 * int(p.S)})


def test_relax_timer_measures_each_setting_once():
    run = _FakeRelax()
    timer = RelaxTimer(2, run=run)
    first = timer(Params(), n=64)
    assert timer(Params(), n=64, method="ros2", tol=1e-8) is first
    assert len(run.calls) == 3  # one warm-up, two timed runs
    timer(Params(), n=1024)  # above n = 512: one timed run
    timer(Params(), n=64, method="ptc")
    assert len(run.calls) == 3 + 2 + 3
    assert {(p, s.n, s.method, s.tol) for p, s in timer.measured} == {
        (Params(), 64, "ros2", 1e-8),
        (Params(), 1024, "ros2", 1e-8),
        (Params(), 64, "ptc", 1e-8),
    }
    assert all(not s.keep_trajectory for _, s in timer.measured)


def test_cost_growth_reuses_the_base_case_runs():
    run = _FakeRelax()
    timer = RelaxTimer(1, run=run)
    cost = cost_growth(timer, echo=False)
    assert [c["study"] for c in cost] == ["grid"] * 6 + ["S"] * 4 + ["Br"] * 4
    # S = 100 and Br = -10 are the base case at n = 256, already in the grid study
    assert len(timer.measured) == len(cost) - 2
    base = next(c for c in cost if c["study"] == "grid" and c["value"] == 256)
    for study, value in (("S", 100.0), ("Br", -10.0)):
        same = next(c for c in cost if (c["study"], c["value"]) == (study, value))
        assert (same["time_s"], same["steps"]) == (base["time_s"], base["steps"])
    for c in cost:
        assert c["time_per_step_s"] == pytest.approx(c["time_s"] / c["steps"])


def test_stress_sample_is_balanced_and_includes_corners():
    cases = sample_cases(60)
    for name, levels in LEVELS.items():
        counts = [sum(c[name] == v for c in cases[-60:]) for v in levels]
        assert max(counts) - min(counts) <= 1 + 24, counts
        for v in levels:  # every level seen with the rest at the base case
            assert any(c[name] == v for c in cases[:30])


def test_stress_outputs_are_written(tmp_path):
    from granpde.core.errors import OUTCOMES
    from granpde.plotting.figures import plot_stress_map
    from granpde.studies.stress import report

    corners = (
        [100.0, 3.0, 20.0, 2.5, 0.4, -10.0, 10.0],
        [100.0, 3.0, 20.0, 2.5, 0.4, -0.1, 10.0],
    )
    rows = run_batch(
        [dict(zip(LEVELS, v, strict=True)) for v in corners], STEADY, RELAX
    )
    path = plot_stress_map(
        rows,
        tmp_path / "map.png",
        levels=LEVELS,
        outcomes=OUTCOMES,
        solvers=("steady_status", "relax_status"),
    )
    assert path.read_bytes()[:4] == b"\x89PNG"
    text = report(rows, 1.0)
    assert "| converged | 1 | 1 |" in text
    assert "| phi leaves [0, 1] | 1 | 1 |" in text


def _bench_row(solver, series, status, time_s, error, n=256):
    return {
        "case": "fig2", "series": series, "solver": solver, "n": n, "tol": 1e-8,
        "time_s": time_s, "error": error, "steps": 10, "status": status,
    }  # fmt: skip


def test_summary_gives_a_ratio_only_where_it_means_one():
    ours = _bench_row("granpde ros2", "relax grid", "converged", 0.002, 1e-9)
    rows = [
        ours,
        _bench_row("py-pde euler", "py-pde", "converged", 2.0, 2e-9),
        _bench_row("py-pde rk", "py-pde", "timeout", 25.0, math.nan),
        _bench_row("py-pde implicit", "py-pde", "crashed", 0.4, math.nan),
    ]
    grid = [
        {"study": "grid", "value": n, "time_s": 1e-6 * n * 10, "steps": 10,
         "time_per_step_s": 1e-6 * n}
        for n in (64, 128, 256)
    ]  # fmt: skip
    text = format_summary(rows, grid, quick=True)
    speedup, work = text.split("## Work-precision table")
    lines = {ln.split(" | ")[1]: ln for ln in speedup.splitlines() if "| fig2 |" in ln}
    assert "| 2 s | 2.00 ms | 1000x | 2.00e-09 vs 1.00e-09 |" in lines["py-pde euler"]
    assert "| >= 25 s | 2.00 ms | >= 12500x | timeout |" in lines["py-pde rk"]
    # a crashed run: its outcome, no time and no ratio
    assert lines["py-pde implicit"].endswith("| - | 2.00 ms | - | crashed |")
    crashed = [ln for ln in work.splitlines() if "py-pde implicit" in ln]
    assert crashed[0].endswith("| - | crashed | 10 |")
    assert "n^1.00" in text and text.startswith("# granpde bench (quick)")


def test_summary_gives_no_ratio_against_a_failed_or_missing_ros2_run():
    rows = [
        _bench_row("granpde ros2", "relax grid", "failed", 0.002, math.nan),
        _bench_row("py-pde euler", "py-pde", "converged", 2.0, 2e-9),
        _bench_row("py-pde euler", "py-pde", "converged", 3.0, 2e-9, n=512),
    ]
    grid = [
        {"study": "grid", "value": n, "time_s": 1e-6 * n * 10, "steps": 10,
         "time_per_step_s": 1e-6 * n}
        for n in (64, 128, 256)
    ]  # fmt: skip
    speedup = format_summary(rows, grid).split("## Work-precision table")[0]
    lines = [ln for ln in speedup.splitlines() if "| py-pde euler |" in ln]
    # was: '| 1000x | 2.00e-09 vs nan |' and, with no ros2 run, StopIteration
    assert lines[0].endswith("| 2 s | - | - | converged, ros2 failed |")
    assert lines[1].endswith("| 3 s | - | - | converged, no ros2 run |")
