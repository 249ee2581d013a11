"""The stability spectrum against the relaxation's own decay and the dense spectrum."""

import numpy as np
import pytest
import scipy.linalg as la

import granpde
from granpde.analysis.linear_stability import (
    MASS_MODE,
    jacobian_sparse,
    spectrum,
    stability,
    steady_point,
)
from granpde.analysis.linear_stability import decay_rate as stability_decay_rate
from granpde.relaxation import discretization as disc

FIG5 = granpde.Params(alpha_deg=80, M2=94)


def decay_rate(p: granpde.Params, n: int, ds_stab) -> float:
    """Late-time decay rate of a time-accurate ros2 relaxation (rtol 1e-8;
    :func:`granpde.analysis.linear_stability.decay_rate`), fitted on at least 10
    frames."""
    rate, frames = stability_decay_rate(p, ds_stab, n=n)
    assert frames >= 10
    return rate


CASES = [
    pytest.param(granpde.Params(), -1.056, id="base"),
    pytest.param(FIG5, -0.594, id="fig5"),
    pytest.param(granpde.Params(G=10), -0.0250, id="G10", marks=pytest.mark.slow),
    pytest.param(granpde.Params(S=3000), -0.997, id="S3000", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("p, expected", CASES)
def test_leading_growth_rate_is_the_decay_rate(p, expected):
    n = 32
    ds = stability(p, n=n, modes=2, check_convergence=False)
    lead = float(ds["growth_rate"][0])
    assert lead == pytest.approx(expected, rel=5e-3)
    slope = decay_rate(p, n, ds)
    assert slope == pytest.approx(lead, rel=0.02)
    assert float(ds["relaxation_time"]) == pytest.approx(1 / abs(lead))


def test_issue_values_at_n64():
    # the leading eigenvalues the issue measured with granpde's kernels
    base = stability(granpde.Params(), n=64, modes=1, check_convergence=False)
    fig5 = stability(FIG5, n=64, modes=1, check_convergence=False)
    assert float(base["growth_rate"][0]) == pytest.approx(-1.057, abs=1e-3)
    assert float(fig5["growth_rate"][0]) == pytest.approx(-0.586, abs=1e-3)


def _dense(p, n):
    z, _ = steady_point(p, granpde.RelaxSettings(n=n))
    coef = disc.coefficients(p)
    w, V = la.eig(jacobian_sparse(z, coef).toarray())
    return z, coef, w, V


def test_mass_mode_excluded():
    p = granpde.Params()
    z, coef, w, V = _dense(p, 16)
    m = z.size
    e = np.zeros(m)
    e[0::2] = 1.0
    # the full spectrum has the zero eigenvalue of the conserved mass, the
    # only eigenvector with e . v != 0
    mass = np.abs(e @ V) / np.linalg.norm(V, axis=0)
    i0 = int(np.argmax(mass))
    assert abs(w[i0]) < 1e-8
    assert np.sort(mass)[-2] < 1e-8 < mass[i0]
    # the spectrum returned has every other slow eigenvalue, and not this one
    spec = spectrum(z, coef, 6)
    rest = np.delete(w, i0)
    expected = rest[np.lexsort((-rest.imag, -rest.real))][:6]
    np.testing.assert_allclose(spec.values, expected, rtol=1e-9, atol=1e-9)
    assert np.all(np.abs(spec.values) > 0.5)
    assert spec.mass_check < 1e-10
    ds = stability(p, n=16, check_convergence=False)
    assert ds.attrs["excluded_mode"] == MASS_MODE
    assert "conserved-mass" in ds.attrs["excluded_mode"]


def test_modes_are_eigenvectors():
    p = FIG5
    z, _ = steady_point(p, granpde.RelaxSettings(n=48))
    coef = disc.coefficients(p)
    spec = spectrum(z, coef, 4)
    J = jacobian_sparse(z, coef)
    for lam, v in zip(spec.values, spec.vectors.T, strict=True):
        assert np.linalg.norm(J @ v - lam * v) < 1e-8 * abs(lam) * np.linalg.norm(v)
        assert np.sqrt(np.mean(np.abs(v) ** 2)) == pytest.approx(1.0)
    ds = stability(p, n=48, modes=4, check_convergence=False)
    # the Dataset's modes are the eigenvector's U (plates 0) and phi entries
    np.testing.assert_allclose(ds["U_mode"][0, 1:-1], spec.vectors[1::2, 0].real)
    np.testing.assert_allclose(ds["phi_mode"][0], spec.vectors[0::2, 0].real)
    assert np.all(ds["U_mode"][:, [0, -1]] == 0)


def test_pseudo_time_share_follows_the_mobility():
    # the steady state does not depend on the mobility; a mode of the phi
    # relaxation scales with it (share 1), a viscous U mode does not (share 0)
    p = granpde.Params()
    a = stability(
        p, n=32, settings=granpde.RelaxSettings(mobility=1.0), check_convergence=False
    )
    b = stability(
        p, n=32, settings=granpde.RelaxSettings(mobility=1.1), check_convergence=False
    )
    np.testing.assert_allclose(a["phi"], b["phi"], atol=1e-12)
    share = a["pseudo_time_share"].values
    ratio = np.log(b["growth_rate"].values[:3] / a["growth_rate"].values[:3])
    np.testing.assert_allclose(ratio / np.log(1.1), share[:3], atol=0.02)
    assert share[0] == pytest.approx(1.0, abs=0.01)


def test_convergence_in_n_reported():
    p = granpde.Params()
    ds = stability(p, n=32)
    fine = stability(p, n=64, check_convergence=False)
    lead = float(ds["growth_rate"][0])
    assert ds.attrs["leading_growth_rate_2n"] == pytest.approx(
        float(fine["growth_rate"][0]), rel=1e-9
    )
    change = abs(ds.attrs["leading_growth_rate_2n"] - lead) / abs(lead)
    assert ds.attrs["growth_rate_change_2n"] == pytest.approx(change)
    assert 0 < change < 2e-3  # second order: 32 -> 64 moves it by ~ 1e-3


def test_newton_from_a_neighbour():
    p = granpde.Params()
    z, _ = steady_point(p, granpde.RelaxSettings(n=32))
    ds = stability(p, n=64, initial=z, check_convergence=False)
    ref = stability(p, n=64, check_convergence=False)
    np.testing.assert_allclose(ds["phi"], ref["phi"], atol=1e-12)
    assert ds.attrs["steady_residual"] < 1e-8


@pytest.mark.parametrize(
    "kw, err, word",
    [
        ({"modes": 0}, ValueError, "modes=0"),
        ({"modes": 100}, ValueError, "modes=100"),
        ({"settings": {"n": 16}}, TypeError, "settings"),
    ],
)
def test_bad_arguments(kw, err, word):
    with pytest.raises(err, match=word):
        stability(granpde.Params(), n=16, **kw)


def test_params_type():
    with pytest.raises(TypeError, match="params"):
        stability({"G": 2.5})


def test_pseudo_time_share_matches_dense_left_eigenvectors():
    # the shares from inverse iteration against those of scipy.linalg.eig's
    # left eigenvectors (an independent path), Fig. 5 at n = 24, whose sixth
    # slowest mode is complex
    z, _ = steady_point(FIG5, granpde.RelaxSettings(n=24))
    coef = disc.coefficients(FIG5)
    spec = spectrum(z, coef, 6)
    w, UL, VR = la.eig(jacobian_sparse(z, coef).toarray(), left=True, right=True)
    for lam, share in zip(spec.values, spec.pseudo_time_share, strict=True):
        j = int(np.argmin(np.abs(w - lam)))
        u, v = UL[:, j].conj(), VR[:, j]
        expected = float(np.real((u[0::2] @ v[0::2]) / (u @ v)))
        # measured differences below 1e-13
        assert share == pytest.approx(expected, abs=1e-9)
    assert np.any(spec.values.imag != 0)


@pytest.mark.parametrize("p", [granpde.Params(), FIG5], ids=["base", "fig5"])
def test_check_2n_is_the_dense_leading_eigenvalue_at_2n(p):
    # the 2n check (inverse iteration at the n-cell eigenvalue) against
    # scipy.linalg.eig of the Jacobian at the steady state on 2n cells
    ds = stability(p, n=16)
    assert ds.attrs["check_2n"].startswith("inverse iteration")
    z2, _ = steady_point(p, granpde.RelaxSettings(n=32))
    w = la.eigvals(jacobian_sparse(z2, disc.coefficients(p)).toarray())
    w = w[np.abs(w) > 1e-8 * np.max(np.abs(w))]  # the mass mode
    lead = w[np.argmax(w.real)]
    # measured 4e-13 (base) and 1.3e-12 (Fig. 5) relative (6 and 9 steps: the
    # eigenvalue moves by 1e-3 from 16 to 32 cells)
    assert ds.attrs["leading_growth_rate_2n"] == pytest.approx(lead.real, rel=1e-10)


def test_check_2n_falls_back_to_arpack(monkeypatch):
    # an inverse iteration that does not converge hands over to ARPACK's
    # shift-invert at 2n, which finds the same eigenvalue
    from granpde.relaxation import fv_steady

    p = granpde.Params()
    ds = stability(p, n=16)
    real = fv_steady.eigenpair_near

    def stalled(*args, **kwargs):
        return real(*args, **{**kwargs, "max_iter": 1, "tol": 0.0})

    monkeypatch.setattr(fv_steady, "eigenpair_near", stalled)
    fallback = stability(p, n=16)
    assert fallback.attrs["check_2n"].startswith("scipy.sparse.linalg.eigs")
    assert fallback.attrs["leading_growth_rate_2n"] == pytest.approx(
        ds.attrs["leading_growth_rate_2n"], rel=1e-10
    )


def test_a_relaxation_method_other_than_ptc_warns_that_it_is_ignored():
    """stability's steady state is ptc's whatever settings.method says: a
    ros2 method was switched to ptc silently; now it warns, and the spectrum
    is the same to round-off."""
    from granpde.core.errors import IgnoredOptionWarning
    from granpde.settings.relax import RelaxSettings

    ref = granpde.stability(n=32, modes=1, check_convergence=False)
    with pytest.warns(IgnoredOptionWarning, match="settings.method='ros2'"):
        ds = granpde.stability(
            settings=RelaxSettings(method="ros2", n=32),
            modes=1,
            check_convergence=False,
        )
    # measured 3.6e-15 relative (the settings' defaults reach the steady
    # state along another ptc path; the state is Newton's to round-off)
    a, b = ds["growth_rate"].values[0], ref["growth_rate"].values[0]
    assert abs(a - b) <= 1e-12 * abs(b)
