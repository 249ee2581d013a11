"""granpde.analysis.fit.data: the profiles a fit reads (Dataset, NetCDF,
CSV), their sigma columns, and the messages of bad data.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from helpers.fit import write_csv
from helpers.fit_data import N_CELLS, TRUTH, Y, synthetic

import granpde
from granpde import FitWarning, Params
from granpde.analysis.fit import (
    MAX_DATA_ROWS,
    load_profile_data,
)
from granpde.cli import main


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


def test_too_many_rows_are_refused():
    y = np.linspace(-1, 1, MAX_DATA_ROWS + 1)
    data = xr.Dataset({"U": ("y", np.zeros_like(y))}, coords={"y": y})
    with pytest.raises(ValueError, match=f"{MAX_DATA_ROWS + 1} points exceed"):
        load_profile_data(data)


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
