"""Every NetCDF file granpde writes is CF-1.11 clean (IOOS compliance-checker),
opens with the netCDF-C library and reads back as the Dataset that was written."""

from __future__ import annotations

import contextlib
import io
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import SYNC
from helpers.cf import assert_cf_clean

from granpde import Params, __version__, relax, solve_steady, sweep
from granpde.cli import main
from granpde.core.params import C_NORMAL, C_NORMAL_NAME
from granpde.io.command import recording_command, running_command
from granpde.io.netcdf import (
    FILE_ATTRS,
    PYTHON_HISTORY,
    VARIABLES,
    var_attrs,
    write_netcdf,
)
from granpde.io.rows import row_attrs
from granpde.studies.runner import run_scene
from granpde.studies.scene import load_scene

#: the netCDF-C library reads the files back (without it, this module skips)
netCDF4 = pytest.importorskip("netCDF4")

SCENE = """
name = "cf"
title = "CF check scene"
solvers = ["steady", "relax"]
[sweep]
"2M1+M2" = [3, 30]
[steady]
points = 21
[relax]
n = 32
[outputs]
trajectories = true
figure = false
"""

# a zipped [sweep] group (one dimension "B31,B32") and a [grid] dimension
SWEEP = """
name = "cfsweep"
solvers = ["steady", "relax"]
[sweep]
B31 = [1.0, 0.5]
B32 = [5.0, 1.0]
[grid]
G = [2.5]
[steady]
points = 21
[relax]
n = 32
"""


def _same(a, b) -> bool:
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def assert_round_trip(written: xr.Dataset, path: Path) -> xr.Dataset:
    """``xr.open_dataset`` gives back ``written``: values, dims, coordinates,
    dtypes and the attributes it had (units: the canonical ones)."""
    with xr.open_dataset(path) as back:
        back.load()
    xr.testing.assert_equal(back, written)
    assert set(back.coords) == set(written.coords)
    for name, var in written.variables.items():
        kinds = "OU" if var.dtype.kind in "OU" else var.dtype.kind  # strings
        assert back[name].dtype.kind in kinds, name
        for key, value in var.attrs.items():
            if key == "units" and name in VARIABLES:
                value = var_attrs(name)["units"]
            assert _same(back[name].attrs[key], value), (name, key)
    for key, value in written.attrs.items():
        if key not in FILE_ATTRS:  # about the file, renewed by each write
            assert _same(
                back.attrs[key], int(value) if isinstance(value, bool) else value
            )
    return back


@pytest.fixture(scope="module")
def cli_files(tmp_path_factory) -> Path:
    """One file of every kind, written by the command line (``main`` in this
    process: the files, not a process, are the point; the history records
    the command's own arguments, io/test_netcdf.py)."""
    root = tmp_path_factory.mktemp("cf")
    (root / "scene.toml").write_text(textwrap.dedent(SCENE))
    (root / "sweep.toml").write_text(textwrap.dedent(SWEEP))
    commands = [
        ["steady", "--out", "steady.nc"],
        ["relax", "--n", "32", "--quiet", "--out", "relax.nc"],
        ["run", "scene.toml", "--out", "run", "--quiet"],
        ["sweep", "sweep.toml", "--scheduler", "synchronous", "--out", "sweep",
         "--quiet"],
    ]  # fmt: skip
    with contextlib.chdir(root):
        for argv in commands:
            output = io.StringIO()
            with contextlib.redirect_stdout(output), contextlib.redirect_stderr(output):
                code = main(argv)
            assert code == 0, (argv, output.getvalue())
    return root


FILE_KINDS = {
    "steady --out": ["steady.nc"],
    "relax --out": ["relax.nc"],
    "run profiles": ["run/profiles.nc"],
    "run relaxed": ["run/relaxed.nc"],
    "run trajectories": ["run/trajectories/case-0.nc", "run/trajectories/case-1.nc"],
    "run cache": ["run/cache/*.nc"],
    "sweep": ["sweep/sweep.nc"],
    "sweep batches": ["sweep/batches/*.nc"],
}


