"""The spectral-element collocation method (``SteadySettings(method="collocation")``).

Accuracy is checked against the closed form, against ``method="bvp"`` at a tight
tolerance, and against much finer collocation solves of the same case; the
error estimate is checked to bracket the true error.
"""

from __future__ import annotations

import contextlib
import math
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from helpers.steady import LINEAR, case, exact_linear

from granpde import (
    Params,
    PhysicalRangeWarning,
    SteadySettings,
    SteadyStateError,
    compare,
    relax,
    solve_steady,
)
from granpde.cli import main
from granpde.core.errors import SettingsError
from granpde.steady import collocation as C
from granpde.steady.collocation import driver
from granpde.steady.collocation import problem as problem_module
from granpde.steady.result import SteadyInterpolant
from granpde.studies.cases import ISSUE_CASES, STEADY_FIGURES, STEADY_HARD

Y = np.linspace(-1.0, 1.0, 2001)

#: the issue's figure cases and hard corners
FIGURES = dict(STEADY_FIGURES)
HARD = dict(STEADY_HARD)


def error(ds, U_ref, phi_ref) -> float:
    """max(|U - U*| / max|U*|, |phi - phi*|) at the points of ds."""
    umax = float(np.max(np.abs(U_ref)))
    eU = float(np.max(np.abs(ds.U.values - U_ref))) / umax if umax > 0 else 0.0
    return max(eU, float(np.max(np.abs(ds.phi.values - phi_ref))))


_REFERENCES: dict[Params, object] = {}


class _Profiles:
    def __init__(self, U, phi, estimate):
        self.U, self.phi = _Values(U), _Values(phi)
        self.attrs = {"error_estimate": estimate}


class _Values:
    def __init__(self, values):
        self.values = values


def reference(p: Params):
    """U, phi on Y of a collocation solve of p at tol 1e-13, re-solved with
    degree + 8 on its edges (so that it differs from every tested solve)."""
    if p not in _REFERENCES:
        sol = C.solve_z(p, 1e-13)
        fine = C.make_problem(
            p, C.Mesh(sol.problem.mesh.edges, sol.problem.mesh.degree + 8)
        )
        zf = C.newton(fine, sol.problem.transfer(sol.z, fine))
        U, phi = fine.profiles(zf, Y)
        _REFERENCES[p] = _Profiles(U, phi, sol.error_estimate)
    return _REFERENCES[p]


# ----------------------------------------------------------------------------------
# the discretisation
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("p", [2, 5, 12, 24])
def test_reference_element_integrates_polynomials_exactly(p):
    x, integ, _ = C.reference_element(p)
    assert x[0] == -1.0 and x[-1] == 1.0 and np.all(np.diff(x) > 0)
    for n in range(p + 1):
        # integral from -1 to x of t^n
        exact = (x ** (n + 1) - (-1.0) ** (n + 1)) / (n + 1)
        assert np.allclose(integ @ x**n, exact, atol=1e-14)


def test_mesh_weights_integrate_over_the_gap():
    mesh = C.Mesh(np.array([-1.0, -0.3, -0.25, 0.5, 1.0]), 9)
    w = mesh.weights()
    assert w.sum() == pytest.approx(2.0, abs=1e-14)
    assert w @ np.cos(mesh.nodes) == pytest.approx(2 * np.sin(1.0), abs=1e-9)


def test_evaluate_reproduces_polynomials_and_node_values():
    mesh = C.Mesh(np.array([-1.0, -0.2, 0.3, 1.0]), 6)
    f = mesh.nodes**6 - 2 * mesh.nodes**3
    t = np.linspace(-1, 1, 101)
    assert np.allclose(mesh.evaluate(f, t), t**6 - 2 * t**3, atol=1e-13)
    assert np.allclose(mesh.evaluate(f, mesh.nodes), f, rtol=0, atol=1e-14)
    # the sparse interpolation matrix is the same map
    assert np.allclose(mesh.interpolation(t) @ f, mesh.evaluate(f, t), atol=1e-14)


@pytest.mark.parametrize("edges", [[0.0, 1.0], [-1.0, 0.0, 0.0, 1.0], [-1.0, 0.5]])
def test_bad_mesh(edges):
    with pytest.raises(ValueError, match="edges"):
        C.Mesh(np.array(edges), 8)


