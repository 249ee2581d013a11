"""granpde.analysis.fit.diagnostics: what a fit says about itself:
unidentifiable and correlated parameters, bounds reached, both tails of the
chi-square, and the model-data mismatch.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import warns_each
from helpers.fit_data import N_CELLS, TRUTH, UNDET, synthetic

import granpde
from granpde import FitWarning, IdentifiabilityWarning, Params


def test_M1_and_M2_together_are_unidentifiable(noise):
    data = synthetic(TRUTH, noise=noise, seed=3)
    with pytest.warns(IdentifiabilityWarning, match="M1, M2"):
        r = granpde.fit(data, ["B31", "M1", "M2"], n=N_CELLS)
    assert r.unidentifiable == ("M1", "M2")
    assert math.isnan(r.stderr["M1"]) and math.isnan(r.stderr["M2"])
    assert math.isfinite(r.stderr["B31"])
    assert np.isnan(r.covariance.sel(param="M1").values).all()
    value, err = r.combination({"M1": 2.0, "M2": 1.0})
    assert math.isfinite(err) and abs(value - TRUTH.c_normal) < 3 * err
    assert math.isnan(r.combination({"M1": 1.0})[1])
    # no drift along the undetermined direction dM1 : dM2 = 1 : -2
    start = Params()
    drift = (r.params.M1 - start.M1) - 2 * (r.params.M2 - start.M2)
    assert abs(drift) < 1e-8
    text = json.loads(r.to_json())
    assert text["stderr"]["M1"] is None
    assert "not determined" in str(r)


def test_strong_correlation_is_shown(noise):
    r = granpde.fit(synthetic(TRUTH, noise=noise, seed=1), ["B31", "B32"])
    assert abs(float(r.correlation.sel(param="B31", param2="B32"))) > 0.99
    assert "strong correlation B31-B32" in str(r)


def test_a_fit_stopped_at_a_bound_is_reported(clean):
    with pytest.warns(FitWarning, match="Br stopped at a bound"):
        r = granpde.fit(clean, ["B31", "Br"], n=N_CELLS, bounds={"Br": (-11, None)})
    assert r.at_bound == ("Br",)
    assert r.params.Br == pytest.approx(-11.0)


def test_chi2_inconsistent_with_sigma_is_reported(noise):
    # B31 is held at a wrong value: the model cannot describe the data
    data = synthetic(TRUTH, noise=noise, seed=1)
    with pytest.warns(FitWarning, match="inconsistent with the given sigma"):
        granpde.fit(data, ["Br"], Params(B31=1.0), n=N_CELLS)


def test_runaway_of_phi_c_with_Br_is_reported(noise):
    """phi_c and Br together: the noisy data favour Br -> -infinity."""
    data = synthetic(TRUTH, noise=noise, seed=1)
    start = Params(B31=TRUTH.B31)
    with warns_each(FitWarning, "runaway", "1 of 1 starts did not converge", UNDET):
        r = granpde.fit(data, ["phi_c", "Br"], start, n=N_CELLS, max_nfev=60)
    assert "Br" in r.poorly_determined
    assert r.params.Br < 10 * start.Br
    assert abs(float(r.correlation.sel(param="phi_c", param2="Br"))) > 0.99
    with warns_each(FitWarning, "Br stopped at a bound", f"^Br = .* {UNDET}"):
        r = granpde.fit(
            data, ["phi_c", "Br"], start, n=N_CELLS, bounds={"Br": (-50, None)}
        )
    assert r.at_bound == ("Br",)


@pytest.mark.parametrize("factor", [10.0, None])
def test_sigmas_too_large_are_flagged(noisy, factor):
    data = noisy.copy()
    for v in ("U", "phi"):
        data[f"{v}_sigma"] = (
            noisy[f"{v}_sigma"] * factor if factor else 0 * noisy[v] + 1e3
        )
    with warns_each(
        FitWarning,
        r"chi2 of U .*P\(chi2 <= this\).*too small",
        r"chi2 of phi .*P\(chi2 <= this\).*too small",
        UNDET,  # Br, and B31 too where every sigma is 1e3
    ):
        r = granpde.fit(data, ["B31", "Br"], n=N_CELLS)
    assert any("error bars follow the given sigmas" in t for t in r.notes)
    # relative sigmas are scaled per variable, which restores the error bars
    rel = granpde.fit(data, ["B31", "Br"], n=N_CELLS, absolute_sigma=False)
    assert rel.weighting == {"U": "scaled", "phi": "scaled"}
    ref = granpde.fit(noisy, ["B31", "Br"], n=N_CELLS)
    assert rel.stderr["B31"] == pytest.approx(ref.stderr["B31"], rel=0.3)


def test_consistent_sigmas_raise_no_chi2_note(reference):
    assert not any("chi2 of" in t for t in reference.notes)
    assert "U_sigma (absolute: the error bars follow it)" in str(reference)


def test_noise_free_steady_data_say_the_noise_is_the_discretisation_mismatch():
    """Profiles of solve_steady (no noise) fitted with the finite-volume model:
    the "noise" estimated from the residuals is the mismatch of the two
    discretisations (measured 1.9e-5 and 2.1e-5 of max U, max phi at n = 256),
    and the summary says so instead of a chi2 that equals its dof."""
    data = granpde.solve_steady(Params(B31=1.3), y=np.linspace(-1, 1, 41))
    with pytest.warns(granpde.FitWarning, match="mismatch of the discretisations"):
        r = granpde.fit(data[["U", "phi"]], ["B31"], method="finite-volume")
    mismatch = [t for t in r.notes if "mismatch of the discretisations" in t]
    assert len(mismatch) == 2 and "noise of U" in mismatch[0]
    text = str(r)
    assert "chi2 = dof = 40 by that estimate" in text  # U: 41 values, 1 parameter
    assert "for 40 dof" not in text


def test_noisy_data_have_no_mismatch_note(noisy):
    r = granpde.fit(noisy.drop_vars(["U_sigma", "phi_sigma"]), ["B31", "Br"], n=N_CELLS)
    assert not [t for t in r.notes if "mismatch" in t]


def test_noise_free_steady_data_fitted_with_the_collocation_have_no_mismatch():
    """The same solve_steady profiles fitted with the default (collocation)
    model: the estimated noise is the round-off of the two collocation
    solves (measured 1e-14, the floor, and 1.6e-13 of max U, max phi),
    below the 1e-9 that makes a mismatch note, and B31 is recovered
    (measured 1.6e-15 off)."""
    data = granpde.solve_steady(Params(B31=1.3), y=np.linspace(-1, 1, 41))
    r = granpde.fit(data[["U", "phi"]], ["B31"])
    assert not [t for t in r.notes if "mismatch" in t], r.notes
    assert r.params.B31 == pytest.approx(1.3, rel=1e-9)
    for v in ("U", "phi"):
        assert r.scale[v] < 1e-9 * float(np.abs(data[v]).max()), v