#: kinds whose files differ only in their cases' values (one writer, one
#: layout): one of them is checked, as the checker takes about 1 s a file
SAME_LAYOUT = {"sweep batches"}


def _layout(path: Path) -> dict:
    """What the CF checker reads of a file, but for the values: each
    variable's dimensions, type and attributes (as stored, not decoded), and
    the names of the global attributes (``history`` has the time)."""
    with netCDF4.Dataset(path) as nc:
        variables = {
            name: (
                var.dimensions,
                str(var.dtype),
                {a: repr(var.getncattr(a)) for a in var.ncattrs()},
            )
            for name, var in nc.variables.items()
        }
        return {"variables": variables, "global": sorted(nc.ncattrs())}


def test_same_layout_sees_an_attribute_that_differs(tmp_path):
    # dimensions alone (the check before) took these two files as alike
    ds = xr.Dataset({"U": ("y", np.zeros(3), {"units": "1"})})
    ds.to_netcdf(tmp_path / "a.nc")
    ds["U"].attrs["units"] = "m s-1"
    ds.to_netcdf(tmp_path / "b.nc")
    assert _layout(tmp_path / "a.nc") != _layout(tmp_path / "b.nc")
    ds.attrs["title"] = "t"
    ds.to_netcdf(tmp_path / "c.nc")
    assert _layout(tmp_path / "b.nc")["global"] != _layout(tmp_path / "c.nc")["global"]


@pytest.mark.parametrize("kind", FILE_KINDS)
def test_cli_files_are_cf_clean(cli_files, kind):
    paths = [p for pattern in FILE_KINDS[kind] for p in sorted(cli_files.glob(pattern))]
    assert paths, f"no {kind} file written"
    if kind in SAME_LAYOUT:
        layout = _layout(paths[0])
        for path in paths[1:]:
            assert _layout(path) == layout, path
        paths = paths[:1]
    for path in paths:
        assert_cf_clean(path)


def test_cli_file_attributes(cli_files):
    with xr.open_dataset(cli_files / "steady.nc") as ds:
        assert ds.attrs[C_NORMAL_NAME] == Params().c_normal
        assert C_NORMAL not in ds.attrs and C_NORMAL in ds.attrs["comment"]
        assert ds.attrs["title"] == "granpde steady profiles"
        assert ds.attrs["history"].endswith(
            f"granpde {__version__} steady --out steady.nc"
        )
        assert Params.from_attrs(ds.attrs) == Params()
    with xr.open_dataset(cli_files / "run/profiles.nc") as ds:
        assert list(ds[C_NORMAL_NAME].values) == [3.0, 30.0]
        assert ds[C_NORMAL_NAME].attrs["long_name"] == C_NORMAL
        assert ds["case"].attrs["long_name"]
    with xr.open_dataset(cli_files / "sweep/sweep.nc") as ds:
        # the zipped dimension "B31,B32" is stored under a valid name, its string
        # labels as an auxiliary coordinate; the parameters are coordinates on it
        assert ds["phi"].dims == ("B31_B32", "G", "y")
        assert list(ds["B31_B32_label"].values) == ["1,5", "0.5,1"]
        assert list(ds["B31"].values) == [1.0, 0.5]
        assert set(ds["steady_status"].values.ravel()) == {"converged"}
        assert (
            ds["steady_wall_time"].attrs["units"]
            == row_attrs("steady_wall_time")["units"]
            == "s"
        )
        assert "sediment_thickness" in ds and "phi_rms" in ds
        assert "steady_settings" in ds.attrs and "cases_computed" in ds.attrs