@pytest.mark.parametrize(
    "p", [Params(), Params(M2=94.0, alpha_deg=80.0), Params(k=0.0)]
)
def test_jacobian_matches_finite_differences(p):
    """The sparse Jacobian of the problem API is the derivative of its residual."""
    sol = C.solve_z(p, 1e-6)
    problem, z = sol.problem, sol.z
    J = problem.jacobian(z)
    assert J.shape == (problem.size, problem.size)
    rng = np.random.default_rng(3)
    dz = rng.standard_normal(z.size) * 1e-7
    fd = (problem.residual(z + dz) - problem.residual(z - dz)) / 2
    # central differences: O(dz^3) with d3(Tyy)/dphi3 ~ S^3 at the corner
    assert np.abs(fd - J @ dz).max() < 1e-7 * np.abs(J @ dz).max()


def test_fast_jacobian_is_the_exact_one_with_a_deprecation_warning():
    """Problem.fast_jacobian (branch's node-local differences until the exact
    Jacobian became the cheaper) is the exact one, with a warning."""
    p = Params(M2=94.0, alpha_deg=80.0)
    sol = C.solve_z(p)
    with pytest.warns(DeprecationWarning, match="Problem.jacobian"):
        fast = sol.problem.fast_jacobian(sol.z, p)
    exact = sol.problem.jacobian(sol.z, p)
    assert fast.format == "csr" and (fast != exact).nnz == 0


def test_newton_step_equals_the_full_linear_solve():
    """The compiled reduced step solves J dz = -F of the full system."""
    p = Params(alpha_deg=45.0)
    sol = C.solve_z(p, 1e-6)
    problem = sol.problem
    z = sol.z.copy()
    z[: problem.M] += 1e-3 * np.sin(np.pi * problem.mesh.nodes)  # off the solution
    z0, dz = problem.newton_step(z)
    # w and phi solve the two stress rows at every node
    M = problem.M
    assert np.abs(problem.residual(z0)[: 2 * M]).max() < 1e-13
    full = spla.spsolve(problem.jacobian(z0).tocsc(), -problem.residual(z0))
    assert np.abs(dz - full).max() < 1e-12 * np.abs(full).max()


@pytest.mark.parametrize("N", [0.12, 0.4])
def test_factorize_solves_like_the_default_order(N):
    """problem.factorize (the natural column order, partial pivoting) against
    SuperLU's default COLAMD order on the dilute corner's Jacobians, plain
    and bordered by a dense row and column (a continuation's corrector)."""
    p = Params(M2=94, alpha_deg=90, G=10, N=N)
    sol = C.solve_z(p, 1e-9)
    J = sol.problem.jacobian(sol.z, p).tocsc()
    rng = np.random.default_rng(0)
    m = J.shape[0]
    A = sp.bmat(
        [
            [J, sp.csc_matrix(rng.random((m, 1)))],
            [sp.csc_matrix(rng.random((1, m))), sp.csc_matrix([[1.0]])],
        ],
        format="csc",
    )
    for matrix in (J, A):
        b = rng.random(matrix.shape[0])
        x = C.factorize(matrix).solve(b)
        ref = spla.splu(matrix).solve(b)
        # residuals measured 1.2e-12 and 1.9e-11 (bordered) at N = 0.12,
        # 8.5e-14 and 9.8e-12 at N = 0.4 (COLAMD's: 7.1e-11, 1.5e-11, 1.5e-13,
        # 3.9e-12); the two solves differ by 9.5e-12 relative at most
        assert np.abs(matrix @ x - b).max() < 1e-10 * np.abs(b).max()
        assert np.abs(x - ref).max() < 1e-8 * np.abs(ref).max()


def test_converged_z_solves_the_collocation_equations():
    sol = C.solve_z(Params(), 1e-10)
    F = sol.problem.residual(sol.z)
    assert np.abs(F).max() < 1e-12


