"""Tests of the relaxation: discretisation, solvers, convergence, storage."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
import xarray as xr
from pde.trackers.base import TrackerBase

import granpde
from granpde import Params, RelaxationError, RelaxSettings, compare, relax
from granpde.io.netcdf import FILE_ATTRS
from granpde.relaxation import banded, discretization
from granpde.relaxation.grid import make_grid, make_state, state_to_z
from granpde.relaxation.pde import GranularFlowPDE
from granpde.studies.cases import CASES, EXTREME_CASES

FIG5 = CASES["fig5"]  # 2 M1 + M2 = 100
FIG6 = CASES["fig6"]


def random_state(n, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.0, 0.1, 2 * n - 1)
    z[0::2] = rng.uniform(0.2, 0.7, n)
    return z


# -- discretisation kernels ------------------------------------------------------


@pytest.mark.parametrize("p", [Params(), FIG5, Params(k=0, B32=0, Br=0, M1=0, M2=0)])
def test_analytic_jacobian_matches_finite_differences(p):
    n = 12
    z = random_state(n)
    coef = discretization.coefficients(p, 0.7)
    m = z.size
    f = np.empty(m)
    R = np.empty((2, n - 1))
    discretization.evaluate(z, coef, f, R)
    width = 2 * banded.KL + banded.KU + 1
    fd, exact = np.zeros((m, width)), np.zeros((m, width))
    discretization.jacobian_banded(z, f, coef, fd, np.empty(m), np.empty(m), R)
    discretization.jacobian_analytic(z, coef, exact, np.empty((4, n)))
    assert np.max(np.abs(fd - exact)) < 1e-5 * np.max(np.abs(exact))


def test_rate_conserves_phi_and_matches_numpy_path():
    p = Params()
    grid = make_grid(32)
    state = make_state(grid, p)
    z = random_state(32, seed=5)
    state.data[0] = z[0::2]
    state.data[1, 1:] = z[1::2]
    eq = GranularFlowPDE(p)
    rate = eq.evolution_rate(state)
    assert abs(rate.data[0].sum()) < 1e-10 * np.abs(rate.data[0]).sum()
    assert rate.data[1, 0] == 0.0  # bottom-plate velocity stays 0
    jit_rate = eq.make_evolution_rate(state, None)(state.data, 0.0)
    np.testing.assert_allclose(jit_rate, rate.data, rtol=1e-13, atol=1e-13)
    f = np.empty(z.size)
    discretization.evaluate(state_to_z(state.data), eq.coef, f, np.empty((2, 31)))
    np.testing.assert_allclose(f[0::2], rate.data[0])


def test_steady_solution_is_a_fixed_point_of_the_rate():
    """The converged relaxation must make both discrete balances vanish."""
    ds = relax(n=64, keep_trajectory=False)
    assert ds.attrs["final_residual"] < 1e-8
    # independent check of the x-balance with numpy and the model functions
    p = Params()
    dy = 2 / 64
    w = np.diff(ds.U.isel(t=-1).values) / dy
    phi = ds.phi.isel(t=-1).values
    tau = granpde.core.model.tau(w, phi, p.B31, p.B32, p.k)
    phi_f = 0.5 * (phi[1:] + phi[:-1])
    rx = np.diff(tau) / dy + phi_f * p.g_x
    assert np.max(np.abs(rx)) < 1e-8 * p.G * phi.max()


# -- convergence on the required cases -------------------------------------------


@pytest.mark.parametrize("method", ["ros2", "ptc"])
@pytest.mark.parametrize("name", list(CASES))
def test_relaxation_converges_and_conserves_mean(name, method):
    p = CASES[name]
    ds = relax(p, n=128, method=method)
    assert ds.attrs["converged"] == 1
    assert ds.attrs["final_residual"] < 1e-8
    # mean phi = N in every frame, to round-off
    mean = ds.phi.mean("y").values
    assert np.max(np.abs(mean - p.N)) <= 1e-12 * p.N
    assert np.all(ds.phi.values > 0)
    if p.alpha_deg == 0:
        assert np.max(np.abs(ds.U.values)) < 1e-12
    c = compare(ds)
    # second-order scheme at n = 128: errors ~ 5e-5 on the base case (G = 10 ~ 6e-4)
    assert float(c.diff_max_phi) < 3e-3
    if p.alpha_deg > 0:
        assert float(c.diff_max_rel_U) < 3e-3


def test_order_of_accuracy_against_steady_solver():
    grids = (32, 64, 128, 256, 512)
    errs = {}
    for n in grids:
        c = compare(relax(n=n, keep_trajectory=False))
        errs[n] = (float(c.diff_max_rel_U), float(c.diff_max_phi))
    for q in range(2):
        e = np.array([errs[n][q] for n in grids])
        # orders fitted by least squares, not taken from two levels: over all
        # five levels (measured 2.006 for U, 2.095 for phi, whose compaction
        # layer gives a pre-asymptotic bump of 2.2 on coarse grids) and over
        # n >= 128 (measured 2.001 and 2.005). The errors (>= 3e-6) are far
        # above the relaxation's stopping noise (tol 1e-8), so the margins
        # hold wherever the steady state is reached
        whole = -np.polyfit(np.log(grids), np.log(e), 1)[0]
        fine = -np.polyfit(np.log(grids[2:]), np.log(e[2:]), 1)[0]
        assert 1.9 < whole < 2.2, (q, e, whole)
        assert abs(fine - 2.0) < 0.05, (q, e, fine)


def test_symmetry_at_alpha_90():
    ds = relax(EXTREME_CASES["alpha90-c100"], n=64, keep_trajectory=False)
    U = ds.U.isel(t=-1).values
    phi = ds.phi.isel(t=-1).values
    np.testing.assert_allclose(U, U[::-1], atol=1e-10)
    np.testing.assert_allclose(phi, phi[::-1], atol=1e-10)


# -- trajectories, frames, initial state -----------------------------------------


def test_frames_are_geometric_capped_and_end_steady():
    ds = relax(n=64, frames_per_decade=5, t_first=0.1, max_frames=12)
    t = ds.t.values
    assert t[0] == 0.0 and ds.sizes["t"] <= 12
    ratios = t[2:-1] / t[1:-2]
    np.testing.assert_allclose(ratios, 10 ** (1 / 5), rtol=1e-9)
    assert ds.residual.values[-1] < 1e-8
    assert ds.residual.values[0] > 1e-3  # the uniform start is far from steady


def test_keep_trajectory_false_keeps_only_the_final_frame():
    ds = relax(n=64, keep_trajectory=False)
    assert ds.sizes["t"] == 1 and ds.residual.values[0] < 1e-8


def test_restart_from_steady_state_is_immediate():
    first = relax(FIG5, n=64, keep_trajectory=False)
    again = relax(FIG5, n=64, initial=first)
    assert again.attrs["steps"] <= 1
    np.testing.assert_allclose(again.phi.isel(t=-1), first.phi.isel(t=-1), atol=1e-9)


def test_restart_from_steady_solver_profile_on_other_grid():
    steady = granpde.solve_steady(FIG6)
    ds = relax(FIG6, n=64, initial=steady)
    cold = relax(FIG6, n=64)
    # the steady profile is off the discrete steady state only by the O(dy^2)
    # discretisation error: observed initial residual 0.025 against 0.98 from
    # the uniform start (interpolated linearly from the steady nodes, 0.136
    # after the feature meshes), and 71 steps against 441
    assert ds.residual.values[0] < 0.1 * cold.residual.values[0]
    assert ds.attrs["steps"] < cold.attrs["steps"] / 3
    assert abs(float(ds.phi.isel(t=0).mean()) - FIG6.N) < 1e-14


def test_derived_fields_and_attributes():
    ds = relax(n=32)
    for name in ("dU_dy", "viscosity", "tau", "Tyy", "N1", "N2", "h"):
        assert ds[name].dims == ("y",)
        assert ds[name].attrs["units"] == "1" and ds[name].attrs["long_name"]
    assert ds.U.dims == ("t", "y_face") and ds.phi.dims == ("t", "y")
    assert ds.y_face.values[0] == -1.0 and ds.y_face.values[-1] == 1.0
    for name in Params.names():
        assert name in ds.attrs
    for key in ("n", "solver", "tol", "final_residual", "status", "steps"):
        assert key in ds.attrs


# -- failures ----------------------------------------------------------------------


def test_unstable_setup_raises_and_stores_no_nan(tmp_path):
    """Explicit Euler with a step far beyond its stability limit must blow up loudly.

    The numpy backend: the guard is the point, and numba would compile py-pde's
    rate first (10 s).
    """
    out = tmp_path / "unstable.nc"
    with pytest.raises(RelaxationError) as info:
        relax(
            n=128,
            method="py-pde:euler",
            dt=0.01,
            solver_options={"adaptive": False, "backend": "numpy"},
            out=out,
            check_every=0.01,
        )
    err = info.value
    assert err.reason == "blow-up" and err.quantity in ("phi", "U")
    assert err.y is not None and -1 <= err.y <= 1 and err.t > 0
    assert "t=" in str(err) and "y=" in str(err)
    with xr.open_dataset(out) as ds:
        assert ds.attrs["converged"] == 0
        assert "blow-up" in ds.attrs["failure"]
        assert bool(np.isfinite(ds.phi).all()) and bool(np.isfinite(ds.U).all())
        assert ds.sizes["t"] >= 1
    assert err.partial is not None and err.partial.attrs["converged"] == 0


def test_no_steady_state_is_an_error_not_a_result():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", granpde.ParameterWarning)
        p = Params(M2=-56, alpha_deg=80)  # 2 M1 + M2 = -50: outside the model
    with pytest.raises(RelaxationError, match="residual stall"):
        relax(p, n=64, t_max=100.0)


def test_bad_arguments():
    with pytest.raises(ValueError, match="n="):
        relax(n=2)
    with pytest.raises(ValueError, match="method"):
        relax(method="magic")
    with pytest.raises(ValueError, match="t_max"):
        relax(t_max=-1)
    with pytest.raises(ValueError, match="mobility"):
        relax(mobility=0)
    with pytest.raises(TypeError, match="Params"):
        relax({"N": 0.4})


# -- NetCDF ------------------------------------------------------------------------


def test_netcdf_round_trip(tmp_path):
    out = tmp_path / "run.nc"
    ds = relax(FIG5, n=64, out=out)
    with xr.open_dataset(out) as back:
        back.load()
        added = {k: back.attrs.pop(k) for k in FILE_ATTRS if k not in ds.attrs}
        assert added["Conventions"] == "CF-1.11"  # file-level CF attributes
        xr.testing.assert_identical(back, ds)
        enc = back.phi.encoding
        assert enc.get("zlib") or enc.get("compression") == "gzip"
        assert back.attrs["converged"] == 1


def test_existing_output_is_not_overwritten(tmp_path):
    out = tmp_path / "run.nc"
    out.write_bytes(b"precious")
    with pytest.raises(FileExistsError):
        relax(n=32, out=out)
    assert out.read_bytes() == b"precious"
    relax(n=32, out=out, overwrite=True)
    with xr.open_dataset(out) as ds:
        assert ds.attrs["converged"] == 1


#: a relaxation in its own process that stops dead at ``t_hold``: a tracker
#: (the test's hook, through ``relax(trackers=...)``) announces the hold in a
#: file and then blocks, so a kill provably comes in the middle of the run
HELD_RUN = """
import sys, time
from pathlib import Path
from pde.trackers.base import TrackerBase
from pde.trackers.interrupts import FixedInterrupts
import granpde