def test_scene_round_trip_through_the_cache(cli_files):
    """Running the scene again reads every case from the cache the command
    line wrote; the files it rewrites read back as the Datasets it holds, with
    a title for their own kind (not the cached file's) and a longer history."""
    scene = load_scene(cli_files / "scene.toml")
    # overwrite: the outputs are replaced, the cases read from the cache
    result = run_scene(scene, cli_files / "run", echo=False, overwrite=True)
    assert {f.name for f in result.files} >= {"profiles.nc", "relaxed.nc"}
    steady = assert_round_trip(result.steady, cli_files / "run/profiles.nc")
    relaxed = assert_round_trip(result.relaxed, cli_files / "run/relaxed.nc")
    assert steady.attrs["title"] == "granpde steady profiles along the cases, scene cf"
    assert relaxed.attrs["title"].startswith("granpde relaxed (steady) states")
    with xr.open_dataset(cli_files / "run/trajectories/case-0.nc") as traj:
        assert traj.attrs["title"] == "granpde relaxation trajectory"
        assert len(traj.attrs["history"].splitlines()) == 2  # cache file, this run
    for path in result.files:
        if path.suffix == ".nc":
            assert_cf_clean(path)


def test_steady_and_trajectory_round_trip(tmp_path):
    st = solve_steady(Params(alpha_deg=80), y=np.linspace(-1, 1, 11))
    rx = relax(Params(), n=32, progress=False, max_frames=5)
    for ds, name in ((st, "steady.nc"), (rx, "trajectory.nc")):
        attrs = dict(ds.attrs)
        back = assert_round_trip(ds, write_netcdf(ds, tmp_path / name))
        assert ds.attrs == attrs  # the writer changed nothing in memory
        assert back.attrs["title"] == (
            "granpde steady profiles" if ds is st else "granpde relaxation trajectory"
        )
        assert_cf_clean(tmp_path / name)


def test_sweep_round_trip(tmp_path):
    ds = sweep(
        Params(),
        {"alpha_deg": [20, 80], "G": [2.5]},
        executor=SYNC,
        out_dir=tmp_path,
        points=11,
    )
    back = assert_round_trip(ds, tmp_path / "sweep.nc")
    assert back["alpha_deg"].attrs["units"] == "degree"
    assert_cf_clean(tmp_path / "sweep.nc")


def test_writer_encodes_missing_data_strings_and_flags(tmp_path):
    """NaN gets a _FillValue (missing data), complete variables none; object
    strings, booleans in attributes, invalid names and string coordinates are
    encoded the CF way."""
    ds = xr.Dataset(
        {
            "U": (("a,b", "y"), [[1.0, np.nan], [2.0, 3.0]]),
            "phi": (("a,b", "y"), [[0.1, 0.2], [0.3, 0.4]]),
            "steady_status": ("a,b", np.array(["converged", "node limit"], object)),
        },
        coords={"a,b": ["1,2", "3,4"], "y": ("y", [-1.0, 1.0])},
        attrs={"converged": True, "title": "my own title"},
    )
    path = write_netcdf(ds, tmp_path / "x.nc")
    assert_cf_clean(path)
    with netCDF4.Dataset(path) as nc:
        assert np.isnan(nc["U"].getncattr("_FillValue"))
        assert "_FillValue" not in nc["phi"].ncattrs()
        assert nc.getncattr("converged") == 1
        assert nc.getncattr("title") == "my own title"
        assert nc["a_b_label"].dimensions == ("a_b",)
    with xr.open_dataset(path) as back:
        assert np.isnan(back.U.values[0, 1]) and back.U.values[1, 1] == 3.0
        assert list(back.steady_status.values) == ["converged", "node limit"]
    assert list(ds.dims) == ["a,b", "y"] and ds.attrs["converged"] is True


def test_rewrite_appends_history_and_keeps_producer_title(tmp_path):
    ds = solve_steady(Params(), y=np.linspace(-1, 1, 5))
    first = write_netcdf(ds.assign_attrs(title="base case"), tmp_path / "a.nc")
    with xr.open_dataset(first) as read:
        second = write_netcdf(read, tmp_path / "b.nc")
    with xr.open_dataset(second) as back:
        assert back.attrs["title"] == "base case"
        assert len(back.attrs["history"].splitlines()) == 2