# ----------------------------------------------------------------------------------
# accuracy
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("alpha_deg", [10.0, 45.0, 80.0])
@pytest.mark.parametrize("tol", [1e-7, 1e-10])
def test_matches_closed_form_limit(alpha_deg, tol):
    p = case(alpha_deg=alpha_deg, **LINEAR)
    U, phi = exact_linear(p, Y)
    # the linear limit's phi leaves [0, 1] at steep angles: solve_steady says so
    outside = phi.min() < 0 or phi.max() > 1
    with pytest.warns(PhysicalRangeWarning) if outside else contextlib.nullcontext():
        ds = solve_steady(p, tol=tol, y=Y)
    err = error(ds, U, phi)
    est = ds.attrs["error_estimate"]
    assert est <= tol
    assert err <= 2 * est
    assert est <= max(100 * err, 1e-11)


def test_spectral_decay_under_degree_refinement():
    """On fixed edges fitted to the corner, +4 in degree gains > 10x each time."""
    p = Params()
    sol = C.solve_z(p, 1e-6)
    edges = sol.problem.mesh.edges
    U_ref, phi_ref = reference(p).U.values, reference(p).phi.values
    errs = []
    for degree in (6, 10, 14, 18, 22):
        problem = C.make_problem(p, C.Mesh(edges, degree))
        z = C.newton(problem, sol.problem.transfer(sol.z, problem))
        U, phi = problem.profiles(z, Y)
        umax = np.abs(U_ref).max()
        errs.append(max(np.abs(U - U_ref).max() / umax, np.abs(phi - phi_ref).max()))
    assert errs[-1] < 1e-10, errs
    assert all(b < a / 10 for a, b in zip(errs[:-1], errs[1:], strict=True)), errs


@pytest.mark.parametrize("name", list(FIGURES))
def test_agrees_with_bvp_on_the_figure_cases(name):
    p = FIGURES[name]
    ds = solve_steady(p, y=Y)
    ref = solve_steady(p, method="bvp", tol=1e-10, y=Y)
    assert error(ds, ref.U.values, ref.phi.values) < 1e-9
    assert ds.attrs["error_estimate"] <= ds.attrs["tol"] == 1e-10


BRACKET = {
    "base": Params(),
    "fig5": Params(M2=94.0, alpha_deg=80.0),
    "fig6": Params(B31=0.5, B32=1.0, alpha_deg=80.0),
    "alpha0": Params(alpha_deg=0.0),
    "phi_c0.6": Params(phi_c=0.6),
    "S3000": Params(S=3000.0),
}


@pytest.mark.parametrize("name", list(BRACKET))
@pytest.mark.parametrize("tol", [1e-5, 1e-7, 1e-9])
def test_error_estimate_brackets_the_true_error(name, tol):
    """Never more than 2x below the true error, never above max(100x, 1e-11)."""
    p = BRACKET[name]
    ref = reference(p)
    assert ref.attrs["error_estimate"] < 1e-12
    ds = solve_steady(p, tol=tol, y=Y)
    err = error(ds, ref.U.values, ref.phi.values)
    est = ds.attrs["error_estimate"]
    assert est <= tol
    assert err <= 2 * est, (err, est)
    assert est <= max(100 * err, 1e-11), (err, est)


@pytest.mark.parametrize("name", ["base", "fig5", "alpha90"])
def test_self_convergence_to_1e_12(name):
    p = FIGURES[name]
    ds = solve_steady(p, tol=1e-12, y=Y)
    ref = reference(p)
    assert ds.attrs["error_estimate"] <= 1e-12
    assert error(ds, ref.U.values, ref.phi.values) <= 1e-12


@pytest.mark.parametrize("name", ["base", "fig5", "alpha0", "N0.6", "S3000"])
def test_mean_volume_fraction_is_N_to_1e_12(name):
    p = {**FIGURES, **HARD}[name]
    ds = solve_steady(p)
    assert SteadyInterpolant(ds).mean_phi() == pytest.approx(p.N, rel=1e-12)
    assert ds.U.values[0] == 0.0
    assert abs(ds.U.values[-1]) < 1e-14 * np.abs(ds.U.values).max() + 1e-300


