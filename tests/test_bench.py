"""The bench and stress harnesses: error measure on a known answer, classification."""

from __future__ import annotations

import numpy as np
import pytest
from test_steady import LINEAR, exact_linear

from granpde import Params, relax, solve_steady
from granpde.bench import _pypde_run, error_against, sparsity_pattern
from granpde.steady import SteadyStateError, make_profile_dataset
from granpde.stress import LEVELS, RELAX, STEADY, run_batch, sample_cases


@pytest.fixture(scope="module")
def known():
    """The closed-form solution (c = 0, Br = 0, B32 = 0) as a reference Dataset."""
    p = Params(alpha_deg=30, **LINEAR)
    y = np.linspace(-1, 1, 20001)
    U, phi = exact_linear(p, y)
    dU = np.gradient(U, y, edge_order=2)
    dphi = p.g_y / p.Bp * phi
    return p, make_profile_dataset(p, y, U, phi, dU, dphi, {"converged": 1})


def test_error_measure_on_known_answer_relaxation(known):
    p, ref = known
    ds = relax(p, n=64, keep_trajectory=False)
    eU, ephi = error_against(ds, ref)
    U_exact, _ = exact_linear(p, ds.y_face.values)
    _, phi_exact = exact_linear(p, ds.y.values)
    direct_U = np.max(np.abs(ds.U.isel(t=-1).values - U_exact)) / U_exact.max()
    direct_phi = np.max(np.abs(ds.phi.isel(t=-1).values - phi_exact))
    assert eU == pytest.approx(direct_U, rel=1e-4)
    assert ephi == pytest.approx(direct_phi, rel=1e-4)
    assert 1e-6 < ephi < 1e-2  # a discretisation error, not zero


def test_error_measure_on_known_answer_steady(known):
    p, ref = known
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


def test_pypde_runs_are_capped():
    status, seconds, steps, payload = _pypde_run(
        Params(), 32, "py-pde:runge-kutta", {"adaptive": True}, 1e-8, cap=2.0
    )
    assert status == "timeout" and 2.0 <= seconds < 10.0


def test_stress_sample_is_balanced_and_includes_corners():
    cases = sample_cases(60)
    for name, levels in LEVELS.items():
        counts = [sum(c[name] == v for c in cases[-60:]) for v in levels]
        assert max(counts) - min(counts) <= 1 + 24, counts
        for v in levels:  # every level seen with the rest at the base case
            assert any(c[name] == v for c in cases[:30])


def test_stress_outputs_are_written(tmp_path):
    from granpde.stress import _plot_map, _report

    corners = (
        [100.0, 3.0, 20.0, 2.5, 0.4, -10.0, 10.0],
        [100.0, 3.0, 20.0, 2.5, 0.4, -0.1, 10.0],
    )
    rows = run_batch(
        [dict(zip(LEVELS, v, strict=True)) for v in corners], STEADY, RELAX
    )
    _plot_map(rows, tmp_path / "map.png")
    assert (tmp_path / "map.png").read_bytes()[:4] == b"\x89PNG"
    report = _report(rows, 1.0)
    assert "| converged | 1 | 1 |" in report
    assert "| phi leaves [0, 1] | 1 | 1 |" in report
