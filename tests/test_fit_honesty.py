"""fit's error bars, bounds, options and data messages (issue 18: 1-4, 10-13, 16).

Each test here failed before the fix it checks.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import xarray as xr
from conftest import one_line, warns_each
from helpers.fit_data import N_CELLS, TRUTH, UNDET, synthetic
from scipy import sparse

import granpde
from granpde import FitWarning, Params
from granpde.analysis.fit import (
    MAX_DATA_ROWS,
    MAX_STARTS,
    interpolation_matrix,
    load_profile_data,
)
from granpde.cli import main
from granpde.settings.specs import SettingsError


@pytest.fixture(scope="module")
def noise():
    U_max = float(synthetic(TRUTH)["U"].max())
    return (0.01 * U_max, 0.005)


@pytest.fixture(scope="module")
def noisy(noise):
    """Noisy data with sigma columns (seed 1)."""
    return synthetic(TRUTH, noise=noise, seed=1)


@pytest.fixture(scope="module")
def reference(noisy):
    """The fit with absolute sigmas, the yardstick of the other weightings."""
    return granpde.fit(noisy, ["B31", "Br"], n=N_CELLS)


def write_csv(ds: xr.Dataset, path, rename=None) -> str:
    frame = ds.to_dataframe().reset_index()
    if rename:
        frame = frame.rename(columns=rename)
    frame.to_csv(path, index=False)
    return str(path)


# -- 1: weights per variable -----------------------------------------------------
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


@pytest.mark.parametrize("names", [("U_err", "phi_err"), ("U_std", "sigma_phi")])
def test_common_sigma_column_names_are_read(tmp_path, noisy, reference, names):
    rename = {"U_sigma": names[0], "phi_sigma": names[1]}
    r = granpde.fit(write_csv(noisy, tmp_path / "d.csv", rename), "B31,Br", n=N_CELLS)
    assert r.weighting == {"U": "absolute", "phi": "absolute"}
    assert r.stderr["B31"] == pytest.approx(reference.stderr["B31"], rel=1e-6)


def test_two_sigma_columns_for_one_variable_are_refused(noisy):
    data = noisy.assign(U_err=noisy["U_sigma"])
    with pytest.raises(ValueError, match="U_sigma and U_err both give the sigma of U"):
        granpde.fit(data, ["B31"], n=N_CELLS)


def test_phi_sigma_alone_keeps_U_in_the_fit(noisy, reference):
    """Before, U's sigma became 1: B31 = 3.6 +- 10.8 against a truth of 1.3."""
    r = granpde.fit(noisy.drop_vars("U_sigma"), ["B31", "Br"], n=N_CELLS)
    assert r.weighting == {"U": "estimated", "phi": "absolute"}
    assert r.scale["phi"] == 1.0
    assert r.scale["U"] == pytest.approx(0.01 * 0.0279, rel=0.35)
    assert r.stderr["B31"] == pytest.approx(reference.stderr["B31"], rel=0.3)
    assert abs(r.params.B31 - TRUTH.B31) < 3 * r.stderr["B31"]