@pytest.mark.parametrize("name", list(HARD))
def test_cold_start_at_the_hard_corners(name):
    p = HARD[name]
    ds = solve_steady(p, y=Y)
    assert ds.attrs["converged"] == 1
    assert ds.attrs["error_estimate"] <= 1e-10
    phi = ds.phi.values
    assert np.all(phi > 0) and np.all(np.isfinite(ds.U.values))
    assert np.all(ds.U.values[1:-1] > 0)
    if name == "G10":  # phi exceeds phi_c in the packed layer
        assert phi.max() > p.phi_c + 0.1


@pytest.mark.parametrize("name", ["G10", "N0.6", "k1000-a80", "Br-1000"])
def test_hard_corners_agree_with_bvp(name):
    p = HARD[name]
    ds = solve_steady(p, y=Y)
    ref = solve_steady(p, method="bvp", tol=1e-9, y=Y)
    assert error(ds, ref.U.values, ref.phi.values) < 1e-8


# ----------------------------------------------------------------------------------
# results, warm starts, interpolant
# ----------------------------------------------------------------------------------
def test_dataset_on_nodes_and_its_interpolant():
    p = Params()
    ds = solve_steady(p)
    assert ds.attrs["solver"].startswith("granpde.steady.collocation")
    assert ds.attrs["method"] == "collocation"
    edges, degree = ds.attrs["element_edges"], ds.attrs["degree"]
    assert ds.sizes["y"] == ds.attrs["nodes"] == (len(edges) - 1) * degree + 1
    # the interpolant of the node Dataset is the solver's own polynomial
    on_points = solve_steady(p, y=Y)
    spline = SteadyInterpolant(ds)
    assert np.abs(spline.U(Y) - on_points.U.values).max() < 1e-14
    assert np.abs(spline.phi(Y) - on_points.phi.values).max() < 1e-14
    resampled = spline.resample(Y)
    assert "element_edges" not in resampled.attrs
    assert resampled.attrs["error_estimate"] == ds.attrs["error_estimate"]
    ref = solve_steady(p, method="bvp", tol=1e-10)
    peak, y_peak = spline.peak_U()
    peak_ref, y_ref = SteadyInterpolant(ref).peak_U()
    assert peak == pytest.approx(peak_ref, rel=1e-9)
    assert y_peak == pytest.approx(y_ref, abs=1e-6)


def test_warm_start_from_a_neighbour_and_from_bvp():
    p = Params()
    ds = solve_steady(p)
    q = p.replace(N=0.42, S=120.0)
    cold = solve_steady(q, y=Y)
    for start in (ds, solve_steady(p, method="bvp")):
        warm = solve_steady(q, initial=start, y=Y)
        assert error(warm, cold.U.values, cold.phi.values) < 2e-10
        assert warm.attrs["error_estimate"] <= 1e-10
    with pytest.raises(ValueError, match="initial"):
        solve_steady(q, initial=ds.drop_vars("dphi_dy"))


def test_compare_with_the_relaxation_uses_the_collocation_default():
    p = Params(alpha_deg=80.0, M2=94.0)
    rx = relax(p, n=128, method="ptc", keep_trajectory=False, progress=False)
    c = compare(rx, solve_steady(p))
    c_bvp = compare(rx, solve_steady(p, method="bvp", tol=1e-10))
    # the relaxation's 2nd-order error dominates; both references agree on it
    assert float(c.diff_max_phi) == pytest.approx(float(c_bvp.diff_max_phi), rel=1e-4)
    assert float(c.diff_max_phi) < 1e-3


# ----------------------------------------------------------------------------------
# settings, failures, the command line
# ----------------------------------------------------------------------------------
def test_settings_method_and_tol_defaults():
    s = SteadySettings()
    assert s.method == "collocation" and s.tol == 1e-10
    assert s.replace(method="bvp").tol == 1e-7
    assert SteadySettings(tol=1e-8).replace(method="bvp").tol == 1e-8
    assert SteadySettings(method="bvp").replace(method="collocation").tol == 1e-10
    with pytest.raises(
        SettingsError, match="method='spectral'.*'collocation' or 'bvp'"
    ):
        SteadySettings(method="spectral")


def test_node_limit_is_status_1():
    with pytest.raises(SteadyStateError) as err:
        solve_steady(Params(), max_nodes=100)
    assert err.value.status == 1
    assert "max_nodes=100" in err.value.reason


