"""Calibration: granpde.fit on synthetic profiles, end to end: recovery,
error bars and their weights, starts, the options (checked as the settings'
fields are) and the command line.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr
from helpers.cf import assert_cf_clean
from helpers.fit import write_csv
from helpers.fit_data import N_CELLS, TRUTH, Y, synthetic

import granpde
from granpde import (
    FitWarning,
    Params,
    RelaxSettings,
    SteadySettings,
)
from granpde.analysis.fit import (
    MAX_STARTS,
)
from granpde.cli import main
from granpde.core.checks import SettingsTypeError
from granpde.core.errors import IgnoredOptionWarning, SettingsError
from granpde.io.netcdf import netcdf_bytes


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
    # the collocation model's Jacobian at the data's points
    J = {v: d for v, (_, d) in r.sensitivity.at(Y).items()}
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


def test_unit_weights_give_error_bars_of_the_right_size(noisy, reference):
    """No sigma columns: U's and phi's noise differ 18x and are estimated apart.

    Before, one chi2/dof for both made B31's stderr 11x too large (0.173 vs
    0.0156) and Br's 0.63x too small.
    """
    r = granpde.fit(noisy.drop_vars(["U_sigma", "phi_sigma"]), ["B31", "Br"], n=N_CELLS)
    assert r.weighting == {"U": "estimated", "phi": "estimated"}
    assert r.reweights >= 1
    for q in ("B31", "Br"):
        # a noise estimated from 40 residuals is known to 1/sqrt(2 * 38) = 11%:
        # measured 23.6% off for Br (2 sigma; fixed seed, so the same on every
        # machine while numpy's normal stream stays), 0.3 allowed
        assert r.stderr[q] == pytest.approx(reference.stderr[q], rel=0.3), q
        assert abs(getattr(r.params, q) - getattr(TRUTH, q)) < 3 * r.stderr[q]
    assert "noise of U estimated from the residuals" in str(r)


def test_phi_sigma_alone_keeps_U_in_the_fit(noisy, reference):
    """Before, U's sigma became 1: B31 = 3.6 +- 10.8 against a truth of 1.3."""
    r = granpde.fit(noisy.drop_vars("U_sigma"), ["B31", "Br"], n=N_CELLS)
    assert r.weighting == {"U": "estimated", "phi": "absolute"}
    assert r.scale["phi"] == 1.0
    assert r.scale["U"] == pytest.approx(0.01 * 0.0279, rel=0.35)
    assert r.stderr["B31"] == pytest.approx(reference.stderr["B31"], rel=0.3)
    assert abs(r.params.B31 - TRUTH.B31) < 3 * r.stderr["B31"]


def test_one_sigma_for_all_points_and_array_bounds(noisy, reference):
    data = noisy.assign(U_sigma=float(noisy["U_sigma"][0]), phi_sigma=0.005)
    r = granpde.fit(data, ["B31", "Br"], n=N_CELLS, bounds={"Br": np.array([-50, 0])})
    assert r.weighting == {"U": "absolute", "phi": "absolute"}
    assert r.stderr["B31"] == pytest.approx(reference.stderr["B31"], rel=1e-6)


def test_several_starts(noise):
    data = synthetic(TRUTH, noise=noise, seed=1)
    r = granpde.fit(data, ["B31", "Br"], n=N_CELLS, starts=3, seed=4)
    assert len(r.starts) == 3
    assert min(c for c, _ in r.starts) == pytest.approx(r.chi2, rel=1e-12)


def test_a_start_on_a_bound_is_retried(noisy):
    """alpha_deg from 0 stayed at 2e-10 (chi2 2e5), reported as converged."""
    with pytest.warns(FitWarning, match="a retry from alpha_deg"):
        r = granpde.fit(noisy, ["alpha_deg"], TRUTH.replace(alpha_deg=0.0), n=N_CELLS)
    assert r.success and r.at_bound == ()
    assert abs(r.params.alpha_deg - 20.0) < 3 * r.stderr["alpha_deg"]
    assert r.chi2 < 2 * r.dof