def test_a_duplicated_csv_column_is_refused(tmp_path, noisy):
    path = tmp_path / "dup.csv"
    frame = noisy.to_dataframe().reset_index()[["y", "U", "phi", "U_sigma"]]
    lines = [f"{a},{b},{c},{b},{d}" for a, b, c, d in frame.itertuples(index=False)]
    path.write_text("y,U,phi,U,U_sigma\n" + "\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"dup.csv.*\['U'\] appear more than once"):
        granpde.fit(path, ["B31"], n=N_CELLS)


def test_an_unread_error_column_is_named(tmp_path, noisy):
    path = write_csv(
        noisy.drop_vars("U_sigma"), tmp_path / "d.csv", {"phi_sigma": "dphi"}
    )
    with pytest.warns(FitWarning, match="dphi not read"):
        load_profile_data(path)


# -- 2: both tails of chi2 -------------------------------------------------------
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


# -- 3: bounds ---------------------------------------------------------------------
def test_a_start_on_a_bound_is_retried(noisy):
    """alpha_deg from 0 stayed at 2e-10 (chi2 2e5), reported as converged."""
    with pytest.warns(FitWarning, match="a retry from alpha_deg"):
        r = granpde.fit(noisy, ["alpha_deg"], TRUTH.replace(alpha_deg=0.0), n=N_CELLS)
    assert r.success and r.at_bound == ()
    assert abs(r.params.alpha_deg - 20.0) < 3 * r.stderr["alpha_deg"]
    assert r.chi2 < 2 * r.dof


def test_closeness_to_a_bound_is_relative_to_the_scale(noisy):
    """k from 10000 ends at k = 1e-9, strictly inside [0, inf): at its bound."""
    start = Params(k=10_000.0)  # B31 and Br held at wrong values: k -> 0 is best
    with warns_each(
        FitWarning,
        r"k stopped at a bound .*also after \d retries",
        f"^k = .* {UNDET}",
        r"chi2 of U .*too large",
    ):
        r = granpde.fit(noisy, ["k"], start, n=N_CELLS)
    assert 0 < r.params.k < 1e-3
    assert r.at_bound == ("k",)
    assert "converged at a bound" in str(r)
    assert len(r.starts) > 1


# -- 4: no degrees of freedom ----------------------------------------------------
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


# -- 10, 16: options ---------------------------------------------------------------
BAD_SETTINGS = [("n", 0), ("n", 3), ("n", -5), ("n", 2_000_000)] + [
    ("mobility", v) for v in (0.0, -1.0, math.nan)
]


@pytest.mark.parametrize(("name", "value"), BAD_SETTINGS)
def test_n_and_mobility_are_checked_like_relax_settings(noisy, name, value):
    with pytest.raises(SettingsError) as err:
        granpde.fit(noisy, ["B31"], **{name: value})
    assert err.value.name == name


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


# -- 11: data size -------------------------------------------------------------------
def test_interpolation_matrix_is_sparse():
    y = np.linspace(-1, 1, 1001)
    nodes = np.linspace(-1, 1, 65)
    W = interpolation_matrix(y, nodes)
    assert sparse.issparse(W) and W.nnz <= 2 * y.size
    f = np.sin(3 * nodes)
    np.testing.assert_allclose(W @ f, np.interp(y, nodes, f), atol=1e-14)


def test_too_many_rows_are_refused():
    y = np.linspace(-1, 1, MAX_DATA_ROWS + 1)
    data = xr.Dataset({"U": ("y", np.zeros_like(y))}, coords={"y": y})
    with pytest.raises(ValueError, match=f"{MAX_DATA_ROWS + 1} points exceed"):
        load_profile_data(data)


# -- 12: data-file messages ----------------------------------------------------------
def test_a_text_cell_is_named(tmp_path, noisy):
    path = tmp_path / "text.csv"
    frame = noisy.to_dataframe().reset_index().astype(object)
    frame.loc[5, "U"] = "abc"
    frame.to_csv(path, index=False)
    with pytest.raises(ValueError, match=r"text.csv': column 'U', data row 6: 'abc'"):
        granpde.fit(path, ["B31"], n=N_CELLS)


def test_columns_found_are_listed(tmp_path, noisy):
    path = write_csv(noisy[["U", "phi"]], tmp_path / "c.csv", {"U": "u", "phi": "Phi"})
    with pytest.raises(ValueError, match=r"c.csv': has neither .*\['Phi', 'u', 'y'\]"):
        granpde.fit(path, ["B31"], n=N_CELLS)


def test_a_relax_trajectory_or_sensitivity_file_is_not_data(tmp_path):
    traj = granpde.relax(Params(), n=16, method="ptc", progress=False)
    traj.to_netcdf(tmp_path / "traj.nc")
    sens = granpde.sensitivity(Params(), ["B31"], n=16)
    sens.to_netcdf(tmp_path / "sens.nc")
    for name in ("traj.nc", "sens.nc"):
        with pytest.raises(
            ValueError, match=f"{name}': U has dimensions .*1-D along y"
        ):
            granpde.fit(tmp_path / name, ["B31"], n=N_CELLS)


def test_a_junk_netcdf_file_gives_one_line(tmp_path):
    path = tmp_path / "junk.nc"
    path.write_bytes(b"hello world" * 10)
    with pytest.raises(ValueError, match="junk.nc' is not a readable NetCDF") as err:
        granpde.fit(path, ["B31"], n=N_CELLS)
    assert "\n" not in str(err.value) and "http" not in str(err.value)


# -- 13: bounds ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("B31:nan:3", "NaN is not a bound"),
        ("B31:5:1", "LOW 5 must be below HIGH 1"),
        ("B31:0:3,B31:1:2", "'B31' is given twice"),
    ],
)
def test_cli_bounds_are_checked(tmp_path, capsys, monkeypatch, text, match):
    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", _never_fit)
    argv = ["fit", "d.csv", "--free", "B31", "--bounds", text]
    assert main([*argv, "--out", str(tmp_path / "fit")]) == 2
    one_line(capsys.readouterr().err, match)


