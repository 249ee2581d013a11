"""granpde.analysis.branch.fast: the fast part of a branch (local
parametrisation by the parameter, the steady solver's own Newton), its
steps and last point, and its hand-over to pseudo-arclength continuation
before a fold.
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest
from helpers.branch import CircleInG

import granpde
from granpde.analysis.branch import (
    BranchError,
    branch,
)
from granpde.analysis.continuation import END_FRACTION
from granpde.core.errors import NumericalError
from granpde.steady.solve import SteadyInterpolant


class CircleNear(CircleInG):
    """The circle of ``CircleInG`` with a ``solve_near``: Newton at fixed G
    from the caller's guess, as ``CollocationSteady.solve_near`` does."""

    problem = None  # one "mesh" for every point
    estimate = math.nan

    def __init__(self):
        super().__init__()
        self.near = []
        self.guesses = []  # (G, the predictor's z) of every call

    def solve_near(self, params, z_guess):
        self.near.append(params.G)
        self.guesses.append((params.G, float(z_guess[0])))
        z = float(z_guess[0])
        for _ in range(30):
            f = z * z + (params.G - 3) ** 2 - 1
            if abs(f) < 1e-14:
                return np.array([z])
            if z == 0.0:
                break
            z -= f / (2 * z)
        msg = f"no point near z={z_guess[0]:g} at G={params.G:g}"
        raise NumericalError(msg)


def test_fast_part_hands_over_before_the_fold_and_the_fold_is_traced():
    prob = CircleNear()
    ds = branch(granpde.Params(G=2.5), "G", 5.0, method=prob, stability_n=None)
    G = ds["G"].values
    z = ds["U"].sel(y=0.0).values
    # the fast part ran (and stayed below the fold), the fold was traced
    assert len(prob.near) >= 3 and max(prob.near) < 4.0
    assert ds.attrs["fold_count"] == 1
    assert ds.attrs["fold_values"] == pytest.approx([4.0], abs=1e-8)
    np.testing.assert_allclose(z**2 + (G - 3) ** 2, 1.0, atol=1e-10)
    assert z[0] < 0 < z[-1] and G[-1] == pytest.approx(2.5, abs=1e-12)
    assert np.all(np.diff(ds["arclength"].values) > 0)
    # the arclength is the angle swept on the unit circle (z is one number,
    # so the weighted norm is the Euclidean one): from -120 degrees (G = 2.5,
    # lower half) round G = 4 to +120 degrees; the fast part's arcs use the
    # turn between secants, exact for equal steps, 3e-5 off here
    assert ds["arclength"].values[-1] == pytest.approx(4 * math.pi / 3, rel=1e-4)


def _predictor_errors(h, monkeypatch):
    """Distances of the fast part's predictors from the circle (lower half)
    at the parameter value each is held at, with every step h."""
    # the module of the fast part, which reads it (granpde.branch, the
    # attribute, is the function)
    module = importlib.import_module("granpde.analysis.branch.fast")
    monkeypatch.setattr(module, "FAST_MAX_STEP", h / 0.2)
    prob = CircleNear()
    branch(granpde.Params(G=2.5), "G", 2.7, method=prob, stability_n=None, step=h)
    return [abs(z + math.sqrt(1 - (G - 3) ** 2)) for G, z in prob.guesses]


def test_fast_predictor_is_third_order(monkeypatch):
    # the first step is along the tangent (error O(h^2); measured 3.97 per
    # halving), the second along the secant (O(h^2)), then along the quadratic
    # through the last three points (at least O(h^3); measured 15.6 per
    # halving here): halving the step divides the errors by 4, 4 and at least
    # 8, on the circle's lower half from G = 2.5
    coarse = _predictor_errors(0.02, monkeypatch)
    fine = _predictor_errors(0.01, monkeypatch)
    assert coarse[0] / fine[0] == pytest.approx(4, rel=0.1)
    assert coarse[1] / fine[1] == pytest.approx(4, rel=0.1)
    assert coarse[2] / fine[2] > 8


