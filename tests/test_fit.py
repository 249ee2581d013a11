"""Calibration: granpde.fit on synthetic profiles."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr
from conftest import warns_each
from helpers.cf import assert_cf_clean
from helpers.fit_data import N_CELLS, TRUTH, UNDET, Y, synthetic

import granpde
from granpde import FitWarning, IdentifiabilityWarning, Params
from granpde.analysis.fit import interpolation_matrix, load_profile_data
from granpde.cli import main


@pytest.fixture(scope="module")
def clean():
    return synthetic(TRUTH)


@pytest.fixture(scope="module")
def noise():
    U_max = float(synthetic(TRUTH)["U"].max())
    return (0.01 * U_max, 0.005)


def test_noise_free_data_are_recovered_exactly(clean):
    r = granpde.fit(clean, ["B31", "Br"], n=N_CELLS)
    assert r.success
    assert r.params.B31 == pytest.approx(TRUTH.B31, rel=1e-9)
    assert r.params.Br == pytest.approx(TRUTH.Br, rel=1e-8)
    # no sigma given: each variable's noise is estimated, here round-off
    for v in ("U", "phi"):
        assert r.weighting[v] == "estimated"
        assert r.scale[v] < 1e-12
        assert np.abs(r.residuals[v] * r.scale[v]).max() < 1e-12
    assert not r.unidentifiable and not r.at_bound and not r.notes
    # the fixed ones are the start's
    assert r.params.replace(B31=1.0, Br=-10.0) == Params()


def test_noise_free_recovery_of_the_packing_parameters():
    truth = Params(phi_c=0.65, Bp=-1.3)
    r = granpde.fit(synthetic(truth), "phi_c,Bp", n=N_CELLS)
    assert r.params.phi_c == pytest.approx(0.65, rel=1e-9)
    assert r.params.Bp == pytest.approx(-1.3, rel=1e-9)


def test_noisy_data_within_three_standard_errors(noise):
    data = synthetic(TRUTH, noise=noise, seed=1)
    r = granpde.fit(data, ["B31", "Br", "alpha_deg"], n=N_CELLS)
    assert r.success and r.absolute_sigma
    for name in r.free:
        assert abs(getattr(r.params, name) - getattr(TRUTH, name)) < 3 * r.stderr[name]
    assert 0.5 < r.reduced_chi2 < 1.6
    corr = r.correlation.values
    np.testing.assert_allclose(np.diag(corr), 1.0, rtol=1e-12)
    np.testing.assert_allclose(corr, corr.T, rtol=1e-12)


def test_standard_errors_agree_with_monte_carlo(noise):
    """The covariance formula against the scatter of 40 noisy fits."""
    estimates, reported = [], []
    for seed in range(40):
        data = synthetic(TRUTH, noise=noise, seed=seed)
        r = granpde.fit(data, ["B31", "Br"], n=N_CELLS)
        estimates.append([r.params.B31, r.params.Br])
        reported.append([r.stderr["B31"], r.stderr["Br"]])
    scatter = np.std(estimates, axis=0, ddof=1)
    # against the mean reported stderr: Br's varies by 19% from draw to draw
    # (the Jacobian at each estimate), so the last draw's alone was 33% off
    # (measured, seeds 0-39; 0.82 of the tolerance). The sample std of 40
    # draws is known to 1/sqrt(78) = 11%: 0.4 is 3.5 sigma. Measured: 10% and
    # 10% (seeds 0-39); over ten blocks of 40 seeds at most 32% (Br); over
    # 400 draws 1.5% and 6.8%
    np.testing.assert_allclose(scatter, np.mean(reported, axis=0), rtol=0.4)


def test_unit_weights_scale_each_variable(noise):
    """Without sigmas each variable's noise is estimated: cov = (J^T S^-2 J)^-1."""
    data = synthetic(TRUTH, noise=noise, seed=2).drop_vars(["U_sigma", "phi_sigma"])
    r = granpde.fit(data, ["B31", "Br"], n=N_CELLS)
    assert not r.absolute_sigma
    assert r.weighting == {"U": "estimated", "phi": "estimated"}
    Jw = r.sensitivity
    J = {
        "U": interpolation_matrix(Y, np.linspace(-1, 1, N_CELLS + 1)) @ Jw.dU.T,
        "phi": interpolation_matrix(Y, -1 + (np.arange(N_CELLS) + 0.5) * 2 / N_CELLS)
        @ Jw.dphi.T,
    }
    A = np.concatenate([J[v] / r.scale[v] for v in ("U", "phi")])
    np.testing.assert_allclose(r.covariance.values, np.linalg.inv(A.T @ A), rtol=1e-6)
    # each scale is the rms residual over its share of the degrees of freedom
    H = A @ np.linalg.inv(A.T @ A) @ A.T
    lev = np.diag(H)
    for k, v in enumerate(("U", "phi")):
        rows = slice(k * Y.size, (k + 1) * Y.size)
        rss = float(np.sum((r.residuals[v] * r.scale[v]) ** 2))
        dof = Y.size - lev[rows].sum()
        assert r.dof_by_variable[v] == pytest.approx(dof, rel=1e-6)
        assert r.scale[v] == pytest.approx(np.sqrt(rss / dof), rel=1e-3)
    assert sum(r.dof_by_variable.values()) == pytest.approx(r.dof, rel=1e-9)
    # the estimated noise levels are those of the data (40 points: +-11%)
    assert r.scale["U"] == pytest.approx(noise[0], rel=0.35)
    assert r.scale["phi"] == pytest.approx(noise[1], rel=0.35)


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


