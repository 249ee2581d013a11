"""The collocation solve's settings and its round-off floor (``docs/steady.md``)."""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np
import pytest
import xarray as xr
from helpers.steady import STALLED

from granpde import Params, SteadySettings, solve_steady
from granpde.core.errors import SettingsError, SteadyStateError, ToleranceWarning
from granpde.core.params import C_NORMAL, PhysicalRangeWarning
from granpde.steady import collocation as C
from granpde.steady.collocation import driver
from granpde.steady.result import SteadyInterpolant
from granpde.studies.stress import case_params


def test_solve_z_takes_its_settings_from_steady_settings():
    """tol, max_nodes and continuation come from SteadySettings (a number is
    the tol; keywords override fields); the defaults are SteadySettings'."""
    p = Params()
    a = C.solve_z(p, SteadySettings(tol=1e-6))
    b = C.solve_z(p, 1e-6)
    c = C.solve_z(p, tol=1e-6)
    assert a.problem.M == b.problem.M == c.problem.M
    np.testing.assert_array_equal(a.z, b.z)
    np.testing.assert_array_equal(a.z, c.z)
    assert a.error_estimate <= 1e-6
    # the default is SteadySettings().tol (1e-10), not a number of its own
    assert C.solve_z(p).error_estimate <= SteadySettings().tol
    # a bvp settings object is used with method collocation and its default tol
    d = C.solve_z(p, SteadySettings(method="bvp"))
    assert d.error_estimate <= SteadySettings.TOL["collocation"]
    with pytest.raises(C.CollocationError, match="max_nodes=41") as err:
        C.solve_z(p, max_nodes=41)
    assert err.value.status == 1


@pytest.mark.parametrize("bad", ["1e-6", [1e-6], True])
def test_solve_z_bad_settings_are_named(bad):
    with pytest.raises(TypeError, match="settings must be a granpde.SteadySettings"):
        C.solve_z(Params(), bad)


def test_solve_z_bad_override_is_a_settings_error():
    with pytest.raises(SettingsError, match="tol"):
        C.solve_z(Params(), tol=2.0)


@pytest.mark.slow
def test_round_off_floor_returns_the_best_level_with_a_warning():
    """At the stalled corner the solve returns a physical profile whose
    estimate is its round-off floor, warns that tol was not reached, and
    agrees with method="bvp" at a tight tolerance."""
    p = case_params(STALLED)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicalRangeWarning)
        with pytest.warns(ToleranceWarning, match="tol=1e-10 not reached"):
            ds = solve_steady(p, max_nodes=50_000)
        ref = solve_steady(p, method="bvp", tol=1e-9, max_nodes=50_000, y=ds.y.values)
    est = ds.attrs["error_estimate"]
    assert 1e-10 < est < 1e-7
    assert 0.0 < ds.phi.min() and ds.phi.max() < 1.0
    err = max(
        float(
            np.max(np.abs(ds.U.values - ref.U.values)) / np.max(np.abs(ref.U.values))
        ),
        float(np.max(np.abs(ds.phi.values - ref.phi.values))),
    )
    assert err < 1e-6


def test_bench_reference_differs_from_the_tightest_solve():
    """granpde bench's reference is finer than its tol = 1e-12 point: on
    Fig. 5 that solve ended on the reference's own mesh and read error 0
    (off the log-scale work-precision figure)."""
    from granpde.studies.bench import error_against, reference_solution
    from granpde.studies.cases import CASES

    p = CASES["fig5"]
    ref = reference_solution(p)
    err = max(error_against(solve_steady(p, tol=1e-12), ref))
    assert 0.0 < err < 1e-12


def test_newton_failure_on_a_refined_mesh_is_a_steady_state_error(monkeypatch):
    """A Newton failure after the start (on a mesh of the refinement) is a
    SteadyStateError naming that mesh's nodes (it was an AttributeError:
    the error carried no ``nodes``)."""

    real = C.newton

    def failing(problem, z, params=None, **kw):
        if problem.mesh.degree >= 20:
            raise C.CollocationError("Newton did not converge (test)", 3)
        return real(problem, z, params, **kw)

    monkeypatch.setattr(driver, "newton", failing)
    with pytest.raises(SteadyStateError, match="nodes") as err:
        solve_steady(Params())
    assert err.value.status == 3 and err.value.nodes > 0


#: a stress corner (in `granpde stress --quick`'s sample) where Newton's
#: damped steps cannot reduce a round-off residual: corrections of w stall at
#: 2.5e-6 of max|w| near the velocity peak (k = 1000)
DAMPED_STALL = {
    "S": 3000.0,
    "2M1+M2": 30.0,
    "alpha_deg": 90.0,
    "G": 10.0,
    "N": 0.05,
    "Br": -1000.0,
    "k": 1000.0,
}


