"""Constitutive functions: closed forms and derivatives against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from granpde.core import model

RNG = np.random.default_rng(20240611)

# parameter sets covering the figures' range, including k = 0 and B32 = 0
VISCOUS = [(1.0, 5.0, 10.0), (0.5, 1.0, 0.0), (1.5, 20.0, 100.0), (1.0, 0.0, 10.0)]
NORMAL = [
    # Bp, Br, c, S, phi_c
    (-1.0, -10.0, 3.0, 100.0, 0.68),
    (-1.0, -0.1, 0.0, 100.0, 0.60),
    (-2.0, -100.0, 100.0, 30.0, 0.72),
    (-1.0, 0.0, 10.0, 100.0, 0.68),
]


def _states(n=40):
    """Random (w, phi), both signs of w, phi across and around phi_c."""
    w = RNG.uniform(-3.0, 3.0, n)
    w = w[np.abs(w) > 1e-2]  # F'' has a kink (sign) at w = 0
    phi = RNG.uniform(0.05, 0.9, w.size)
    return w, phi


def _d1(f, x, hstep):
    return (f(x + hstep) - f(x - hstep)) / (2 * hstep)


def _d2(f, x, hstep):
    return (f(x + hstep) - 2 * f(x) + f(x - hstep)) / hstep**2


def _close(a, b, rtol, atol_scale=1e-6, ref=0.0):
    """|a - b| <= rtol |b| + atol, atol relative to the size of b (or of ``ref``).

    ``ref`` sets the scale where the exact derivative may vanish identically
    (F'' for k = 0 or B32 = 0) and only finite-difference noise is left.
    """
    atol = atol_scale * max(
        float(np.max(np.abs(b))), float(np.max(np.abs(ref))), 1e-300
    )
    np.testing.assert_allclose(a, b, rtol=rtol, atol=atol)


def test_Pi_limits_and_monotone():
    g = np.linspace(0.0, 50.0, 2001)
    for k in (0.1, 1.0, 10.0, 100.0):
        P = model.Pi(g, k)
        assert P[0] == 1.0
        assert np.all(np.diff(P) < 0)
        assert np.all(P > 0)
    assert model.Pi(1e12, 10.0) < 1e-9  # -> 0 (mu_inf) as shear -> infinity
    np.testing.assert_array_equal(model.Pi(g, 0.0), 1.0)  # k = 0: mu_0 only


def test_Pi_formula():
    g, k = 0.7, 3.0
    assert model.Pi(g, k) == pytest.approx((1 + np.log(1 + k * g)) / (1 + k * g))


@pytest.mark.parametrize(("B31", "B32", "k"), VISCOUS)
def test_tau_odd_and_viscosity(B31, B32, k):
    w, phi = _states()
    t = model.tau(w, phi, B31, B32, k)
    np.testing.assert_allclose(model.tau(-w, phi, B31, B32, k), -t, rtol=1e-14)
    np.testing.assert_array_equal(np.sign(t), np.sign(w))
    mu = model.viscosity(w, phi, B31, B32, k)
    np.testing.assert_allclose(t, mu * w, rtol=1e-14)
    expect = 2 * (phi + phi**2) * (B31 + B32 * model.Pi(np.abs(w), k))
    np.testing.assert_allclose(mu, expect, rtol=1e-14)
    assert model.tau(0.0, 0.4, B31, B32, k) == 0.0


@pytest.mark.parametrize(("B31", "B32", "k"), VISCOUS)
def test_shear_function_derivatives(B31, B32, k):
    w, _ = _states()
    F, F1, F2 = model.shear_function(w, B31, B32, k)

    def f(x, i=0):
        return model.shear_function(x, B31, B32, k)[i]

    np.testing.assert_allclose(F, (B31 + B32 * model.Pi(np.abs(w), k)) * w, rtol=1e-13)
    _close(F1, _d1(f, w, 1e-6), 1e-7)
    _close(F2, _d1(lambda x: f(x, 1), w, 1e-6), 1e-6, ref=F1)
    _close(F2, _d2(f, w, 1e-4), 1e-4, ref=F1)


def test_shear_function_smooth_through_zero():
    F, F1, F2 = model.shear_function(np.array([0.0]), 1.0, 5.0, 10.0)
    assert F[0] == 0.0 and F2[0] == 0.0
    assert F1[0] == pytest.approx(1.0 + 5.0)  # mu_0 = B31 + B32 at zero shear


@pytest.mark.parametrize(("B31", "B32", "k"), VISCOUS)
def test_tau_derivs_against_finite_differences(B31, B32, k):
    w, phi = _states()
    d = model.tau_derivs(w, phi, B31, B32, k)
    t, t_w, t_p, t_ww, t_wp, t_pp = d

    def T(ww, pp):
        return model.tau(ww, pp, B31, B32, k)

    def Tw(ww, pp):
        return model.tau_derivs(ww, pp, B31, B32, k)[1]

    e = 1e-6
    np.testing.assert_allclose(t, T(w, phi), rtol=1e-13)
    _close(t_w, (T(w + e, phi) - T(w - e, phi)) / (2 * e), 1e-7)
    _close(t_p, (T(w, phi + e) - T(w, phi - e)) / (2 * e), 1e-7)
    _close(t_ww, (Tw(w + e, phi) - Tw(w - e, phi)) / (2 * e), 1e-6, ref=t_w)
    _close(t_wp, (Tw(w, phi + e) - Tw(w, phi - e)) / (2 * e), 1e-6)
    # mixed partial the other way, and second differences of the value itself
    E = 1e-4
    mixed = (
        T(w + E, phi + E) - T(w + E, phi - E) - T(w - E, phi + E) + T(w - E, phi - E)
    ) / (4 * E * E)
    _close(t_wp, mixed, 1e-5)
    _close(t_ww, (T(w + E, phi) - 2 * t + T(w - E, phi)) / E**2, 1e-4, ref=t_w)
    _close(t_pp, (T(w, phi + E) - 2 * t + T(w, phi - E)) / E**2, 1e-5)


def test_h_is_the_papers_logistic():
    phi = np.linspace(0.0, 1.0, 1001)
    for S, pc in [(100.0, 0.68), (3000.0, 0.6), (5.0, 0.5)]:
        with np.errstate(over="ignore"):
            logistic = 1.0 / (1.0 + np.exp(-2 * S * (phi - pc)))
        # tanh form: exact to rounding in absolute terms (h is added to O(1) terms)
        np.testing.assert_allclose(
            model.h(phi, S, pc), logistic, rtol=1e-12, atol=4e-16
        )
        assert model.h(pc, S, pc) == pytest.approx(0.5)
    # the paper's remark after eq. 17: with S = 3000, h(phi_c - 0.001)/h(phi_c) < 0.01
    assert model.h(0.679, 3000.0, 0.68) / model.h(0.68, 3000.0, 0.68) < 0.01
    assert model.h(0.675, 3000.0, 0.68) < 1e-12


@pytest.mark.parametrize(("S", "pc"), [(100.0, 0.68), (30.0, 0.6), (1000.0, 0.7)])
def test_h_derivs_against_finite_differences(S, pc):
    phi = pc + RNG.uniform(-3.0, 3.0, 50) / S  # where h varies
    hv, h1, h2 = model.h_derivs(phi, S, pc)
    e = 1e-4 / S
    np.testing.assert_allclose(hv, model.h(phi, S, pc), rtol=1e-14)
    _close(h1, _d1(lambda x: model.h(x, S, pc), phi, e), 1e-7)
    _close(h2, _d1(lambda x: model.h_derivs(x, S, pc)[1], phi, e), 1e-7)
    _close(h2, _d2(lambda x: model.h(x, S, pc), phi, 1e-2 / S), 1e-3)


@pytest.mark.parametrize(("Bp", "Br", "c", "S", "pc"), NORMAL)
def test_Tyy_formula_and_derivs(Bp, Br, c, S, pc):
    w, phi = _states()
    phi = np.concatenate([phi, pc + RNG.uniform(-2, 2, 20) / S])
    w = np.concatenate([w, RNG.uniform(-2, 2, 20)])
    T, T_w, T_p, T_ww, T_wp, T_pp = model.Tyy_derivs(w, phi, Bp, Br, c, S, pc)

    hv = 1 / (1 + np.exp(-2 * S * (phi - pc)))
    terms = [Bp * phi, Br * hv * phi**2, c * (phi + phi**2) * w**2]
    expect = sum(terms)
    np.testing.assert_allclose(T, expect, rtol=1e-12, atol=1e-14)
    # two sums of the same terms in another order agree to a few units in the
    # last place of the largest term, not of the (cancelled) sum
    size = np.sum(np.abs(terms), axis=0)
    diff = np.abs(model.Tyy(w, phi, Bp, Br, c, S, pc) - T)
    assert np.all(diff <= 1e-14 * size)

    def f(ww, pp):
        return model.Tyy(ww, pp, Bp, Br, c, S, pc)

    def g(ww, pp, i):
        return model.Tyy_derivs(ww, pp, Bp, Br, c, S, pc)[i]

    e = 1e-6 / max(1.0, S / 100)
    scale = 1e-6
    _close(T_w, (f(w + e, phi) - f(w - e, phi)) / (2 * e), 1e-7, scale)
    _close(T_p, (f(w, phi + e) - f(w, phi - e)) / (2 * e), 1e-6, scale)
    _close(T_ww, (g(w + e, phi, 1) - g(w - e, phi, 1)) / (2 * e), 1e-7, scale)
    _close(T_wp, (g(w + e, phi, 2) - g(w - e, phi, 2)) / (2 * e), 1e-7, scale)
    _close(T_wp, (g(w, phi + e, 1) - g(w, phi - e, 1)) / (2 * e), 1e-7, scale)
    _close(T_pp, (g(w, phi + e, 2) - g(w, phi - e, 2)) / (2 * e), 1e-6, scale)


def test_normal_stress_differences_eq26():
    w, phi = _states()
    M1, M2 = 3.0, -3.0
    m = phi + phi**2
    np.testing.assert_allclose(model.N1(w, phi, M1), -2 * M1 * m * w**2, rtol=1e-14)
    np.testing.assert_allclose(
        model.N2(w, phi, 2 * M1 + M2), 2 * M1 * m * w**2 + M2 * m * w**2, rtol=1e-13
    )
    # N2 is the normal-stress part of Tyy: Tyy(c) - Tyy(0) = N2
    c = 2 * M1 + M2
    diff = model.Tyy(w, phi, -1.0, -10.0, c, 100.0, 0.68) - model.Tyy(
        w, phi, -1.0, -10.0, 0.0, 100.0, 0.68
    )
    np.testing.assert_allclose(diff, model.N2(w, phi, c), rtol=1e-10, atol=1e-14)