def test_velocity_only(clean):
    r = granpde.fit(clean[["U"]], ["B31"], TRUTH.replace(B31=1.0), n=N_CELLS)
    assert r.vars == ["U"]
    assert r.params.B31 == pytest.approx(TRUTH.B31, rel=1e-9)


def test_too_few_values_for_an_estimated_noise_are_refused(noisy):
    one = noisy.isel(y=[20]).drop_vars(["U_sigma", "phi_sigma"])
    with pytest.raises(ValueError, match="1 value.*of U for 2 free.*give U_sigma"):
        granpde.fit(one, ["B31", "Br"], n=N_CELLS)


def test_no_degrees_of_freedom_with_sigmas_is_explained(noisy):
    one = noisy.isel(y=[20])
    with pytest.warns(FitWarning, match="dof = 0.*error bars follow the given sigmas"):
        r = granpde.fit(one, ["B31", "Br"], n=N_CELLS)
    assert r.dof == 0
    assert all(math.isfinite(e) for e in r.stderr.values())


BAD_SETTINGS = [("n", 0), ("n", 3), ("n", -5), ("n", 2_000_000)] + [
    ("mobility", v) for v in (0.0, -1.0, math.nan)
]


@pytest.mark.parametrize(("name", "value"), BAD_SETTINGS)
def test_n_and_mobility_are_checked_like_relax_settings(noisy, name, value):
    # mobility is the finite-volume model's (the collocation refuses any)
    method = "finite-volume" if name == "mobility" else "collocation"
    with pytest.raises(SettingsError) as err:
        granpde.fit(noisy, ["B31"], method=method, **{name: value})
    assert err.value.name == name


def test_options_of_the_other_method_are_refused(noisy):
    # the collocation default has no mobility and takes SteadySettings; the
    # finite-volume model takes RelaxSettings: never silently ignored
    with pytest.raises(ValueError, match="mobility=2.0 does not apply"):
        granpde.fit(noisy, ["B31"], mobility=2.0)
    with pytest.raises(TypeError, match='pass method="finite-volume"'):
        granpde.fit(noisy, ["B31"], settings=RelaxSettings(n=32))
    with pytest.raises(TypeError, match="got a SteadySettings"):
        granpde.fit(noisy, ["B31"], settings=SteadySettings(), method="finite-volume")
    with pytest.raises(ValueError, match="method='spectral' unknown"):
        granpde.fit(noisy, ["B31"], method="spectral")
    # a relaxation method other than ptc is not used: a warning, not silence
    with pytest.warns(IgnoredOptionWarning, match="fit: settings.method='ros2'"):
        with pytest.raises(ValueError, match="starts=0"):
            granpde.fit(
                noisy,
                ["B31"],
                settings=RelaxSettings(method="ros2"),
                method="finite-volume",
                starts=0,
            )
    # a SteadySettings of the bvp method was fitted by collocation instead
    with pytest.raises(ValueError, match="fit: settings.method='bvp' does not"):
        granpde.fit(noisy, ["B31"], settings=SteadySettings(method="bvp"))


def test_the_output_names_the_fit_and_its_model(noisy, tmp_path):
    """The summary's first line and fit.nc's title name the model (the file
    was titled "granpde relaxed (steady) states", the default of a Dataset
    along y_face)."""
    r = granpde.fit(noisy, ["B31"], n=N_CELLS)
    assert str(r).splitlines()[0].startswith("fit of B31, collocation model (")
    path = tmp_path / "fit.nc"
    path.write_bytes(netcdf_bytes(r.to_dataset()))
    attrs = xr.load_dataset(path).attrs
    assert attrs["title"] == (
        "granpde fit of B31 to measured steady profiles (collocation model)"
    )
    assert_cf_clean(path)