def test_damping_stall_at_round_off_is_not_a_failure():
    """The corner converges (a SteadyStateError before: "damping fell below
    1/256, correction 2.3e-6") and agrees with method="bvp"."""
    p = case_params(DAMPED_STALL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ToleranceWarning)
        ds = solve_steady(p, max_nodes=50_000)
    ref = solve_steady(p, method="bvp", tol=1e-8, max_nodes=50_000, y=ds.y.values)
    assert 0.0 < ds.phi.min() and ds.phi.max() < 1.0
    assert ds.attrs["error_estimate"] < 1e-8
    dU = np.max(np.abs(ds.U.values - ref.U.values)) / np.max(np.abs(ref.U.values))
    assert max(float(dU), float(np.max(np.abs(ds.phi.values - ref.phi.values)))) < 1e-8


#: a packed front beside a dilute layer: the damped Newton iteration and the
#: homotopy fail, and Newton from solve_bvp's 1e-4 answer does not converge
PACKED_AND_DILUTE = {
    "S": 1000.0,
    "2M1+M2": 100.0,
    "alpha_deg": 90.0,
    "G": 10.0,
    "N": 0.4,
    "Br": -1000.0,
    "k": 1000.0,
}


@pytest.mark.slow
def test_packed_front_beside_a_dilute_layer_is_reached_from_a_tighter_guess():
    """The relaxation converges there with phi inside [0, 1]; so must the
    collocation, from solve_bvp's 1e-6 answer, with an honest estimate."""
    p = case_params(PACKED_AND_DILUTE)
    y = np.linspace(-1.0, 1.0, 2001)
    # from the first guess of the last resort's smaller stages (issue 28) the
    # solve reaches tol: estimate 8.1e-11 on 6481 nodes (before, from the
    # guess of 10000-node stages, Newton stalled at round-off: 2.6e-10 with
    # the round-off part, a ToleranceWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ToleranceWarning)
        ds = solve_steady(p, y=y)
    ref = solve_steady(p, method="bvp", tol=1e-9, max_nodes=200_000, y=y)
    est = ds.attrs["error_estimate"]
    assert est <= 1e-10
    assert 0.0 < ds.phi.min() and ds.phi.max() < 1.0
    err = max(
        float(
            np.max(np.abs(ds.U.values - ref.U.values)) / np.max(np.abs(ref.U.values))
        ),
        float(np.max(np.abs(ds.phi.values - ref.phi.values))),
    )
    # the reference's own error (tol 1e-9) bounds how well the bracket is seen
    assert err <= max(2 * est, 1e-9)


# ----------------------------------------------------------------------------------
# issue 27 item 3 (and issue 24 item 9): the round-off part of the estimate
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("tol", [1e-15, 1e-16, 1e-20, 5e-324])
def test_tol_below_round_off_warns_with_the_reachable_estimate(tol):
    """A tol that round-off does not allow is a ToleranceWarning with the
    estimate that is reached, within max_nodes. Before: tol = 1e-15 reported
    converged with an estimate of 2e-14 > tol and no warning; 1e-16, 1e-20
    and 5e-324 were a SteadyStateError after refining to 229377 nodes
    (> max_nodes = 200000). Measured now: 2.0e-14 to 3.7e-14 on 273-449
    nodes."""
    with pytest.warns(ToleranceWarning, match="not reached.*stops at") as rec:
        ds = solve_steady(Params(), tol=tol)
    assert ds.attrs["error_estimate"] > tol
    assert ds.attrs["error_estimate"] < 1e-13
    assert f"{ds.attrs['error_estimate']:.1e}" in str(rec[0].message)
    assert ds.attrs["nodes"] <= SteadySettings().max_nodes


def test_cli_tol_below_round_off_warns(capsys):
    from granpde.cli import main

    assert main(["steady", "--tol", "1e-15"]) == 0
    assert "tol=1e-15 not reached" in capsys.readouterr().err


#: the issue's round-off corner: the velocity peak in a layer with phi ~ 2e-10
ROUND_OFF_CORNER = Params(
    S=3000.0, M2=24.0, alpha_deg=90.0, G=10.0, N=0.05, Br=-1000.0, k=1000.0
)


