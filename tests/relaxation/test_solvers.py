"""Tests of the pseudo-transient continuation (method="ptc")."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import granpde
from granpde import Params, RelaxSettings, relax
from granpde.core.errors import SettingsError
from granpde.relaxation import discretization, integrators
from granpde.relaxation.grid import make_grid, make_state, state_to_z
from granpde.relaxation.pde import GranularFlowPDE
from granpde.relaxation.solver_base import CompiledSolverBase, SteadyStateReached
from granpde.relaxation.solvers import (
    BandedRosenbrockSolver,
    PseudoTransientSolver,
    continuation_stages,
)
from granpde.relaxation.trackers import TrajectoryTracker
from granpde.settings.pypde import pypde_methods
from granpde.studies.cases import CASES, PTC_TARGETS

#: the cases of the ptc targets and their largest numbers of factorisations
BOUNDS = {name: steps for name, (steps, _) in PTC_TARGETS.items()}
ALL_CASES = {name: CASES[name] for name in PTC_TARGETS}
N_CELLS = 256
TOL = 1e-8


@pytest.fixture(scope="module")
def ptc_runs():
    """One ptc relaxation per case (final state only), cached for the module."""
    return {
        name: relax(p, n=N_CELLS, method="ptc", tol=TOL, keep_trajectory=False)
        for name, p in ALL_CASES.items()
    }


@pytest.mark.parametrize("name", list(ALL_CASES))
def test_ptc_converges_in_few_factorisations_and_conserves_mean(ptc_runs, name):
    ds = ptc_runs[name]
    assert ds.attrs["converged"] == 1
    assert ds.attrs["final_residual"] < TOL
    steps, rejected = ds.attrs["steps"], ds.attrs["rejected_steps"]
    assert steps > 0
    assert rejected >= 0
    assert steps + rejected <= BOUNDS[name]
    # the mean and the positivity of phi at the end of the stiff corners too
    # (every frame of the figure cases: relaxation/test_run.py)
    phi, p = ds.phi.values[-1], ALL_CASES[name]
    assert abs(phi.mean() - p.N) <= 1e-12 * p.N
    assert np.all(phi > 0)


@pytest.mark.parametrize("name", list(ALL_CASES))
def test_ptc_reaches_the_same_discrete_steady_state_as_ros2(ptc_runs, name):
    p = ALL_CASES[name]
    ref = relax(p, n=N_CELLS, method="ros2", tol=TOL, keep_trajectory=False)
    ds = ptc_runs[name]
    np.testing.assert_allclose(ds.phi.values, ref.phi.values, rtol=0, atol=TOL)
    scale = max(float(np.abs(ref.U.values).max()), 1.0)
    np.testing.assert_allclose(ds.U.values, ref.U.values, rtol=0, atol=TOL * scale)


#: the ptc settings of the tests
PTC = RelaxSettings(method="ptc", tol=TOL)


def solve_with_stepper(p: Params, n: int = 64, settings: RelaxSettings = PTC):
    """The ptc solver's own stepper run to the steady state: (solver, state)."""
    solver = PseudoTransientSolver(GranularFlowPDE(p), settings)
    state = make_state(make_grid(n), p)
    stepper = solver.make_stepper(state)
    with pytest.raises(SteadyStateReached):
        stepper(state, 0.0, 1e12)
    return solver, state


def stages_by_hand(p: Params, n: int):
    """Run the continuation stages of ptc one by one, without predictor:
    yields (S, kernel output, state) after each stage."""
    eq = GranularFlowPDE(p)
    solver = PseudoTransientSolver(eq, PTC)
    z = state_to_z(make_state(make_grid(n), p).data)
    for i, S in enumerate(solver.stages):
        coef = eq.coef.copy()
        coef[6] = S
        tol = TOL if i == len(solver.stages) - 1 else solver.stage_tol
        out = integrators.ptc_advance(
            z,
            0.0,
            1e12,
            solver.time_scale(),
            coef,
            tol,
            1e-14,
            1e8,
            10_000,
            True,
            2.0,
            1.5,
            8,
        )
        yield S, out, z