def test_the_finite_volume_model_is_the_second_opinion(noisy):
    """method="finite-volume" fits the relaxation's steady state at n cells
    interpolated to the data: on the collocation model's noisy data (1 % of
    max U) the estimates differ from the default's by the finite-volume
    discretisation error at n = 128, far inside the error bars (measured
    B31 6.3e-4, Br 0.071 apart, 0.04 of their stderr 0.0156 and 1.90; the
    stderrs agree to 0.3 %): the bound 0.1 stderr leaves 2.5x."""
    r = granpde.fit(noisy, ["B31", "Br"], n=N_CELLS)
    fv = granpde.fit(noisy, ["B31", "Br"], n=N_CELLS, method="finite-volume")
    assert r.method == "collocation" and fv.method == "finite-volume"
    assert r.to_dict()["method"] == "collocation"
    assert fv.to_dataset().attrs["method"] == "finite-volume"
    for q in ("B31", "Br"):
        gap = abs(getattr(r.params, q) - getattr(fv.params, q))
        assert 0 < gap < 0.1 * r.stderr[q], (q, gap, r.stderr[q])
        assert fv.stderr[q] == pytest.approx(r.stderr[q], rel=0.05), q


@pytest.mark.parametrize("n", ["0", "3", "2000000"])
def test_cli_bad_n_exits_2_naming_it(tmp_path, noisy, capsys, n):
    path = write_csv(noisy, tmp_path / "d.csv")
    code = main(["fit", path, "--free", "B31", "--n", n, "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert f"n={n} is not allowed" in err and "\n" not in err


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"starts": 1_000_000}, ValueError, f"starts=1000000 .*\\[1, {MAX_STARTS}\\]"),
        ({"starts": 2.7}, TypeError, "starts=2.7 is not allowed: must be an integer"),
        ({"starts": "3"}, TypeError, "starts='3' is not allowed: must be an integer"),
        ({"starts": 0}, ValueError, "starts=0"),
        ({"rcond": math.nan}, ValueError, "rcond=nan"),
        ({"rcond": 2.0}, ValueError, r"rcond=2.0 .*\(0, 1\)"),
        ({"tol": 0.0}, ValueError, "tol=0.0"),
        ({"tol": math.nan}, ValueError, "tol=nan"),
        ({"tol": -1.0}, ValueError, "tol=-1.0"),
        ({"absolute_sigma": "no"}, TypeError, "absolute_sigma='no'"),
        ({"max_nfev": 0}, ValueError, "max_nfev=0"),
    ],
)
def test_bad_options_are_refused(noisy, options, error, match):
    with pytest.raises(error, match=match):
        granpde.fit(noisy, ["B31"], n=N_CELLS, **options)


def test_integral_numbers_are_accepted_as_starts(noisy):
    r = granpde.fit(noisy, ["B31"], n=N_CELLS, starts=np.int64(2), seed=np.int64(3))
    assert len(r.starts) == 2
    again = granpde.fit(noisy, ["B31"], n=N_CELLS, starts=2.0, seed=3)
    assert again.params.B31 == pytest.approx(r.params.B31, rel=1e-9)


