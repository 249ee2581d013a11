"""The finite-volume steady system (granpde.fv_steady): its one Newton and
its banded factorisation, against dense solves of the same Jacobian."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as la

import granpde
from granpde import fv_steady as fv
from granpde.banded import KL, KU
from granpde.discretization import coefficients
from granpde.errors import FiniteVolumeSteadyError, NumericalError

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
