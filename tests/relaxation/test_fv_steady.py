"""The finite-volume steady system (granpde.relaxation.fv_steady): its one Newton and
its banded factorisation, against dense solves of the same Jacobian."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as la

import granpde
from granpde.core.errors import FiniteVolumeSteadyError, NumericalError
from granpde.relaxation import fv_steady as fv
from granpde.relaxation.banded import KL, KU
from granpde.relaxation.discretization import coefficients

FIG5 = granpde.Params(alpha_deg=80, M2=94)


@pytest.fixture(scope="module", params=["base", "fig5"])
def steady(request):
    p = granpde.Params() if request.param == "base" else FIG5
    res = fv.steady_state(p, granpde.RelaxSettings(n=48))
    return p, coefficients(p), res


def _dense_newton(z, coef, N, steps=8):
    """Newton's method with numpy's dense solve of B: the independent path."""
    z = z.copy()
    for _ in range(steps):
        B = fv.bordered_jacobian(z, coef).toarray()
        z += np.linalg.solve(B, -fv.residual(z, coef, N))
    return z


def test_newton_reaches_the_state_of_a_dense_newton(steady):
    p, coef, res = steady
    # from a perturbed start, both converge to the discrete state
    start = res.z * (1 + 1e-3 * np.cos(np.arange(res.z.size)))
    ours = fv.newton(start, coef, p.N)
    dense = _dense_newton(start, coef, p.N)
    # round-off: the state's entries are O(1), B's condition number 8e5-4e6
    # at n = 48 (measured differences 2e-16 to 4e-16; residual 4.9e-12 against
    # the bound 1.3e-10: rows of size (n/2)^2 times a stress of order 1)
    np.testing.assert_allclose(ours.z, dense, rtol=0, atol=1e-12)
    assert ours.residual < 1e3 * np.finfo(float).eps * 24**2
    assert np.mean(ours.z[0::2]) == pytest.approx(p.N, rel=1e-14)


def test_solves_match_dense_solves_of_the_real_jacobian(steady):
    _, coef, res = steady
    z = res.z
    jac = fv.SteadyJacobian.at(z, coef)
    B = fv.bordered_jacobian(z, coef).toarray()
    rng = np.random.default_rng(0)
    b = rng.standard_normal((z.size, 4))
    # backward stable: relative forward error within eps * cond(B) (cond 8e5
    # and 4e6 at n = 48: bounds 2e-9 and 9e-9; measured 2e-14 and 6e-13)
    tol = 10 * np.finfo(float).eps * np.linalg.cond(B)
    ref = np.linalg.solve(B, b)
    assert np.max(np.abs(jac.solve(b) - ref)) < tol * np.max(np.abs(ref))
    ref_t = np.linalg.solve(B.T, b[:, 0])
    err_t = np.max(np.abs(jac.solve_transposed(b[:, 0]) - ref_t))
    assert err_t < tol * np.max(np.abs(ref_t))


def test_the_conserving_inverse_is_the_lagrange_bordered_solve(steady):
    _, coef, res = steady
    z = res.z
    m, n = z.size, (z.size + 1) // 2
    J = fv.jacobian_sparse(z, coef).toarray()
    M = np.zeros((m + 1, m + 1))
    M[:m, :m] = J
    M[:m, m][0::2] = M[m, :m][0::2] = n / 4
    b = np.random.default_rng(1).standard_normal(m)
    jac = fv.SteadyJacobian.at(z, coef)
    for transposed, A in ((False, M), (True, M.T)):
        ref = la.solve(A, np.append(b, 0.0))[:m]
        x = jac.conserving(b, transposed=transposed)
        # measured 1e-14 to 8e-13 (cond(B) up to 4e6); the mass sum 3e-15
        assert np.max(np.abs(x - ref)) < 1e-10 * np.max(np.abs(ref))
        assert abs(x[0::2].sum()) < 1e-12 * np.max(np.abs(x)) * n


def test_left_eigenvector_by_inverse_iteration(steady):
    _, coef, res = steady
    J = fv.jacobian_sparse(res.z, coef).toarray()
    w, U = la.eig(J, left=True, right=False)
    i = int(np.argsort(-w.real)[1])  # the slowest decaying mode (0: mass)
    u = fv.left_eigenvector(fv.transposed_band(fv.jacobian_band(res.z, coef)), w[i])
    ref = U[:, i].conj()  # la.eig's left vectors: u^H J = lambda u^H
    scale = (u @ ref) / (ref @ ref)
    # measured 7e-14 (base) and 3e-12 (Fig. 5): the dense eigenvector's own
    # accuracy
    np.testing.assert_allclose(u, scale * ref, atol=1e-9 * np.max(np.abs(u)))


def test_a_warm_start_on_another_grid_is_interpolated_and_damped():
    # S = 3000: the state of 128 cells interpolated onto 256 sends undamped
    # Newton astray; the damped one (with chord steps at the end) reaches the
    # ptc start's state in 11 steps (measured difference 2e-16; undamped: no
    # convergence in 20 steps of about 0.3), and so does
    # steady_state from that warm start
    p = granpde.Params(S=3000)
    coef = coefficients(p)
    coarse = fv.steady_state(p, granpde.RelaxSettings(n=128)).z
    start = fv.prolong(coarse, 256, p.N)
    with pytest.raises(FiniteVolumeSteadyError, match="n=256"):
        fv.newton(start, coef, p.N)
    damped = fv.newton(start, coef, p.N, damped=True, reuse=True)
    cold = fv.steady_state(p, granpde.RelaxSettings(n=256))
    np.testing.assert_allclose(damped.z, cold.z, rtol=0, atol=1e-13)
    warm = fv.steady_state(p, granpde.RelaxSettings(n=256), coarse)
    np.testing.assert_array_equal(warm.z, damped.z)


def test_failure_is_a_finite_volume_steady_error():
    p = granpde.Params()
    coef = coefficients(p)
    res = fv.steady_state(p, granpde.RelaxSettings(n=16))
    bad = res.z.copy()
    bad[0::2] = -1.0  # phi < 0: the first step cannot recover
    with pytest.raises(FiniteVolumeSteadyError, match="n=16") as info:
        fv.newton(bad, coef, p.N, max_iter=2)
    err = info.value
    assert isinstance(err, NumericalError)
    assert err.n == 16 and err.reason and err.outcome == "no steady solution"
    with pytest.raises(FiniteVolumeSteadyError, match="singular"):
        fv.SteadyJacobian(np.zeros((31, 2 * KL + KU + 1))).solve(np.ones(31))


@pytest.mark.parametrize("n", [4, 7, 48, 256])
def test_cubic_spline_is_scipys_not_a_knot_spline(n):
    # the compiled spline of prolong against scipy's CubicSpline (its default,
    # not-a-knot ends) on the grids prolong uses and on a stretched grid,
    # extrapolation beyond the end knots included
    from scipy.interpolate import CubicSpline

    from granpde.relaxation.grid import cell_centres, faces

    stretched = np.tanh(2.0 * faces(n)) / np.tanh(2.0)
    grids = [
        (cell_centres(n), cell_centres(2 * n)),
        (faces(n), faces(2 * n)),
        (stretched, np.linspace(-1.1, 1.1, 3 * n)),
    ]
    rng = np.random.default_rng(n)
    for x, x_new in grids:
        y = np.exp(x) * np.sin(4.0 * x) + 0.1 * rng.standard_normal(x.size)
        ours = fv.cubic_spline(x, y, x_new)
        ref = CubicSpline(x, y)(x_new)
        # measured at most 4e-16 of the largest value (elimination without
        # pivoting against scipy's banded LAPACK solve)
        assert np.max(np.abs(ours - ref)) <= 1e-13 * np.max(np.abs(ref))
    with pytest.raises(ValueError, match="at least 4"):
        fv.cubic_spline(np.arange(3.0), np.ones(3), np.arange(3.0))


def _slow_modes(J):
    """Dense eigenvalues and right eigenvectors of J, slowest first, without
    the mass mode (eigenvalue 0)."""
    w, V = la.eig(J)
    keep = np.abs(w) > 1e-8 * np.max(np.abs(w))
    w, V = w[keep], V[:, keep]
    order = np.lexsort((-w.imag, -w.real))
    return w[order], V[:, order]


@pytest.mark.parametrize("case", ["base", "fig5"])
def test_eigenpair_near_is_a_dense_eigenpair(case):
    # inverse iteration from a shift 1e-3 off and a perturbed start reaches
    # scipy.linalg.eig's eigenpair; Fig. 5 at n = 24 has a complex pair among
    # its six slowest modes (a complex shift, complex arithmetic)
    p = granpde.Params() if case == "base" else FIG5
    coef = coefficients(p)
    z = fv.steady_state(p, granpde.RelaxSettings(n=24)).z
    band = fv.jacobian_band(z, coef)
    J = fv.jacobian_sparse(z, coef).toarray()
    w, V = _slow_modes(J)
    rng = np.random.default_rng(0)
    for lam, v in zip(w[:6], V[:, :6].T, strict=True):
        v = v if lam.imag != 0 else v.real
        start = v + 0.01 * np.linalg.norm(v) * rng.standard_normal(v.size)
        it = fv.eigenpair_near(band, lam * (1 + 1e-3), start)
        assert it.converged and it.residual <= fv.INVERSE_ITERATION_TOL
        # measured at most 2e-13 (base) and 7e-13 (Fig. 5) relative: the
        # dense eigenvalues' own accuracy; residuals 1e-13 |lambda|
        assert abs(it.value - lam) <= 1e-10 * abs(lam)
        x = it.vector
        assert np.linalg.norm(J @ x - it.value * x) <= 1e-9 * abs(lam)
        assert np.iscomplexobj(x) == (lam.imag != 0)
    assert np.any(w[:6].imag != 0) == (case == "fig5")


def test_eigenpair_near_reports_no_convergence():
    p = granpde.Params()
    coef = coefficients(p)
    z = fv.steady_state(p, granpde.RelaxSettings(n=24)).z
    band = fv.jacobian_band(z, coef)
    # one step from a vector of ones, the shift midway between two modes:
    # far from an eigenvector, and said so
    w, _ = _slow_modes(fv.jacobian_sparse(z, coef).toarray())
    it = fv.eigenpair_near(band, 0.5 * (w[0] + w[1]), np.ones(z.size), max_iter=1)
    assert not it.converged and it.steps == 1 and it.residual > 1e-3
    singular = fv.eigenpair_near(np.zeros_like(band), 0.0, np.ones(z.size))
    assert not singular.converged and singular.steps == 0


def test_eigenpair_near_stops_at_its_round_off_floor():
    # with tol = 0 the residual test cannot be met: the iteration stops where
    # the residual, below INVERSE_ITERATION_FLOOR, no longer halves (measured:
    # step 3, residual 1e-14), at the dense eigenvalue (measured 1.9e-13)
    p = granpde.Params()
    coef = coefficients(p)
    z = fv.steady_state(p, granpde.RelaxSettings(n=24)).z
    w, V = _slow_modes(fv.jacobian_sparse(z, coef).toarray())
    it = fv.eigenpair_near(
        fv.jacobian_band(z, coef), w[0] * (1 + 1e-3), V[:, 0].real, tol=0.0
    )
    assert it.converged and 1 < it.steps < 20
    assert 0 < it.residual <= fv.INVERSE_ITERATION_FLOOR
    assert abs(it.value - w[0]) <= 1e-10 * abs(w[0])