def test_step_counts_are_those_of_the_solver():
    """The Dataset's counts are the solver's: every factorisation of every stage."""
    p = Params(S=300.0)
    total = [0, 0]
    stages = 0
    for _, out, _ in stages_by_hand(p, 64):
        assert out[0] == integrators.STEADY
        total[0] += out[3]
        total[1] += out[4]
        stages += 1
    ds = relax(
        p,
        n=64,
        method="ptc",
        tol=TOL,
        keep_trajectory=False,
        secant=0.0,
    )
    assert [ds.attrs["steps"], ds.attrs["rejected_steps"]] == total
    assert stages > 1  # the continuation did run


def test_secant_predictor_saves_factorisations():
    p = Params(S=3000.0)
    counts = {}
    for secant in (0.0, 0.5):
        ds = relax(
            p,
            n=64,
            method="ptc",
            tol=TOL,
            keep_trajectory=False,
            secant=secant,
        )
        counts[secant] = ds.attrs["steps"] + ds.attrs["rejected_steps"]
    assert counts[0.5] < counts[0.0]


def test_an_unsuccessful_prediction_is_undone():
    """With a leash of one factorisation most predicted stages are undone."""
    p = Params(S=3000.0)
    ref = relax(p, n=64, method="ros2", tol=TOL, keep_trajectory=False)
    solver, state = solve_with_stepper(
        p, settings=PTC.replace(predicted_stage_budget=1)
    )
    assert solver.info["fallback"] == 0
    default = relax(p, n=64, method="ptc", tol=TOL, keep_trajectory=False)
    count = solver.info["steps"] + solver.info["rejected"]
    assert count != default.attrs["steps"] + default.attrs["rejected_steps"]
    np.testing.assert_allclose(state.data[0], ref.phi.values[-1], rtol=0, atol=TOL)
    assert abs(state.data[0].mean() - p.N) <= 1e-12 * p.N


def test_mean_is_conserved_at_every_continuation_stage():
    p = Params(S=3000.0, G=10.0)
    for S, out, z in stages_by_hand(p, 128):
        assert out[0] == integrators.STEADY, f"stage S={S:g}"
        assert abs(z[0::2].mean() - p.N) <= 1e-12 * p.N, f"stage S={S:g}"
        assert np.all(z[0::2] > 0)


def test_newton_steps_keep_the_mean_exactly():
    """dt = 1e8 makes I - dt J nearly singular; the step still conserves phi."""
    p = Params(G=10.0)
    n = 64
    z = state_to_z(make_state(make_grid(n), p).data)
    coef = discretization.coefficients(p)
    relax_ds = relax(p, n=n, method="ptc", keep_trajectory=False)
    z[0::2] = relax_ds.phi.values[-1] * (1 + 1e-3 * np.cos(np.arange(n)))
    z[0::2] *= p.N / z[0::2].mean()
    # at most a few steps, all of them with the largest dt
    out = integrators.ptc_advance(
        z, 0.0, 1e12, 1e8, coef, 1e-10, 1e-14, 1e8, 20, True, 2.0, 1.5, 8
    )
    assert out[0] == integrators.STEADY
    assert out[3] > 0
    assert abs(z[0::2].mean() - p.N) <= 1e-13 * p.N


def test_ptc_with_kept_trajectory_converges_and_keeps_frames():
    p = CASES["fig5"]
    ds = relax(p, n=64, method="ptc", tol=TOL)
    assert ds.attrs["converged"] == 1
    assert ds.sizes["t"] >= 2
    t = ds.t.values
    assert np.all(np.diff(t) > 0)
    mean = ds.phi.mean("y").values
    assert np.max(np.abs(mean - p.N)) <= 1e-12 * p.N


def test_continuation_stages():
    stages = continuation_stages(100.0, 3.0, 3.0)
    assert stages[0] == 3.0
    assert stages[-1] == 100.0
    ratios = np.array(stages[1:]) / np.array(stages[:-1])
    assert np.all(ratios <= 3.0 + 1e-12)
    assert np.all(ratios > 1.0)
    np.testing.assert_allclose(ratios, ratios[0])
    assert continuation_stages(2.0, 3.0, 3.0) == [2.0]
    assert continuation_stages(9.0, 3.0, 3.0) == pytest.approx([3.0, 9.0])
    with pytest.raises(ValueError, match="ratio"):
        continuation_stages(100.0, 3.0, 1.0)