out, sentinel, t_hold = Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3])

class Hold(TrackerBase):
    def handle(self, state, t):
        sentinel.write_text(repr(t))
        while True:
            time.sleep(1)

granpde.relax(n=64, frames_per_decade=10, t_first=0.01, flush_interval=0, out=out,
              progress=False, trackers=[Hold(FixedInterrupts([t_hold]))])
"""


def test_killed_run_leaves_readable_file(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    out, sentinel = run_dir / "killed.nc", tmp_path / "held"
    # frames at t = 0 and 0.01 * 10**(i/10); hold between frames i = 5 and 6
    t_hold = 0.01 * 10**0.55
    # a process: a real SIGKILL in the middle of a run
    proc = subprocess.Popen(
        [sys.executable, "-c", HELD_RUN, str(out), str(sentinel), repr(t_hold)]
    )
    try:
        deadline = time.monotonic() + 120  # a guard against a hang, not a race
        while not sentinel.exists():
            if proc.poll() is not None:
                pytest.fail(f"the run ended (code {proc.returncode}) before its hold")
            if time.monotonic() > deadline:
                pytest.fail("the run did not reach its hold within 120 s")
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert float(sentinel.read_text()) == pytest.approx(t_hold)
    with xr.open_dataset(out) as ds:
        # flush_interval=0: every frame stored before the hold is in the file
        expected = np.concatenate([[0.0], 0.01 * 10 ** (np.arange(6) / 10)])
        np.testing.assert_allclose(ds.t.values, expected, rtol=1e-12)
        assert ds.residual.values[-1] > 1e-8  # killed long before steady state
        assert bool(np.isfinite(ds.phi).all())
        assert np.max(np.abs(ds.phi.mean("y").values - 0.4)) < 1e-12
    # the kill came between two flushes: no temporary file is left behind
    assert os.listdir(run_dir) == ["killed.nc"]


def test_trajectory_is_time_accurate_to_rtol():
    """Frames agree with a much tighter run at equal times to within ``rtol``,
    and the error falls in proportion to ``rtol``: the error control works."""
    tight = relax(n=64, rtol=1e-6, max_frames=30)
    errors = {}
    for rtol in (1e-3, 1e-4):
        ds = relax(n=64, rtol=rtol, max_frames=30)
        k = min(ds.sizes["t"], tight.sizes["t"]) - 1  # drop the (different) last frame
        assert k >= 20
        np.testing.assert_allclose(ds.t.values[:k], tight.t.values[:k])
        early = slice(1, k)  # frames of the transient, where the state still changes
        dphi = np.abs(ds.phi.values[early] - tight.phi.values[early]).max()
        dU = np.abs(ds.U.values[early] - tight.U.values[early]).max()
        errors[rtol] = (dphi, dU / np.abs(tight.U.values).max())
    # observed: 0.4 - 0.5 rtol in phi and in U / max(U) (phi changes by 0.3)
    for rtol, err in errors.items():
        assert max(err) < rtol, (rtol, err)
    # observed ratio 8.2 (phi) and 8.4 (U); 1 would mean no error control
    ratio = np.array(errors[1e-3]) / np.array(errors[1e-4])
    assert np.all((ratio > 4) & (ratio < 25)), ratio


def test_progress_bar_shows_time_and_residual(capsys):
    relax(n=32, progress=True, keep_trajectory=False)
    err = capsys.readouterr().err
    assert "relax" in err and "residual" in err and "t=" in err


def test_final_state_is_the_last_frame_of_relax():
    # the same run without the Dataset: the state bitwise, and the same
    # failure (with its frames) where relax fails
    from granpde.relaxation.grid import interleave
    from granpde.relaxation.run import final_state

    s = granpde.RelaxSettings(n=32, method="ptc", keep_trajectory=False)
    ds = relax(FIG5, s, progress=False)
    z = final_state(FIG5, s)
    np.testing.assert_array_equal(
        z, interleave(ds["phi"].values[-1], ds["U"].values[-1])
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", granpde.ParameterWarning)
        p = Params(M2=-56, alpha_deg=80)  # no steady state
    stall = s.replace(t_max=100.0)
    with pytest.raises(RelaxationError, match="residual stall") as info:
        final_state(p, stall)
    assert info.value.partial is not None and info.value.partial.attrs["converged"] == 0


# --- moved from test_input_edges.py ---
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_pypde_implicit_step_failure_is_a_relaxation_error():
    # py-pde's ConvergenceError (implicit, crank-nicolson) used to exit 70;
    # the numpy backend spares the test numba's compilation (10 s)
    with pytest.raises(granpde.RelaxationError, match="implicit step") as info:
        granpde.relax(
            n=16,
            method="py-pde:implicit",
            keep_trajectory=False,
            solver_options={"backend": "numpy"},
        )
    assert info.value.reason == "residual stall"
    assert info.value.partial.attrs["status"] == "residual stall"
    # and what to change: dt, the iterations or another method
    text = str(info.value)
    for hint in ("smaller dt", "dt (here 0.001)", "maxiter", "'ros2' or 'ptc'"):
        assert hint in text, hint


# --- moved from test_faults.py ---
class _CtrlCAfter(TrackerBase):
    """Raises KeyboardInterrupt (as Ctrl-C does) at its ``frames``-th call."""

    def __init__(self, frames: int):
        super().__init__(interrupts=0.001)
        self.frames, self.calls = frames, 0

    def handle(self, state, t: float) -> None:
        self.calls += 1
        if self.calls >= self.frames:
            raise KeyboardInterrupt


def test_ctrl_c_in_python_raises_relaxation_interrupted_with_partial(tmp_path):
    out = tmp_path / "int.nc"
    with pytest.raises(granpde.RelaxationInterrupted) as info:
        granpde.relax(
            n=64, out=out, progress=False, flush_interval=0, trackers=[_CtrlCAfter(3)]
        )
    err = info.value
    assert isinstance(err, KeyboardInterrupt)
    assert 0 < err.t < RelaxSettings().t_max
    assert err.partial.attrs["status"] == "interrupted"
    assert err.partial.attrs["converged"] == 0
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "interrupted"
        assert ds.sizes["t"] == err.partial.sizes["t"]


class _SigintAfter(_CtrlCAfter):
    """Sends this process a real SIGINT at its ``frames``-th call."""

    def handle(self, state, t: float) -> None:
        self.calls += 1
        if self.calls == self.frames:
            os.kill(os.getpid(), signal.SIGINT)


def test_ctrl_c_signal_stops_relax_at_next_chunk(tmp_path):
    """A real SIGINT (deferred to the stepper's next chunk boundary, where no
    compiler callback can swallow it) stops the run like a KeyboardInterrupt."""
    tracker, before = _SigintAfter(3), signal.getsignal(signal.SIGINT)
    with pytest.raises(granpde.RelaxationInterrupted) as info:
        granpde.relax(n=64, progress=False, trackers=[tracker])
    assert info.value.partial.attrs["status"] == "interrupted"
    assert tracker.calls <= 4  # stopped at once, not at the steady state
    assert signal.getsignal(signal.SIGINT) is before  # the handler is restored


def test_relax_empty_initial_clear_error():
    with pytest.raises(ValueError, match="initial"):
        granpde.relax(n=16, initial=(np.array([]), np.array([])), progress=False)