@pytest.mark.slow
def test_node_limit_is_never_exceeded():
    """A split mesh above max_nodes is the node-limit error before it is
    solved (before: the round-off corner at max_nodes = 1500 failed with
    1537 nodes, at 3000 with 3313)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ToleranceWarning)
        for max_nodes in (1500, 3000):
            with pytest.raises(SteadyStateError, match="max_nodes") as err:
                solve_steady(ROUND_OFF_CORNER, max_nodes=max_nodes)
            assert err.value.nodes <= max_nodes


@functools.cache
def _round_off_corner_reference() -> xr.Dataset:
    """method="bvp" at tol 1e-8 started from the tol 1e-11 collocation solve
    on 5001 equally spaced points. Started from a collocation solve on its
    own nodes bvp's answer depends on that mesh: from the tol 1e-11 solve on
    22481 nodes (before issue 28's meshes) it was this reference (6.0e-11
    from the one from 5001 points), from the tol 1e-9 or 1e-10 solves (1057,
    2161 nodes) and from issue 28's tol 1e-11 solve (1937 nodes) it stops
    at 5747-6136 nodes on a profile 8.8e-8 away from this one and from all
    the collocation solves (which agree with each other to 2.3e-9 to 8.6e-9
    and with this reference to 1.5e-9 to 5.6e-9): bvp's tol bounds its
    residual, not its error (measured 2026-12-22; bvp at tol 1e-9 exceeds its
    node limit here, from scratch and from these starts)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ToleranceWarning)
        start = solve_steady(ROUND_OFF_CORNER, tol=1e-11, y=np.linspace(-1, 1, 5001))
    return solve_steady(ROUND_OFF_CORNER, method="bvp", tol=1e-8, initial=start)


@pytest.mark.slow
@pytest.mark.parametrize("tol", [1e-9, 1e-10, 1e-11])
def test_estimate_bounds_the_error_at_the_round_off_corner(tol):
    """The estimate is at least half the error against method="bvp" (one
    reference, see _round_off_corner_reference; collocation solves on
    different meshes scatter by 2e-9 to 7e-9: round-off amplified by the
    conditioning, with the peak's shear stress a difference of O(1) numbers
    and phi ~ 2e-10 there), and within 100x of it. Measured: estimates
    6.0e-9, 4.6e-9, 3.1e-9 against errors 2.9e-9, 4.5e-9, 2.2e-9; before the
    round-off part, 1.2e-9, 5.6e-10, 6.3e-10 against the issue's 3.0e-9,
    4.3e-9, 2.2e-9 (7.7x below); on issue 28's meshes (1649-4017 nodes),
    7.4e-9, 6.6e-9, 1.3e-8 against 5.6e-9, 1.5e-9, 4.5e-9."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ToleranceWarning)
        ds = solve_steady(ROUND_OFF_CORNER, tol=tol)
    ref = _round_off_corner_reference()
    f = SteadyInterpolant(ds)
    y = ref.y.values
    err = max(
        float(np.max(np.abs(f.U(y) - ref.U.values)) / np.max(np.abs(ref.U.values))),
        float(np.max(np.abs(f.phi(y) - ref.phi.values))),
    )
    est = ds.attrs["error_estimate"]
    assert 0.5 * err <= est <= 100 * err


def test_roundoff_estimate_is_negligible_where_newton_converges():
    """On the base case one more Newton correction moves U and phi by about
    1e-16 (measured 1.2e-16): the round-off part does not change the
    catalogue's estimates beyond their fourth digit."""
    sol = C.solve_z(Params())
    assert C.roundoff_estimate(sol.problem, sol.z, Params()) < 1e-14


# ----------------------------------------------------------------------------------
# issue 28: failure that costs no more than success
# ----------------------------------------------------------------------------------
#: the stress corner whose continuation stops at max phi = 5.2: it spent
#: 13.8 s in solve_bvp's last resort to return a profile with max phi = 5.6
UNPHYSICAL_PATH = {
    "S": 3000.0,
    C_NORMAL: 30.0,
    "alpha_deg": 45.0,
    "G": 10.0,
    "N": 0.4,
    "Br": -0.1,
    "k": 1000.0,
}
#: the stress corner whose path stays physical (max phi 0.55) and whose last
#: resort fails on its own after 6-10 s
NO_SOLUTION = {**UNPHYSICAL_PATH, C_NORMAL: 100.0, "alpha_deg": 90.0, "N": 0.05}


def test_phi_leaving_the_unit_interval_on_the_path_stops_before_the_last_resort():
    """The continuation stops with phi outside [0, 1]: a SteadyStateError of
    status 5 (outcome "phi leaves [0, 1]") with the range in its reason, and
    the last resort is not called: with a budget of 1 ns it would have been
    the budget's error (measured: 0.6 s, before 16.4 s)."""
    from granpde.studies.case import classify_steady

    with pytest.raises(SteadyStateError, match="phi leaves \\[0, 1\\] along") as err:
        solve_steady(case_params(UNPHYSICAL_PATH), max_nodes=50_000, fallback_time=1e-9)
    assert err.value.status == 5
    assert classify_steady(err.value) == "phi leaves [0, 1]"
    assert err.value.continuation_steps > 0
    assert "fallback_time" not in err.value.reason
    # the reason's range is outside [0, 1] (measured: max phi 5.2)
    hi = float(err.value.reason.split(" to ")[1].split()[0])
    assert hi > 1.0