def test_no_solution_without_continuation_is_a_steady_state_error(monkeypatch):
    """A failing Newton iteration becomes a SteadyStateError, never a result."""
    # the cold starts (both first guesses) get one iteration: not enough
    monkeypatch.setattr(driver, "_COLD_ITERATIONS", 1)
    with pytest.raises(SteadyStateError) as err:
        solve_steady(Params(G=10.0), continuation=False)
    assert err.value.status == 3
    assert "Newton" in err.value.reason


def test_cli_steady_methods(tmp_path, capsys):
    import xarray as xr

    for method in ("collocation", "bvp"):
        out = tmp_path / f"{method}.nc"
        assert (
            main(["steady", "--method", method, "--tol", "1e-8", "--out", str(out)])
            == 0
        )
        with xr.open_dataset(out) as ds:
            assert ds.attrs["method"] == method
            assert ds.attrs["tol"] == 1e-8
            if method == "collocation":
                assert ds.attrs["error_estimate"] <= 1e-8
                spline = SteadyInterpolant(ds)
                assert spline.mean_phi() == pytest.approx(0.4, rel=1e-12)
    assert main(["steady", "--method", "chebfun"]) == 2
    assert "method='chebfun'" in capsys.readouterr().err


# ----------------------------------------------------------------------------------
# issue 15, remaining targets: fewer levels, G = 10 without continuation
# ----------------------------------------------------------------------------------
def test_g10_cold_start_without_continuation():
    """The sedimented first guess reaches G = 10 directly (the uniform guess
    fails there and needed 3 continuation steps)."""
    ds = solve_steady(Params(G=10.0), continuation=False)
    assert ds.attrs["continuation_steps"] == 0
    assert ds.attrs["error_estimate"] <= 1e-10


@pytest.mark.slow
def test_g10_cold_start_agrees_with_bvp():
    """... and to the solution of method="bvp" at tol 1e-10."""
    p = Params(G=10.0)
    ds = solve_steady(p, continuation=False, y=Y)
    ref = solve_steady(p, method="bvp", tol=1e-10, y=Y)
    err = max(
        float(np.max(np.abs(ds.U - ref.U)) / np.max(np.abs(ref.U))),
        float(np.max(np.abs(ds.phi - ref.phi))),
    )
    assert err <= 1e-9
    assert ds.attrs["error_estimate"] <= 1e-10


def test_first_guess_shapes_keep_the_mass():
    """Both first guesses have R(-1) = 2N and R(1) = 0; a bad shape is named."""
    p = Params()
    problem = C.make_problem(p, C.Mesh(np.linspace(-1, 1, 5), 8))
    for shape in ("uniform", "sedimented"):
        R = problem.split(C.first_guess(problem, p, shape))[0]
        assert R[0] == pytest.approx(2 * p.N) and R[-1] == 0.0
    with pytest.raises(ValueError, match="shape='flat'"):
        C.first_guess(problem, p, "flat")


@pytest.mark.parametrize("name", ["base", "fig6", "alpha0"])
def test_cold_feature_located_between_nodes(name):
    """The phi corner found on the cold mesh is where an element edge of the
    final mesh goes, and one fitted mesh suffices (3 levels: cold, fitted,
    estimate; with the nodal maximum of the cold mesh alone these cases
    needed a re-fit or a higher degree: 4)."""
    p = FIGURES[name]
    sol = C.solve_z(p, 1e-10)
    assert sol.levels == 3
    # the corner: the largest |phi''| of the converged profile
    y = np.linspace(-1.0, 1.0, 40001)
    phi = sol.problem.profiles(sol.z, y)[1]
    d2 = np.gradient(np.gradient(phi, y), y)
    corner = y[np.argmax(np.abs(d2))]
    # within the corner's width: the smallest elements, either side of it
    edges = sol.problem.mesh.edges
    assert np.min(np.abs(edges - corner)) < np.min(np.diff(edges))


def test_slowly_decaying_element_is_split_not_raised():
    """An element with a corner inside decays algebraically: the predicted
    degree exceeds the maximum (24, docs/steady.md), so it is split at once
    (G = 10: no element above degree 24 and fewer levels than raising
    16 -> 28 first)."""
    p = Params(G=10.0)
    sol = C.solve_z(p, 1e-10)
    assert sol.problem.mesh.degree <= 24
    assert sol.levels <= 9
    assert sol.error_estimate <= 1e-10