def test_a_steep_start_is_taken_by_the_fast_part():
    # at G = 2.2 on the circle's lower half |dz/dG| = 4/3, above 1/sqrt(3):
    # a first predictor at fixed z lies 0.8 chords from the point however
    # short the step (the defect test allows 0.5), so the fast part halved
    # its first step ten times and left the branch to trace (as the dilute
    # corner M2 = 94, alpha = 90, G = 10 in N did); along the tangent it
    # takes the whole branch
    prob = CircleNear()
    ds = branch(granpde.Params(G=2.2), "G", 2.4, method=prob, stability_n=None)
    assert ds["G"].values[-1] == 2.4
    # every point but the start from solve_near, none rejected
    assert len(prob.near) == ds.sizes["point"] - 1
    z = ds["U"].sel(y=0.0).values
    np.testing.assert_allclose(z**2 + (ds["G"].values - 3) ** 2, 1.0, atol=1e-10)


def test_collocation_branch_uses_the_fast_part_and_meets_the_solver():
    # the base case in alpha: no fold, every point from the fast part, each
    # within its error estimate (<= remesh_tol = 3e-9) of an independent solve
    p = granpde.Params()
    ds = branch(p, "alpha_deg", 26.0, stability_n=None)
    assert ds.sizes["point"] >= 3 and ds["alpha_deg"].values[-1] == 26.0
    assert np.all(ds["error_estimate"].values <= 3e-9)
    for i, a in enumerate(ds["alpha_deg"].values):
        ref = granpde.solve_steady(p.replace(alpha_deg=float(a)), y=ds["y"].values)
        assert np.max(np.abs(ds["phi"].values[i] - ref["phi"].values)) < 1e-8
        peak = SteadyInterpolant(ref).peak_U()  # the root of U', like the branch
        assert ds["peak_U"].values[i] == pytest.approx(peak[0], rel=1e-8)
        assert ds["y_peak_U"].values[i] == pytest.approx(peak[1], abs=1e-6)


def test_fast_part_out_of_points_is_a_failure_with_the_branch_kept():
    # max_points before the stop value: BranchError (exit status 1), as when
    # trace runs out of points, with the points so far in err.partial
    with pytest.raises(BranchError, match="max_points reached") as info:
        branch(granpde.Params(), "alpha_deg", 80.0, stability_n=None, max_points=4)
    part = info.value.partial
    assert part.sizes["point"] == 4 and part.attrs["status"] == "failed"
    assert 20.0 == part["alpha_deg"].values[0] < part["alpha_deg"].values[-1] < 80.0


def test_fast_steps_are_at_most_a_fraction_of_the_range():
    # no fold between G = 2.5 and 2.7: every step of the fast part is at most
    # FAST_MAX_STEP of the range, so there are at least 1 / FAST_MAX_STEP steps
    fraction = importlib.import_module("granpde.analysis.branch.fast").FAST_MAX_STEP
    ds = branch(granpde.Params(G=2.5), "G", 2.7, method=CircleNear(), stability_n=None)
    steps = np.diff(ds["G"].values)
    assert np.all(steps > 0) and ds["G"].values[-1] == 2.7
    assert np.max(steps) <= fraction * 0.2 * (1 + 1e-12)
    assert steps.size >= math.floor(1 / fraction)


def test_a_few_points_allowed_reach_the_end_of_a_fold_free_branch():
    # alpha 20 -> 5 took 22 points before the fast part's largest step went
    # from 1/20 to 1/30 of the range; with 1/30 alone it needs 32, so
    # max_points=25 (and the command's --max_points 25) failed with
    # "max_points reached" (exit status 1) where it had succeeded
    ds = branch(granpde.Params(), "alpha_deg", 5.0, stability_n=None, max_points=25)
    assert ds["alpha_deg"].values[-1] == 5.0
    assert ds.sizes["point"] <= 25
    # and the points keep the solver's accuracy
    assert ds["error_estimate"].max() < 1e-8


@pytest.mark.parametrize(("name", "stop"), [("G", 5.0), ("alpha_deg", 5.0)])
def test_fold_free_branch_has_no_near_duplicate_last_point(name, stop):
    # the fast part stepped to G = 4.99874 and then 5 (a last step of 0.0013
    # after 0.083: ratio 0.015), and alpha 5.15 -> 5 (0.3); trace went to the
    # end at once: the last step is now at least a third of the one before
    ds = branch(granpde.Params(), name, stop, stability_n=None)
    v = ds[name].values
    steps = np.abs(np.diff(v))
    assert v[-1] == stop and ds.attrs["fold_count"] == 0
    assert steps[-1] >= END_FRACTION * steps[-2]
    assert steps[-1] <= (1 + END_FRACTION) * 1.5 * steps[-2]
    assert float(ds["error_estimate"].max()) <= 3e-9  # remesh_tol still held