def test_ptc_options_are_checked():
    eq = GranularFlowPDE(Params())
    with pytest.raises(SettingsError, match="stage_tol"):
        RelaxSettings(method="ptc", stage_tol=2.0)
    with pytest.raises(ValueError, match="'ros2'"):
        PseudoTransientSolver(eq, RelaxSettings(method="ros2"))
    solver = PseudoTransientSolver(eq, PTC.replace(continuation_start=200.0))
    assert solver.stages == [100.0]


def test_fallback_to_ros2_when_the_continuation_runs_out_of_budget():
    p = CASES["fig2"]
    n = 64
    ref = relax(p, n=n, method="ros2", tol=TOL, keep_trajectory=False)
    ds = relax(
        p,
        n=n,
        method="ptc",
        tol=TOL,
        keep_trajectory=False,
        ptc_budget=5,
    )
    assert ds.attrs["converged"] == 1
    # the 5 continuation factorisations are counted with those of ROS2
    assert ds.attrs["steps"] + ds.attrs["rejected_steps"] == 5 + (
        ref.attrs["steps"] + ref.attrs["rejected_steps"]
    )
    np.testing.assert_allclose(ds.phi.values, ref.phi.values, rtol=0, atol=TOL)
    assert abs(ds.phi.values[-1].mean() - p.N) <= 1e-12 * p.N


def test_no_fallback_on_the_figure_cases():
    for p in (CASES["fig2"], CASES["S3000"]):
        solver, _ = solve_with_stepper(p)
        assert solver.info["fallback"] == 0
        assert solver.info["steps"] + solver.info["rejected"] <= 150


# --- moved from test_settings_spec.py ---


def test_solvers_and_trackers_have_no_defaults_of_their_own():
    for cls in (CompiledSolverBase, BandedRosenbrockSolver, PseudoTransientSolver):
        params = list(inspect.signature(cls.__init__).parameters)
        assert params == ["self", "pde", "settings"], cls
    tracker = inspect.signature(TrajectoryTracker.__init__).parameters
    for name in ("max_frames", "flush_interval"):
        assert tracker[name].default is inspect.Parameter.empty
    for fn in (granpde.sensitivity, granpde.fit):
        sig = inspect.signature(fn).parameters
        assert sig["n"].default is None and sig["mobility"].default is None
        assert sig["settings"].default is None


def test_solver_takes_every_number_from_its_settings():
    eq = GranularFlowPDE(Params())
    s = RelaxSettings(method="ptc", tol=1e-7, dt_min=1e-12, dt_max=1e6, secant=0.25)
    solver = PseudoTransientSolver(eq, s)
    assert (solver.steady_tol, solver.dt_min, solver.dt_max) == (1e-7, 1e-12, 1e6)
    assert solver.secant == 0.25 and solver.max_steps == s.max_steps
    with pytest.raises(ValueError, match="'ros2'"):
        BandedRosenbrockSolver(eq, s)
    with pytest.raises(TypeError, match="RelaxSettings"):
        BandedRosenbrockSolver(eq, {"rtol": 1e-3})


def test_ptc_fallback_uses_the_settings_tolerances():
    # the fallback to ROS2 used to run with rtol 1e-3, atol 1e-8 and dt 1e-3
    # whatever the settings said
    p = Params()
    common = {"n": 32, "keep_trajectory": False, "rtol": 1e-5, "dt": 1e-4}
    ros2 = granpde.relax(p, method="ros2", progress=False, **common)
    ptc = granpde.relax(p, method="ptc", ptc_budget=3, progress=False, **common)
    assert ptc.attrs["ptc_fallback"] == 1
    used = ptc.attrs["steps"] + ptc.attrs["rejected_steps"]
    assert used == 3 + ros2.attrs["steps"] + ros2.attrs["rejected_steps"]
    assert ptc.attrs["rtol"] == 1e-5


# --- moved from test_solvers.py ---


@pytest.mark.filterwarnings("ignore:`ExplicitSolver` is deprecated")
def test_every_allowed_pypde_method_builds_its_solver():
    from granpde.relaxation.pde import GranularFlowPDE
    from granpde.relaxation.solvers import make_solver

    names = pypde_methods()
    assert {"euler", "explicit", "runge-kutta", "scipy", "implicit"} <= set(names)
    pde = GranularFlowPDE(Params())
    for name in names:
        settings = RelaxSettings(n=16, method=f"py-pde:{name}")
        assert make_solver(pde, settings) is not None
