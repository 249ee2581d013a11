"""Tests of the compiled time integrators: where ROS2 stops (issue 27)."""

from __future__ import annotations

import pytest

from granpde import Params, RelaxSettings, relax
from granpde.relaxation import discretization, integrators
from granpde.relaxation.grid import make_grid, make_state, state_to_z

N_CELLS = 64
TOL = 1e-8

#: how a run is watched: the frame settings that cut ROS2's steps, or none
WATCH = {
    "2 frames per decade": {"frames_per_decade": 2},
    "default frames": {},
    "40 frames per decade": {"frames_per_decade": 40},
    "no trajectory": {"keep_trajectory": False},
}


@pytest.fixture(scope="module")
def crossing() -> float:
    """The time at which the base case's residual first passes ``TOL``.

    Measured independently of the decay cap: every step is at most 0.02, about
    0.02 relaxation times (tau = 0.95), where ROS2's decay per step is within
    0.02 % of the model's and the cap (0.3 / decay rate, about 0.3 tau) does
    not bind; the run stops at most one step, 0.1 % of t, past the crossing.
    """
    ds = relax(n=N_CELLS, method="ros2", keep_trajectory=False, dt_max=0.02)
    return float(ds.attrs["t_final"])


def test_the_reference_crossing_is_converged_in_the_step(crossing):
    # 18.414 with steps <= 0.01 tau and the crossing log-linearly
    # interpolated between frames 1/1000 decade apart; 18.418 at 0.02 tau
    # (measured 2026-12-22); the default run of the old kernel ended at 39.8
    assert crossing == pytest.approx(18.414, rel=2e-3)


@pytest.mark.parametrize("watch", list(WATCH))
def test_ros2_stops_within_10_percent_of_the_crossing_however_watched(crossing, watch):
    ds = relax(n=N_CELLS, method="ros2", progress=False, **WATCH[watch])
    assert ds.attrs["converged"] == 1
    assert ds.attrs["final_residual"] < TOL  # the final state passes the test
    ratio = ds.attrs["t_final"] / crossing
    # measured t_final / crossing: 1.054, 1.058, 1.055, 1.062 in the order
    # of WATCH (ROS2's tail still decays about 6 % slower than the model at
    # the cap's steps); 3.64, 2.16, 1.22, 6.54 without the cap
    assert 1.0 <= ratio <= 1.10, f"t_final {ds.attrs['t_final']:.4g}"


def _kernel_run(decay: float | None):
    """The base case from the uniform state to steady with ``ros2_advance``
    and the default settings: (status, t, steps)."""
    p, s = Params(), RelaxSettings(method="ros2")
    z = state_to_z(make_state(make_grid(N_CELLS), p).data)
    coef = discretization.coefficients(p, s.mobility)
    args = (z, 0.0, 1e12, s.dt, coef, s.rtol, s.atol, s.tol)
    args += (s.dt_min, s.dt_max, s.max_steps)
    out = (
        integrators.ros2_advance(*args)
        if decay is None
        else (integrators.ros2_advance(*args, decay))
    )
    return out[0], out[1], out[3]


def test_the_decay_cap_is_what_stops_ros2_near_the_crossing(crossing):
    status, t, steps = _kernel_run(None)
    assert status == integrators.STEADY
    # measured 19.56 in 426 steps (no frame cuts the steps here)
    assert t / crossing <= 1.10
    off_status, off_t, off_steps = _kernel_run(0.0)
    assert off_status == integrators.STEADY
    # without the cap dt grows 5x a step near steady and the step that passes
    # tol ends far past it: measured 120.4 in 389 steps; the cap costs 37
    assert off_t / crossing > 3.0
    assert steps - off_steps <= 60