def test_several_starts(noise):
    data = synthetic(TRUTH, noise=noise, seed=1)
    r = granpde.fit(data, ["B31", "Br"], n=N_CELLS, starts=3, seed=4)
    assert len(r.starts) == 3
    assert min(c for c, _ in r.starts) == pytest.approx(r.chi2, rel=1e-12)


def test_csv_and_netcdf_input(tmp_path, noise):
    data = synthetic(TRUTH, noise=noise, seed=5)
    csv = tmp_path / "piv.csv"
    data.to_dataframe().reset_index().to_csv(csv, index=False)
    nc = tmp_path / "dem.nc"
    data.to_netcdf(nc)
    ref = granpde.fit(data, ["B31", "Br"], n=N_CELLS)
    for path in (csv, nc, str(csv)):
        r = granpde.fit(path, ["B31", "Br"], n=N_CELLS)
        assert r.params.B31 == pytest.approx(ref.params.B31, rel=1e-10)
        assert r.stderr["Br"] == pytest.approx(ref.stderr["Br"], rel=1e-8)


def test_velocity_only(clean):
    r = granpde.fit(clean[["U"]], ["B31"], TRUTH.replace(B31=1.0), n=N_CELLS)
    assert r.vars == ["U"]
    assert r.params.B31 == pytest.approx(TRUTH.B31, rel=1e-9)


@pytest.mark.parametrize(
    ("change", "free", "match"),
    [
        (None, ["B31", "Bx"], "'Bx'"),
        ("y", ["B31"], "y=1.2"),
        ("none", ["B31"], "neither 'U' nor 'phi'"),
        ("sigma", ["B31"], "U_sigma=0"),
        ("nan", ["B31"], "phi is not finite at index 3"),
    ],
)
def test_bad_input_is_refused_clearly(clean, change, free, match):
    data = clean.copy(deep=True)
    if change == "y":
        data = data.assign_coords(y=np.where(data.y > 0.97, 1.2, data.y))
    elif change == "none":
        data = data.drop_vars(["U", "phi"])
    elif change == "sigma":
        data["U_sigma"] = ("y", np.where(np.arange(Y.size) == 7, 0.0, 0.1))
    elif change == "nan":
        data["phi"][3] = np.nan
    with pytest.raises(ValueError, match=match):
        granpde.fit(data, free, n=N_CELLS)


def test_bad_bounds_and_start_are_refused(clean):
    with pytest.raises(ValueError, match="not a free parameter"):
        granpde.fit(clean, ["B31"], bounds={"Br": (-5, 0)})
    with pytest.raises(ValueError, match=r"start B31=1 is outside"):
        granpde.fit(clean, ["B31"], bounds={"B31": (2, 3)})


