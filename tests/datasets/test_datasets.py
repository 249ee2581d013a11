"""granpde.datasets: the shipped DEM cases load, are CF clean and complete."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.cf import cf_findings
from scipy.integrate import trapezoid

import granpde.datasets as gd

NAMES = gd.names()


def test_the_data_set_spans_the_cases_the_issue_asks_for():
    table = gd.summary()
    assert len(NAMES) >= 8
    assert sorted(f"dem-{c}" for c in table["name"]) == NAMES
    assert table["alpha_deg"].nunique() >= 3
    assert table["N"].nunique() >= 2
    assert table["H"].nunique() >= 2


def test_a_case_is_cf_clean():
    """One file in the default suite (all are written by the same code,
    validation/dem/to_netcdf.py; the checker takes 3-15 s a file here)."""
    findings = cf_findings(gd.path(NAMES[-1]))
    assert not findings, "\n".join(findings)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_each_case_is_cf_clean(name):
    findings = cf_findings(gd.path(name))
    assert not findings, "\n".join(findings)


@pytest.mark.parametrize("name", NAMES)
def test_each_case_has_profiles_with_uncertainties_and_its_record(name):
    ds = gd.load(name)
    a = ds.attrs
    for key in (
        "lammps_version",
        "lammps_input",
        "seed",
        "wall_time_s",
        "kn",
        "n_grains_outside_gap",
    ):
        assert key in a, key
    assert "pair_style gran/hooke/history" in a["lammps_input"]
    assert -1.0 == ds["y"].values[0] and ds["y"].values[-1] == 1.0
    grains = ds["phi"].values > 0.05
    for v in ("phi", "U", "Txy", "Tyy", "N1", "N2", "granular_temperature"):
        sigma = ds[f"{v}_sigma"].values[grains]
        assert np.all(np.isfinite(sigma)) and np.all(sigma > 0), v
    # the reflected kernel keeps the grains' volume: the mean of phi is the
    # grains' volume over the gap's; against the nominal N (whole grains of
    # random sizes) measured within 0.0032 on the first 7 cases
    z = ds["z_dem"].values
    mean = trapezoid(ds["phi"].values, z) / a["gap_H"]
    assert mean == pytest.approx(a["N_measured"], rel=1e-9)
    assert mean == pytest.approx(a["N"], abs=0.005)


@pytest.mark.parametrize("name", NAMES)
def test_momentum_balance_across_the_gap(name):
    """d(Txy)/dz = -rho g sin(alpha) and d(Tyy)/dz = rho g cos(alpha).

    Integrated from the top plate down to a height z: Txy(z) equals the
    weight's component along the plates above z (plus the top plate's own
    shear, which the integral from the bottom removes): checked as the
    difference between two interior heights, where the kernel is whole.
    """
    ds = gd.load(name)
    a = ds.attrs
    z = ds["z_dem"].values
    rho = ds["rho_unreflected"].values
    alpha = np.radians(a["alpha_deg"])
    i, j = np.searchsorted(z, [2.0, a["gap_H"] / 2])
    weight = trapezoid(rho[i : j + 1], z[i : j + 1])
    expected = {"Txy": -weight * np.sin(alpha), "Tyy": weight * np.cos(alpha)}
    for v, e in expected.items():
        d = ds[v].values[j] - ds[v].values[i]
        se = np.hypot(ds[f"{v}_sigma"].values[i], ds[f"{v}_sigma"].values[j])
        # within 3 block standard errors (measured |z| <= 2.3 on the first 7
        # cases, mismatches of -10% to +10% with both signs: noise, not bias)
        assert abs(d - e) < 3.0 * se, (v, d, e, se)


def test_unknown_name_lists_the_shipped_ones():
    with pytest.raises(gd.DatasetError, match=r"no data set 'nope'; shipped: dem-"):
        gd.load("nope")
    with pytest.raises(TypeError, match="must be a string"):
        gd.path(3)


def test_prefix_is_optional():
    assert gd.path(NAMES[0]) == gd.path(NAMES[0].removeprefix("dem-"))