def test_the_last_resort_stops_at_its_budget():
    """solve_bvp's first guess ends at SteadySettings.fallback_time: a
    SteadyStateError of status 3 naming the budget (with 1 us it stops at
    its first right-hand side; with the default it fails on its own after
    6-10 s). The clock is cleared after the stop: solve_bvp runs on."""
    p = case_params(NO_SOLUTION)
    with pytest.raises(SteadyStateError, match="fallback_time=1e-06 s") as err:
        solve_steady(p, max_nodes=50_000, fallback_time=1e-6)
    assert err.value.status == 3
    assert err.value.outcome == "no steady solution"
    ds = solve_steady(Params(), method="bvp")
    assert ds.attrs["converged"] == 1


def test_fallback_time_is_validated():
    """fallback_time: positive (inf allowed); with method="bvp" a value other
    than the default is an IgnoredOptionWarning."""
    from granpde import IgnoredOptionWarning

    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(SettingsError, match="fallback_time"):
            SteadySettings(fallback_time=bad)
    assert SteadySettings(fallback_time=float("inf")).fallback_time == float("inf")
    with pytest.warns(IgnoredOptionWarning, match="fallback_time"):
        SteadySettings(method="bvp", fallback_time=5.0)


def test_a_failed_step_clipped_at_the_target_is_not_repeated(monkeypatch):
    """Newton is deterministic: a trial at s = 1 that failed is not tried
    again from the same point with a halved step still clipped at s = 1; the
    step is halved until the trial moves (before: each failure at the target
    was repeated at once)."""
    target = Params(S=1000.0)
    calls = []
    real = C.newton

    def newton(problem, z, params=None, **kwargs):
        calls.append(params.S if params is not None else None)
        # s = 1 (S continued in log: equal to round-off)
        if params is not None and abs(params.S - target.S) < 1e-9 * target.S:
            raise C.CollocationError("stub: no convergence at the target", 3)
        return real(problem, z, params, **kwargs)

    monkeypatch.setattr(driver, "newton", newton)
    with pytest.raises(C.CollocationError):
        C.solve_z(target)
    at = [i for i, S in enumerate(calls) if S is not None and abs(S - 1e3) < 1e-6]
    # after the cold solves at the target (two first guesses), the continuation
    start = next(i for i, S in enumerate(calls) if i not in at)
    at_target = [i for i in at if i > start]
    assert len(at_target) >= 2
    # between two trials at the target there is always a solve elsewhere
    assert all(b - a > 1 for a, b in zip(at_target, at_target[1:], strict=False))


def test_the_continuation_stops_at_its_budget_of_steps():
    """SteadySettings.continuation_steps bounds the continuation: G = 10,
    Bp = -0.2 needs 20 steps; with a budget of 5 the start fails after the
    sixth step was refused (the counter's value), with the cold solve's or
    the continuation's reason."""
    p = Params(G=10.0, Bp=-0.2)
    run = C.AdaptiveSolve(p, continuation_steps=5)
    with pytest.raises(C.CollocationError) as err:
        run.start()
    assert run.stats["continuation"] == 6
    assert err.value.continuation_steps == 6
    full = C.AdaptiveSolve(p)
    full.start()
    assert full.stats["continuation"] == 20


def test_a_failed_newton_reports_its_last_correction():
    """A Newton iteration that stops (here at its one iteration) carries the
    size of its last correction: how far from converging it was."""
    p = Params(G=10.0, Bp=-0.2)
    problem = C.make_problem(p, C.Mesh(np.linspace(-1.0, 1.0, 9), 12))
    with pytest.raises(C.CollocationError) as err:
        C.newton(problem, C.first_guess(problem, p), p, max_iterations=1)
    assert err.value.status == 3
    assert 0.0 < err.value.correction < math.inf


def test_a_stalled_continuation_says_where_it_stopped():
    """AdaptiveSolve.start fails with ``stalled`` set: the parameters of the
    path's last solution (strictly between the easy end and the target),
    its point s and a solution there with phi in [0, 1]."""
    from granpde.core.errors import CollocationError
    from granpde.steady.homotopy import easy_params, interpolate_params

    p = case_params(STALLED)
    run = driver.AdaptiveSolve(p, SteadySettings(max_nodes=50_000))
    with pytest.raises(CollocationError):
        run.start()
    st = run.stalled
    assert st is not None and 0.0 < st.s < 1.0  # measured: 0.875
    easy = easy_params(p, pressure=True)
    assert st.params == interpolate_params(easy, p, st.s)
    phi = st.problem.split(st.z)[2]
    assert 0.0 <= phi.min() and phi.max() <= 1.0
    # the state solves its problem: the residual at Newton's round-off
    # (measured 3.6e-12; a state of the failed trial would be O(1))
    assert np.max(np.abs(st.problem.residual(st.z, st.params))) < 1e-8