def test_cli_too_many_starts_exit_2(tmp_path, noisy, capsys):
    path = write_csv(noisy, tmp_path / "d.csv")
    argv = ["fit", path, "--free", "B31", "--starts", "1000000", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert f"[1, {MAX_STARTS}]" in capsys.readouterr().err


def test_combination_of_names_that_are_not_free_is_refused(reference):
    with pytest.raises(ValueError, match=r"\['foo'\] not among the free"):
        reference.combination({"foo": 1.0})
    with pytest.raises(ValueError, match=r"\['B32'\] not among the free"):
        reference.combination({"B31": 1.0, "B32": 1.0})
    with pytest.raises(ValueError, match="must be a finite number"):
        reference.combination({"B31": math.nan})
    value, err = reference.combination({"B31": 2.0})
    assert err == pytest.approx(2 * reference.stderr["B31"], rel=1e-9)


def test_cli_integer_options_take_integral_floats(tmp_path, noisy, capsys):
    path = write_csv(noisy, tmp_path / "d.csv")
    out = tmp_path / "o"
    argv = ["fit", path, "--free", "B31", "--n", "1.28e2", "--starts", "2.0"]
    assert main([*argv, "--out", str(out)]) == 0
    assert '"n": 128' in (out / "fit.json").read_text()
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(["fit", path, "--free", "B31", "--starts", "2.7"])
    assert info.value.code == 2
    assert "'2.7' is not an integer" in capsys.readouterr().err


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


# the options of fit and fit_joint are checked as the settings' fields are
# (granpde.core.checks): a value of the wrong kind is a SettingsTypeError (a
# SettingsError and a TypeError), with the one message form, for every option
FIT_OPTIONS = ("n", "mobility", "starts", "seed", "max_nfev", "rcond", "tol")


@pytest.mark.parametrize("name", [*FIT_OPTIONS, "absolute_sigma"])
def test_an_option_of_the_wrong_kind_is_refused_as_a_settings_field_is(name):
    # mobility is the finite-volume model's (the collocation refuses any)
    method = "finite-volume" if name == "mobility" else "collocation"
    with pytest.raises(SettingsTypeError) as fit_err:
        # before any read
        granpde.fit("never-read.csv", ["B31"], method=method, **{name: "3"})
    assert isinstance(fit_err.value, TypeError)
    assert isinstance(fit_err.value, SettingsError)
    assert fit_err.value.name == name and fit_err.value.value == "3"
    assert str(fit_err.value).startswith(f"fit: {name}='3' is not allowed: must be ")
    # the form of a settings field's message, the same check
    with pytest.raises(SettingsTypeError) as field_err:
        RelaxSettings(n="3")
    assert str(field_err.value).startswith("RelaxSettings: n='3' is not allowed: ")


@pytest.mark.parametrize(
    ("name", "value", "allowed"),
    [
        ("starts", 0, "an integer in [1, 100]"),
        ("rcond", 1.0, "a real number in (0, 1)"),
        ("tol", math.inf, "a real number in (0, 1)"),
        ("max_nfev", 0, "an integer in [1, 1000000]"),
    ],
)
def test_an_option_out_of_range_is_a_settings_error_naming_the_range(
    name, value, allowed
):
    with pytest.raises(SettingsError) as err:
        granpde.fit("never-read.csv", ["B31"], **{name: value})
    assert not isinstance(err.value, TypeError)
    assert str(err.value) == f"fit: {name}={value!r} is not allowed: must be {allowed}"


# --- moved from test_input_edges.py ---
@pytest.mark.parametrize("bad", [None, 3, {"B31": 1}])
def test_fit_free_must_be_names(bad):
    with pytest.raises(
        granpde.SettingsTypeError,
        match=r"^free=.* is not allowed: must be parameter names",
    ):
        granpde.fit(xr.Dataset(), bad)


# --- moved from test_settings_spec.py ---


def test_fit_checks_its_settings_before_reading_data(tmp_path):
    missing = tmp_path / "none.nc"
    with pytest.raises(TypeError, match="SteadySettings, got dict"):
        granpde.fit(missing, "B31", settings={"n": 32})
    with pytest.raises(TypeError, match="RelaxSettings"):
        granpde.fit(missing, "B31", settings={"n": 32}, method="finite-volume")
    with pytest.raises(SettingsError, match="fit: mobility"):
        granpde.fit(
            missing,
            "B31",
            settings=RelaxSettings(n=32),
            mobility=-1.0,
            method="finite-volume",
        )


def test_cli_method_chooses_the_model(tmp_path, noisy, capsys):
    path = write_csv(noisy, tmp_path / "d.csv")
    for method in (None, "finite-volume"):
        out = tmp_path / f"o{method}"
        argv = ["fit", path, "--free", "B31", "--n", "64", "--out", str(out)]
        assert main(argv if method is None else [*argv, "--method", method]) == 0
        written = json.loads((out / "fit.json").read_text())
        assert written["method"] == (method or "collocation")
        assert xr.load_dataset(out / "fit.nc").attrs["method"] == written["method"]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["fit", path, "--free", "B31", "--method", "spectral"])