def test_element_differences_cover_shared_edges():
    """Per-element differences include the points on both edges: a jump at
    an inner edge shows in both neighbouring elements."""
    p = Params()
    sol = C.solve_z(p, 1e-8)
    a, za = sol.problem, sol.z
    b = C.make_problem(p, C.Mesh(a.mesh.edges, a.mesh.degree + 4))
    zb = C.newton(b, a.transfer(za, b), p)
    d = C.element_differences(a, za, b, zb)
    assert d.shape == (a.mesh.elements,)
    assert np.max(d) == pytest.approx(C.difference(a, za, b, zb), rel=1e-12)


def test_differences_at_zero_velocity_follow_the_one_convention():
    """alpha = 0: U = 0 exactly on both meshes, so the velocity part of
    difference and element_differences is 0 (granpde.core.norms: 0 where U
    equals U* = 0, infinity otherwise), and the phi part remains."""
    p = Params(alpha_deg=0.0)
    sol = C.solve_z(p, 1e-8)
    a, za = sol.problem, sol.z
    assert np.max(np.abs(a.velocity(za))) == 0.0
    b = C.make_problem(p, C.Mesh(a.mesh.edges, a.mesh.degree + 4))
    zb = C.newton(b, a.transfer(za, b), p)
    d = C.element_differences(a, za, b, zb)
    assert np.all(np.isfinite(d))
    assert np.max(d) == pytest.approx(C.difference(a, za, b, zb), rel=1e-12)
    # a velocity against U* = 0 is an unbounded relative error
    zu = zb.copy()
    zu[b.M : 2 * b.M] = 1e-3
    assert C.difference(b, zu, b, zb) == math.inf


def test_collocation_error_is_a_numerical_error_with_its_nodes():
    from granpde.core.errors import CollocationError, NumericalError

    err = C.CollocationError("Newton did not converge", 3, 181, 2)
    assert C.CollocationError is CollocationError
    assert isinstance(err, NumericalError)
    assert (err.status, err.nodes, err.continuation_steps) == (3, 181, 2)
    assert C.CollocationError("inside one Newton solve", 4).nodes is None


# ----------------------------------------------------------------------------------
# issue 27: weak compaction pressure with strong gravity, no raw kernel errors
# ----------------------------------------------------------------------------------
#: the issue's reproducers: phi falls to about 1e-15 (Bp = -0.2) and 1e-18
#: (Bp = -0.1, N = 0.5) at the top; both were a SteadyStateError (after about
#: 20 s in the bvp fallback) while method="bvp" converges
WEAK_PRESSURE = [Params(G=10.0, Bp=-0.2), Params(G=10.0, Bp=-0.1, N=0.5)]


