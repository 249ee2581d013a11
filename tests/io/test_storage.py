"""storage.py: what a file's ``history`` records (issue 17, item 6)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from granpde import __version__
from granpde.cli import main
from granpde.io.files import recording_command, running_command
from granpde.io.netcdf import PYTHON_HISTORY, write_netcdf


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


def test_recording_command_nests_and_quotes():
    with recording_command(["run", "my scene.toml"]):
        assert running_command() == "run 'my scene.toml'"
        with recording_command(["steady"]):
            assert running_command() == "steady"
        assert running_command() == "run 'my scene.toml'"
    assert running_command() is None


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
