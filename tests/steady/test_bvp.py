"""The bvp method's budget and its last-resort mode (granpde.steady.bvp), as
collocation's last resort runs it (issue 28: failure that costs no more than
success)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granpde import Params, SteadySettings
from granpde.core.errors import SteadyStateError
from granpde.steady import bvp as B
from granpde.studies.stress import case_params

#: the stress corner whose collocation start fails and whose last resort
#: fails too (S = 3000, 2M1 + M2 = 100, alpha = 90, G = 10, N = 0.05,
#: Br = -0.1, k = 1000)
NO_SOLUTION = {
    "S": 3000.0,
    "2M1+M2": 100.0,
    "alpha_deg": 90.0,
    "G": 10.0,
    "N": 0.05,
    "Br": -0.1,
    "k": 1000.0,
}

LOOSE = SteadySettings(method="bvp", tol=1e-4, max_nodes=50_000)


@pytest.fixture
def runs(monkeypatch):
    """The parameters of every solve_bvp run that ran, in order."""
    seen: list[Params] = []
    real = B._solve_once

    def counted(p, *args):
        out = real(p, *args)  # a run the budget refuses raises first
        seen.append(p)
        return out

    monkeypatch.setattr(B, "_solve_once", counted)
    return seen


def test_the_budget_stops_at_its_runs(runs):
    """With a budget of 2 runs the third is refused before it starts, with
    the setting's name; the budget counts what was run."""
    budget = B.FallbackBudget(runs=2, seconds=math.inf)
    with pytest.raises(B._OutOfBudget, match="fallback_solves=2 solve_bvp runs"):
        with B.budgeted(budget):
            B.solve_bvp_steady(
                case_params(NO_SOLUTION), LOOSE, None, None, last_resort=True
            )
    assert budget.used == 2
    assert len(runs) == 2
    # cleared after the block: method="bvp" runs without a budget
    assert B._BUDGET.get() is None
    ds = B.solve_bvp_steady(Params(), SteadySettings(method="bvp"), None, None)
    assert ds.attrs["converged"] == 1


def test_the_budget_stops_at_its_time():
    """A spent time budget stops at the first right-hand side, naming
    fallback_time."""
    with pytest.raises(B._OutOfBudget, match="fallback_time=1e-09 s"):
        with B.budgeted(B.FallbackBudget(runs=10, seconds=1e-9)):
            B.solve_bvp_steady(
                case_params(NO_SOLUTION), LOOSE, None, None, last_resort=True
            )


def test_the_last_resort_tries_one_direct_run_then_the_continuation(runs):
    """As collocation's last resort solve_bvp tries its direct solve once,
    not re-meshed (re-meshed three times at 10000 nodes it was 6 of 10 s
    there), then continues from the easy parameters: its second run is at
    S = 100. As method="bvp" the second run is the direct solve re-meshed."""
    p = case_params(NO_SOLUTION)
    for last_resort, second_S in ((True, 100.0), (False, p.S)):
        runs.clear()
        with pytest.raises(B._OutOfBudget):
            with B.budgeted(B.FallbackBudget(runs=2, seconds=math.inf)):
                B.solve_bvp_steady(p, LOOSE, None, None, last_resort=last_resort)
        assert [q.S for q in runs] == [p.S, second_S]


def test_a_last_resort_run_is_re_meshed_once(runs, monkeypatch):
    """A last-resort run that hits its stage limit (5000 nodes) is re-meshed
    once, not three times: a stubbed solve that never converges is run twice
    per solve (method="bvp": four times, at 10000 nodes)."""
    p = case_params(NO_SOLUTION)

    class Stalled:
        status, message = 1, "stub: the maximum number of mesh nodes is exceeded"
        y = np.zeros((4, 3))

    limits: list[int] = []

    def stalled(p, y0, z0, tol, max_nodes):
        limits.append(max_nodes)
        return Stalled()

    monkeypatch.setattr(B, "_solve_once", stalled)
    monkeypatch.setattr(B, "_ok", lambda sol: False)
    monkeypatch.setattr(B, "_remesh", lambda sol, n: (None, None))
    B._solve_remeshed(p, None, None, 1e-4, 50_000, stages=B._LAST_RESORT_STAGES)
    assert limits == [5000, 5000]
    limits.clear()
    B._solve_remeshed(p, None, None, 1e-4, 50_000)
    assert limits == [10_000] * 4


@pytest.mark.filterwarnings("ignore::granpde.PhysicalRangeWarning")
def test_a_failed_refinement_in_the_last_resort_is_the_end(runs):
    """From a first guess (the looser answer) the last resort does not fall
    back to a continuation, which would repeat the path that found it."""
    p = case_params(NO_SOLUTION)
    with B.budgeted(B.FallbackBudget(runs=40, seconds=math.inf)):
        guess = B.solve_bvp_steady(p, LOOSE, None, None, last_resort=True)
    runs.clear()
    tight = SteadySettings(method="bvp", tol=1e-13, max_nodes=2000)
    with pytest.raises(SteadyStateError):
        B.solve_bvp_steady(p, tight, None, guess, last_resort=True)
    # one run from the guess and its one re-mesh, all at the target
    assert 1 <= len(runs) <= 2
    assert all(q == p for q in runs)