def _never_fit(*args, **kwargs):
    pytest.fail("fit ran although its --bounds were bad")


@pytest.mark.parametrize(
    ("bounds", "error", "match"),
    [
        ({"B31": (2,)}, ValueError, r"B31=\(2,\) has 1 value"),
        ({"B31": (math.nan, 3)}, ValueError, "B31 low is NaN"),
        ({"B31": (5, 1)}, ValueError, "B31 low 5 is not below high 1"),
        ({"B31": "0:3"}, TypeError, "must be a pair"),
        ([("B31", (0, 3))], TypeError, "bounds must be a mapping"),
    ],
)
def test_python_bounds_are_checked(noisy, bounds, error, match):
    with pytest.raises(error, match=match):
        granpde.fit(noisy, ["B31"], n=N_CELLS, bounds=bounds)


def test_cli_bounds_still_work(tmp_path, capsys, monkeypatch):
    """Open ends and inf reach fit as they were given."""
    seen = {}

    def record(data, free, start, *, bounds, **kwargs):
        seen.update(bounds)
        msg = "recorded"
        raise ValueError(msg)  # stop here: the bounds are the point

    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", record)
    argv = ["fit", "d.csv", "--free", "Br,B31", "--bounds", "Br:-50:,B31::inf"]
    assert main([*argv, "--out", str(tmp_path / "fit")]) == 2
    one_line(capsys.readouterr().err, "recorded")
    assert seen == {"Br": (-50.0, None), "B31": (None, math.inf)}


def test_one_sigma_for_all_points_and_array_bounds(noisy, reference):
    data = noisy.assign(U_sigma=float(noisy["U_sigma"][0]), phi_sigma=0.005)
    r = granpde.fit(data, ["B31", "Br"], n=N_CELLS, bounds={"Br": np.array([-50, 0])})
    assert r.weighting == {"U": "absolute", "phi": "absolute"}
    assert r.stderr["B31"] == pytest.approx(reference.stderr["B31"], rel=1e-6)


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


def test_noise_free_steady_data_say_the_noise_is_the_discretisation_mismatch():
    """Profiles of solve_steady (no noise) fitted with the finite-volume model:
    the "noise" estimated from the residuals is the mismatch of the two
    discretisations (measured 1.9e-5 and 2.1e-5 of max U, max phi at n = 256),
    and the summary says so instead of a chi2 that equals its dof."""
    data = granpde.solve_steady(Params(B31=1.3), y=np.linspace(-1, 1, 41))
    with pytest.warns(granpde.FitWarning, match="mismatch of the discretisations"):
        r = granpde.fit(data[["U", "phi"]], ["B31"])
    mismatch = [t for t in r.notes if "mismatch of the discretisations" in t]
    assert len(mismatch) == 2 and "noise of U" in mismatch[0]
    text = str(r)
    assert "chi2 = dof = 40 by that estimate" in text  # U: 41 values, 1 parameter
    assert "for 40 dof" not in text


def test_noisy_data_have_no_mismatch_note(noisy):
    r = granpde.fit(noisy.drop_vars(["U_sigma", "phi_sigma"]), ["B31", "Br"], n=N_CELLS)
    assert not [t for t in r.notes if "mismatch" in t]
