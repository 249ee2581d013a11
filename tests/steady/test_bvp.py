"""The bvp method's budget and its last-resort mode (granpde.steady.bvp), as
collocation's last resort runs it (issue 28: failure that costs no more than
success)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.steady import NO_PROGRESS, record_solve_bvp

from granpde import Params, SteadySettings
from granpde.core.errors import FallbackBudgetSpent, SteadyStateError
from granpde.steady import bvp as B
from granpde.studies.stress import case_params

LOOSE = SteadySettings(method="bvp", tol=1e-4, max_nodes=50_000)


@pytest.fixture
def runs(monkeypatch):
    """The node limit of every scipy solve_bvp run that ran, in order."""
    return record_solve_bvp(monkeypatch, "max_nodes")


def test_the_budget_stops_at_its_runs(runs):
    """With a budget of 2 runs the third is refused before it starts, with
    the setting's name; the budget counts what was run."""
    budget = B.FallbackBudget(runs=2, seconds=math.inf)
    with pytest.raises(FallbackBudgetSpent, match="fallback_solves=2 solve_bvp runs"):
        with B.budgeted(budget):
            B.solve_bvp_steady(
                case_params(NO_PROGRESS), LOOSE, None, None, last_resort=True
            )
    assert budget.used == 2
    assert len(runs) == 2
    # cleared after the block: method="bvp" runs without a budget
    runs.clear()
    ds = B.solve_bvp_steady(Params(), SteadySettings(method="bvp"), None, None)
    assert ds.attrs["converged"] == 1
    assert len(runs) >= 1


def test_the_budget_stops_at_its_time():
    """A spent time budget stops at the first right-hand side, naming
    fallback_time."""
    with pytest.raises(FallbackBudgetSpent, match="fallback_time=1e-09 s"):
        with B.budgeted(B.FallbackBudget(runs=10, seconds=1e-9)):
            B.solve_bvp_steady(
                case_params(NO_PROGRESS), LOOSE, None, None, last_resort=True
            )


class _Stalled:
    """A solve_bvp result that never converges: the stage's node limit
    reached (status 1), on a finite iterate."""

    status, message = 1, "stub: the maximum number of mesh nodes is exceeded"
    x = np.linspace(-1.0, 1.0, 41)
    y = yp = np.ones((4, 41))
    rms_residuals = np.ones(40)

    @staticmethod
    def sol(x, nu=0):
        return np.ones((4, np.size(x)))


def test_the_last_resort_runs_smaller_stages_re_meshed_once(monkeypatch):
    """Against a solve_bvp that never converges: as collocation's last
    resort, the direct solve is one run of 5000 nodes, not re-meshed, and
    the continuation's first solve one run and one re-mesh at 5000 (then
    the continuation has failed: 3 runs). As method="bvp": the direct solve
    and its three re-meshes at 10000, the same for the continuation's first
    solve, then the direct solve with the whole node budget (9 runs)."""
    limits: list[int] = []

    def stalled(*args, **kwargs):
        limits.append(kwargs["max_nodes"])
        return _Stalled()

    monkeypatch.setattr(B, "solve_bvp", stalled)
    p = case_params(NO_PROGRESS)
    with pytest.raises(SteadyStateError, match="the continuation failed"):
        B.solve_bvp_steady(p, LOOSE, None, None, last_resort=True)
    assert limits == [5000, 5000, 5000]
    limits.clear()
    with pytest.raises(SteadyStateError):
        B.solve_bvp_steady(p, LOOSE, None, None)
    assert limits == [10_000] * 8 + [50_000]


@pytest.mark.filterwarnings("ignore::granpde.PhysicalRangeWarning")
def test_a_failed_refinement_in_the_last_resort_is_the_end(runs):
    """From a first guess (the looser answer) the last resort does not fall
    back to its direct solve or a continuation, which would repeat the path
    that found it: one run from the guess and its one re-mesh."""
    p = case_params(NO_PROGRESS)
    with B.budgeted(B.FallbackBudget(runs=40, seconds=math.inf)):
        guess = B.solve_bvp_steady(p, LOOSE, None, None, last_resort=True)
    runs.clear()
    tight = SteadySettings(method="bvp", tol=1e-13, max_nodes=2000)
    with pytest.raises(SteadyStateError):
        B.solve_bvp_steady(p, tight, None, guess, last_resort=True)
    assert 1 <= len(runs) <= 2