@pytest.mark.parametrize("p", WEAK_PRESSURE, ids=["Bp-0.2", "Bp-0.1_N0.5"])
def test_weak_compaction_pressure_with_strong_gravity(p):
    """Reached by continuation in Bp (linear in 1/Bp) from -1, with the
    elements of the dilute layer split (measured: 0.3-0.4 s each, estimates
    4.5e-11 and 8.6e-11, 541 and 601 nodes, 18 and 27 continuation steps)."""
    ds = solve_steady(p)
    assert ds.attrs["error_estimate"] <= 1e-10
    assert ds.attrs["continuation_steps"] > 0
    # exponentially dilute at the top, packed at the bottom
    assert float(ds.phi[-1]) < 1e-12 < 0.6 < float(ds.phi[0])
    assert SteadyInterpolant(ds).mean_phi() == pytest.approx(p.N, rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("p", WEAK_PRESSURE, ids=["Bp-0.2", "Bp-0.1_N0.5"])
def test_weak_compaction_pressure_agrees_with_bvp(p):
    """... and with method="bvp" at tol 1e-9 (started from it: from scratch
    bvp needs 16 and 67 s, from it 2.4 and 2.9 s; measured differences
    6.4e-11 and 1.1e-10)."""
    ds = solve_steady(p)
    ref = solve_steady(p, method="bvp", tol=1e-9, initial=ds)
    f = SteadyInterpolant(ds)
    y = ref.y.values
    assert error(_at(f, y), ref.U.values, ref.phi.values) <= 1e-8


def _at(f: SteadyInterpolant, y):
    return _Profiles(f.U(y), f.phi(y), None)


def random_weak_pressure(n: int, seed: int = 27) -> list[Params]:
    """n random parameter sets with |Bp| < 0.2 and G up to 10 over the
    documented ranges of the other parameters."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        M1 = rng.uniform(0, 5)
        out.append(
            Params(
                B31=rng.uniform(0.3, 2),
                B32=rng.uniform(0.5, 20),
                k=float(10 ** rng.uniform(-1, 3)),
                M1=M1,
                M2=rng.uniform(-2 * M1, 40),
                Bp=rng.uniform(-0.2, -0.05),
                Br=-float(10 ** rng.uniform(0, 3)),
                phi_c=rng.uniform(0.55, 0.7),
                S=float(10 ** rng.uniform(np.log10(50), np.log10(3000))),
                alpha_deg=rng.uniform(0, 90),
                G=rng.uniform(0.5, 10),
                N=rng.uniform(0.05, 0.6),
            )
        )
    return out


#: the random set where collocation fails, and method="bvp" too (node limit
#: from scratch at tol 1e-9, 224 s); listed in the issue's closing note
_UNSOLVED = {31}
#: random sets where collocation converges but method="bvp" at tol 1e-9
#: (started from the collocation result) exceeds its node limit after
#: 93-326 s each: no second opinion at 1e-8 there (measured 2026-12-22);
#: 56 too (found in this test's first run under pytest, 2026-12-22: bvp
#: ends at the node limit with 119204 nodes after 4 continuation steps;
#: cause not traced)
_BVP_FAILS = {2, 6, 7, 8, 10, 17, 27, 28, 36, 46, 54, 56}


@pytest.mark.slow
def test_random_weak_pressure_sets_converge_and_agree_with_bvp():
    """60 seeded random sets with |Bp| < 0.2, G up to 10: collocation
    converges on 59 (before: 51) and agrees with method="bvp" at tol 1e-9 to
    1e-8 where bvp converges (47 sets compared; measured worst 1.2e-10)."""
    failed, worst = [], 0.0
    for i, p in enumerate(random_weak_pressure(60)):
        if i in _UNSOLVED:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PhysicalRangeWarning)
            try:
                ds = solve_steady(p)
            except SteadyStateError:
                failed.append(i)
                continue
            if i in _BVP_FAILS:
                continue
            ref = solve_steady(p, method="bvp", tol=1e-9, initial=ds)
        f = SteadyInterpolant(ds)
        y = ref.y.values
        worst = max(worst, error(_at(f, y), ref.U.values, ref.phi.values))
    assert failed == []
    assert worst <= 1e-8


def test_a_kernel_division_by_zero_is_a_collocation_error(monkeypatch):
    """numba raises ZeroDivisionError on a singular system inside the
    compiled Newton loop; it escaped through _continued as a raw error
    (the issue's reproducer, k = 517, G = 8.4). Now a CollocationError with
    status 2 and the reason."""

    def singular(*args):
        raise ZeroDivisionError("division by zero")

    problem = C.make_problem(Params(), C.Mesh(np.linspace(-1, 1, 3), 8))
    z = C.first_guess(problem, Params())
    monkeypatch.setattr(problem_module, "_newton_kernel", singular)
    with pytest.raises(C.CollocationError, match="singular Newton system") as err:
        C.newton(problem, z)
    assert err.value.status == 2
    monkeypatch.setattr(
        problem_module, "_reduced_step_checked", C.checked_kernel(singular)
    )
    with pytest.raises(C.CollocationError, match="singular") as err:
        problem.newton_step(z)
    assert err.value.status == 2


#: the issue's reproducer of the raw ZeroDivisionError
ZERO_DIVISION = ISSUE_CASES["zero-division"]


@pytest.mark.slow
def test_zero_division_reproducer_is_a_collocation_error():
    """Without the bvp fallback (which takes minutes to fail there too), the
    reproducer ends in a CollocationError, not a ZeroDivisionError."""
    with pytest.raises(C.CollocationError):
        C.solve_z(ZERO_DIVISION)