def test_invalid_attribute_name_is_refused(tmp_path):
    ds = xr.Dataset({"U": ("y", [1.0])}, coords={"y": [0.0]}, attrs={"2M1+M2": 3.0})
    with pytest.raises(ValueError, match=r"'2M1\+M2'"):
        write_netcdf(ds, tmp_path / "bad.nc")
    assert not (tmp_path / "bad.nc").exists()


# --- moved from test_storage.py ---


def _tiny() -> xr.Dataset:
    return xr.Dataset(
        {"phi": ("y", np.linspace(0.1, 0.5, 5))}, coords={"y": np.arange(5.0)}
    )


def _history(path) -> list[str]:
    with xr.open_dataset(path) as ds:
        return ds.attrs["history"].splitlines()


def test_history_is_the_callers_not_sys_argv(tmp_path, monkeypatch):
    """The history names what the caller says made the file; the interpreter's
    ``sys.argv`` (here pytest's, before the fix) never reaches it."""
    monkeypatch.setattr("sys.argv", ["granpde", "bogus", "--argv"])
    write_netcdf(_tiny(), tmp_path / "given.nc", history="make_figures.py --fast")
    write_netcdf(_tiny(), tmp_path / "plain.nc")
    (given,) = _history(tmp_path / "given.nc")
    (plain,) = _history(tmp_path / "plain.nc")
    assert given.endswith(f" granpde {__version__} make_figures.py --fast")
    assert plain.endswith(f" granpde {__version__} {PYTHON_HISTORY}")
    assert "bogus" not in given + plain


def test_in_process_cli_records_its_own_command_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["pytest", "-k", "something"])
    out = tmp_path / "steady.nc"
    assert main(["steady", "--out", str(out)]) == 0
    (line,) = _history(out)
    assert line.endswith(f"granpde {__version__} steady --out {out}")
    assert running_command() is None  # the context ends with the command


def test_explicit_history_wins_inside_a_command(tmp_path):
    with recording_command(["sweep", "s.toml"]):
        write_netcdf(_tiny(), tmp_path / "a.nc")
        write_netcdf(_tiny(), tmp_path / "b.nc", history="by hand")
    assert _history(tmp_path / "a.nc")[0].endswith(" sweep s.toml")
    assert _history(tmp_path / "b.nc")[0].endswith(" by hand")


@pytest.mark.parametrize("history", [None, "x"])
def test_history_appends_to_a_read_files_lines(tmp_path, history):
    first = tmp_path / "first.nc"
    write_netcdf(_tiny(), first, history="one")
    with xr.open_dataset(first) as ds:
        write_netcdf(ds.load(), tmp_path / "second.nc", history=history)
    lines = _history(tmp_path / "second.nc")
    assert len(lines) == 2 and lines[0].endswith(" one")
    assert lines[1].endswith(f" {history or PYTHON_HISTORY}")


def test_a_write_does_not_import_distributed(tmp_path, monkeypatch):
    """Until distributed is imported no client can exist: a write leaves it
    unimported (xarray's look for a client imported it, 0.25-0.33 s of a
    command's start) and leaves no trace in ``sys.modules``, also when the
    write fails; with distributed loaded the look goes on as before."""
    import sys

    from granpde.io import netcdf

    ds = solve_steady(Params(), y=np.linspace(-1, 1, 11))
    for name in [m for m in sys.modules if m.split(".")[0] == "distributed"]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.delitem(sys.modules, "dask.distributed", raising=False)
    assert_round_trip(ds, write_netcdf(ds, tmp_path / "a.nc"))
    assert "distributed" not in sys.modules and "dask.distributed" not in sys.modules
    with pytest.raises(RuntimeError, match="in the write"), netcdf._local_lock():
        assert sys.modules["dask.distributed"] is None  # the import fails
        msg = "in the write"
        raise RuntimeError(msg)
    assert "dask.distributed" not in sys.modules
    # distributed loaded: xarray's client check imports it as before
    monkeypatch.undo()
    import distributed  # noqa: F401

    with netcdf._local_lock():
        assert sys.modules["dask.distributed"] is not None
    assert_round_trip(ds, write_netcdf(ds, tmp_path / "c.nc"))