def test_result_dataset_and_json(clean):
    r = granpde.fit(clean, ["B31", "Br"], n=N_CELLS)
    ds = r.to_dataset()
    for name in ("U", "U_fit", "U_residual", "phi_fit", "U_model", "phi_model"):
        assert name in ds
    assert ds["covariance"].dims == ("param", "param2")
    for name in ds.variables:
        if name in ("param", "param2"):
            continue
        assert "units" in ds[name].attrs, name
    np.testing.assert_allclose(ds["U_fit"], clean["U"], atol=1e-12)
    d = json.loads(r.to_json(), parse_constant=lambda c: pytest.fail(c))
    assert set(d["estimates"]) == {"B31", "Br"}


def test_cli_fit(tmp_path, noise, capsys):
    data = synthetic(TRUTH, noise=noise, seed=1)
    csv = tmp_path / "d.csv"
    data.to_dataframe().reset_index().to_csv(csv, index=False)
    out = tmp_path / "fit"
    argv = ["fit", str(csv), "--free", "B31,Br", "--n", str(N_CELLS), "--out", str(out)]
    assert main(argv) == 0
    d = json.loads((out / "fit.json").read_text(), parse_constant=pytest.fail)
    assert d["success"] and d["estimates"]["B31"] == pytest.approx(1.3, rel=0.05)
    assert xr.load_dataset(out / "fit.nc")["U_fit"].sizes["y"] == Y.size
    assert_cf_clean(out / "fit.nc")
    assert (out / "fit.png").stat().st_size > 0
    assert main(argv) == 2
    assert "exists" in capsys.readouterr().err
    bad = tmp_path / "bad"
    assert main(["fit", str(csv), "--free", "B31,nope", "--out", str(bad)]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["fit", str(tmp_path / "x.csv"), "--free", "B31"]) == 2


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


# -- the data checked as data (issue 24, item 13) ---------------------------------
def _profile(**columns) -> xr.Dataset:
    y = np.linspace(-1.0, 1.0, 11)
    U = 0.1 * (1.0 - y**2)
    values = {"U": U, "phi": np.full(y.size, 0.4), **columns}
    return xr.Dataset({k: ("y", v) for k, v in values.items()}, coords={"y": y})


def test_a_velocity_of_zero_everywhere_is_refused_as_data():
    # was "overflow in divide" and scipy's "Residuals are not finite"
    data = _profile(U=np.zeros(11))
    with pytest.raises(ValueError, match="data: U is 0 at every point"):
        granpde.fit(data, ["B31"], n=N_CELLS)


def test_a_sigma_below_round_off_is_refused_naming_it():
    # one U_sigma of 1e-300 gave six numpy warnings
    sigma = np.full(11, 1e-3)
    sigma[4] = 1e-300
    with pytest.raises(
        ValueError, match=r"U_sigma=1e-300 at index 4 \(y=-0.2\) is below"
    ):
        granpde.fit(_profile(U_sigma=sigma), ["B31"], n=N_CELLS)


def test_phi_outside_the_unit_interval_is_named():
    # phi data below 0 were accepted without a word
    phi = np.full(11, 0.4)
    phi[[2, 7]] = [-0.01, 1.2]
    with pytest.warns(
        FitWarning,
        match=r"phi is outside \[0, 1\] at 2 of 11 points, first at index 2 "
        r"\(y=-0.6, phi=-0.01\)",
    ):
        load_profile_data(_profile(phi=phi))


def test_a_folder_is_not_a_data_file(tmp_path, capsys):
    # `granpde fit .` said "data file '.' does not exist"
    with pytest.raises(IsADirectoryError, match="is a folder, not a file"):
        granpde.fit(tmp_path, ["B31"], n=N_CELLS)
    assert (
        main(["fit", str(tmp_path), "--free", "B31", "--out", str(tmp_path / "o")]) == 2
    )
    assert "is a folder, not a file" in capsys.readouterr().err


# --- moved from test_input_edges.py ---
@pytest.mark.parametrize("bad", [None, 3, {"B31": 1}])
def test_fit_free_must_be_names(bad):
    with pytest.raises(
        granpde.SettingsTypeError,
        match=r"^free=.* is not allowed: must be parameter names",
    ):
        granpde.fit(xr.Dataset(), bad)
