"""granpde.fit_joint: shared coefficients over several cases."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import xarray as xr
from helpers.fit_data import model_profiles

import granpde.datasets as gd
from granpde import Params
from granpde.analysis.fit import (
    JointCase,
    fit_joint,
    make_case,
)
from granpde.core.checks import SettingsError, SettingsTypeError

N_CELLS = 48
#: shared truth in grain units (scaling "gap": B31 = 8 / L, ... per case)
TRUTH = Params(B31=8.0, B32=16.0, k=40.0, M1=0.0, M2=0.0, Bp=-1.0, Br=-10.0)
#: (alpha_deg, N, G = L): the geometries of three DEM cases, two gaps
GEOMETRIES = ((24.0, 0.45, 8.0), (30.0, 0.45, 8.0), (30.0, 0.45, 12.0))
Y = np.linspace(-0.96, 0.96, 33)


def synthetic_case(
    shared: Params,
    geometry,
    noise=None,
    seed=0,
    scaling="gap",
    name=None,
    method="collocation",
) -> JointCase:
    """A JointCase whose data are the profiles of the fit's model of
    ``method`` (the collocation at the data's points, or the finite-volume
    steady state at n = N_CELLS interpolated)."""
    alpha, N, L = geometry
    case = JointCase(name or f"a{alpha:g}_G{L:g}", xr.Dataset(), alpha, N, L, L, 1.0)
    p = case.params(shared, scaling)
    U, phi = model_profiles(p, Y, method, N_CELLS)
    if noise is not None:
        rng = np.random.default_rng(seed)
        U = U + rng.normal(0.0, noise[0] * U.max(), Y.size)
        phi = phi + rng.normal(0.0, noise[1], Y.size)
    ds = xr.Dataset({"U": ("y", U), "phi": ("y", phi)}, coords={"y": Y})
    ds.attrs.update(alpha_deg=alpha, N=N, G=L, half_gap_L=L, case=case.name)
    return make_case(ds, phi_min=0.0)


def test_recovers_shared_coefficients_over_two_gaps():
    cases = [
        synthetic_case(TRUTH, g, noise=(0.01, 0.005), seed=i)
        for i, g in enumerate(GEOMETRIES)
    ]
    start = TRUTH.replace(B31=5.0, Bp=-0.6)
    r = fit_joint(cases, ("B31", "Bp"), start, n=N_CELLS)
    assert r.success
    # the summary names the model fitted (it did not say which)
    assert r.summary().splitlines()[0] == (
        "joint fit of 3 cases (scaling gap, collocation model)"
    )
    for q in ("B31", "Bp"):
        # within 3 standard errors of the truth (a 0.3% chance to fail)
        assert abs(getattr(r.params, q) - getattr(TRUTH, q)) < 3 * r.stderr[q], q
    # the noise levels found are the ones put in (U relative to its max);
    # measured 0.0088 and 0.0046
    assert r.noise["U"] == pytest.approx(0.01, rel=0.25)
    assert r.noise["phi"] == pytest.approx(0.005, rel=0.25)
    # every case's dimensionless B31 is the shared one over its half-gap
    for c, p in zip(r.cases, r.case_params, strict=True):
        assert p.B31 == pytest.approx(r.params.B31 / c.length)
        assert (p.alpha_deg, p.N, p.G) == (c.alpha_deg, c.N, c.G)


def test_predict_by_default_is_the_model_fitted():
    """A finite-volume joint fit at n = 16 was predicted at the default 128
    cells, another discretisation: its errors at the data (measured U 0.0099
    against the fit's 0.026 on the first case) were not the fit's. Now
    predict's default n is the fit's, and its errors are the fit's."""
    cases = [
        synthetic_case(TRUTH, g, noise=(0.01, 0.005), seed=i)
        for i, g in enumerate(GEOMETRIES)
    ]
    start = TRUTH.replace(B31=5.0)
    r = fit_joint(cases, ("B31",), start, n=16, method="finite-volume")
    assert (r.method, r.n) == ("finite-volume", 16)
    for c in cases:
        predicted = r.predict(c)
        assert predicted["y"].size == 16
        for key, value in r.errors[c.name].items():
            assert predicted["errors"][key] == pytest.approx(value, rel=1e-9), key
    assert r.predict(cases[0], n=32)["y"].size == 32  # an explicit n wins


def test_the_gap_scaling_is_what_the_data_need():
    """Data made with the gap scaling: sharing dimensionless values fits worse."""
    cases = [synthetic_case(TRUTH, g) for g in GEOMETRIES]
    start = TRUTH.replace(B31=5.0)
    gap = fit_joint(cases, ("B31",), start, n=N_CELLS)
    none = fit_joint(cases, ("B31",), Params(B31=0.8, B32=2.0, k=5.0), n=N_CELLS,
                     scaling="none")  # fmt: skip
    assert gap.params.B31 == pytest.approx(TRUTH.B31, rel=1e-6)
    # noise-free data: the gap scaling leaves round-off (measured U error
    # 2e-16), shared dimensionless values cannot fit both gaps (measured 0.98)
    worst = max(e["U_rel_l2"] for e in none.errors.values())
    assert max(e["U_rel_l2"] for e in gap.errors.values()) < 1e-6
    assert worst > 1e-3


def test_identifiability_names_a_coefficient_that_does_not_act():
    """Only 2 M1 + M2 reaches U and phi: M1 and M2 together are undetermined."""
    cases = [synthetic_case(TRUTH.replace(M1=1.0, M2=-1.0), g) for g in GEOMETRIES]
    with pytest.warns(UserWarning, match="cannot determine"):
        r = fit_joint(cases, ("M1", "M2"), TRUTH.replace(M1=1.2, M2=-1.1), n=N_CELLS)
    assert set(r.unidentifiable) == {"M1", "M2"}
    assert np.isnan(r.stderr["M1"])


def test_joint_fit_on_the_shipped_dem_cases():
    """The joint fit runs on the data set (a few seconds) and reports its misfit."""
    names = gd.names()[:3]
    cases = [make_case(gd.load(n), edge=0.125) for n in names]
    start = Params(B31=4.0, B32=4.0, k=40.0, M1=0.0, M2=0.0, Bp=-0.5, Br=-100.0,
                   phi_c=0.56, S=300.0)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = fit_joint(cases, ("B31", "Bp", "phi_c"), start, n=N_CELLS, max_nfev=60)
    assert r.success
    assert set(r.errors) == {c.name for c in cases}
    for q in r.free:
        assert np.isfinite(r.stderr[q]) and r.stderr[q] > 0, q
    # the dense bed's volume fraction is where phi_c lands (DEM 0.55-0.58)
    assert 0.5 < r.params.phi_c < 0.62
    # the misfit is the model's, not the data's noise: chi2 per point against
    # the block errors is far above 1 (measured 1063 for U on two cases)
    assert r.chi2_sigma["U"] > 10


def test_bad_input_is_an_error():
    case = synthetic_case(TRUTH, GEOMETRIES[0])
    with pytest.raises(ValueError, match="case parameters, fixed per case"):
        fit_joint([case], ("alpha_deg",), TRUTH, n=N_CELLS)
    with pytest.raises(ValueError, match="scaling='dim'"):
        fit_joint([case], ("B31",), TRUTH, n=N_CELLS, scaling="dim")
    with pytest.raises(ValueError, match="at least one case"):
        fit_joint([], ("B31",), TRUTH, n=N_CELLS)
    with pytest.raises(ValueError, match="G is neither given"):
        make_case(xr.Dataset({"U": ("y", Y), "phi": ("y", Y)}, coords={"y": Y},
                             attrs={"alpha_deg": 20.0, "N": 0.4}))  # fmt: skip


REPLICAS = 100


@pytest.mark.slow
def test_one_standard_error_coverage_and_scatter():
    """Monte Carlo of the joint fit's error bars, as test_fit_coverage does.

    100 replicas of the three synthetic cases (1% of max U, 0.005 on phi):
    the 1-se coverage of 100 draws has a binomial standard error of 4.7%, so
    the 57-80% window is 2.4 of them around 68.3%; the mean stderr of 100
    fits against the scatter (known to 7%) within 0.75-1.3.

    Measured: coverage 67% / 60% (B31 / Bp), ratios 0.95 / 0.99 (47 s)
    with the finite-volume model at n = 48 on its own data; with the
    collocation default on its data (2026-12-22) 67% / 60%, ratios 0.947 /
    1.004 (92-130 s on 2 shared cores).
    """
    free = ("B31", "Bp")
    truth = np.array([getattr(TRUTH, q) for q in free])
    est, err = [], []
    for seed in range(REPLICAS):
        cases = [
            synthetic_case(TRUTH, g, noise=(0.01, 0.005), seed=1000 + 10 * seed + i)
            for i, g in enumerate(GEOMETRIES)
        ]
        r = fit_joint(cases, free, TRUTH, n=N_CELLS)
        assert r.success
        est.append([getattr(r.params, q) for q in free])
        err.append([r.stderr[q] for q in free])
    est, err = np.array(est), np.array(err)
    coverage = (np.abs(est - truth) <= err).mean(axis=0)
    ratio = err.mean(axis=0) / est.std(axis=0, ddof=1)
    print(f"coverage {coverage}, mean stderr / scatter {ratio} ({free})")
    for q, c, k in zip(free, coverage, ratio, strict=True):
        assert 0.57 <= c <= 0.80, (q, c)
        assert 0.75 <= k <= 1.3, (q, k)


@pytest.mark.parametrize(
    ("name", "value", "error"),
    [
        ("rcond", "3", SettingsTypeError),
        ("tol", None, SettingsTypeError),
        ("max_nfev", 2.5, SettingsTypeError),
        ("n", "64", SettingsTypeError),
        ("rcond", 0.0, SettingsError),
        ("tol", math.nan, SettingsError),
        ("max_nfev", 0, SettingsError),
    ],
)
def test_options_are_checked_as_fit_checks_them_before_any_work(name, value, error):
    # checked before the cases are read: no case is needed to refuse them
    with pytest.raises(error) as err:
        fit_joint([], ("B31",), TRUTH, **{name: value})
    assert err.value.name == name
    assert str(err.value).startswith(f"fit_joint: {name}={value!r} is not allowed")
