"""granpde.cli.exits: the exit statuses (the README's table is the code's),
and which error gives which: OS and input errors exit 2 (or 3) with one
line and no traceback, a closed pipe quietly."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import (
    GUARD,
    one_line,
    start_cli,
    write_scene,
)
from helpers import ROOT
from helpers.scenes import GRID_SCENE

import granpde
from granpde.cli import main


def test_the_readme_exit_table_is_the_one_of_the_code():
    """The README's table (included by the docs' command-line page) is
    ``granpde.cli.exits.EXIT_STATUSES``, each status one named constant."""

    from granpde.cli import exits

    readme = (ROOT / "README.md").read_text()
    start = "<!-- exit-statuses: granpde/cli/exits.py EXIT_STATUSES -->\n"
    table = readme.split(start, 1)[1].split("<!-- /exit-statuses -->", 1)[0]
    assert table == exits.exit_table()
    constants = {
        v
        for k, v in vars(exits).items()
        if k.startswith("EXIT_") and isinstance(v, int)
    }
    assert sorted(constants) == sorted(exits.EXIT_STATUSES)
    assert [exits.EXIT_HANGUP, exits.EXIT_INTERRUPTED, exits.EXIT_BROKEN_PIPE] == [
        128 + s for s in (signal.SIGHUP, signal.SIGINT, signal.SIGPIPE)
    ]
    assert exits.EXIT_TERMINATED == 128 + signal.SIGTERM


# -- 8. OS and input errors: exit 2 (or 3) with one line, no traceback -----------------
def _foreign_nc(tmp_path: Path) -> Path:
    path = tmp_path / "foreign.nc"
    xr.Dataset({"x": ("i", np.random.default_rng(0).random(5))}).to_netcdf(path)
    return path


def _no_phi_nc(tmp_path: Path) -> Path:
    ds = granpde.relax(n=16, keep_trajectory=False, progress=False)
    path = tmp_path / "nophi.nc"
    ds.drop_vars("phi").to_netcdf(path)
    return path


def _long_name_scene(tmp_path: Path) -> Path:
    return write_scene(tmp_path / "long.toml", f'name = "{"a" * 300}"\n')


def _huge_params_scene(tmp_path: Path) -> Path:
    return write_scene(tmp_path / "huge.toml", f"[params]\nS = {2**2000}\n")


def _huge_sweep_scene(tmp_path: Path) -> Path:
    return write_scene(tmp_path / "huges.toml", f"[sweep]\nS = [1, {2**2000}]\n")


def _grid_scene(tmp_path: Path) -> Path:
    return write_scene(tmp_path / "g.toml", GRID_SCENE)


def _a_file(tmp_path: Path) -> Path:
    path = tmp_path / "file"
    path.write_text("not a folder")
    return path


#: not writable, even for root: /proc refuses new files with ENOENT, /sys
#: with a PermissionError (EACCES for files, EPERM for folders)
UNWRITABLE = ("/proc", "/sys")
#: arguments (placeholders in capitals: files made in tmp_path, see MAKERS)
#: and a word the one line on stderr must contain
OS_AND_INPUT_ERRORS: dict[str, tuple[list[str], str]] = {}
MAKERS = {
    "GRID": _grid_scene,
    "FILE": _a_file,
    "LONG": _long_name_scene,
    "FOREIGN": _foreign_nc,
    "NOPHI": _no_phi_nc,
    "HUGE_PARAMS": _huge_params_scene,
    "HUGE_SWEEP": _huge_sweep_scene,
}


@pytest.mark.parametrize("case", list(OS_AND_INPUT_ERRORS))
def test_os_and_input_errors_exit_2_one_line(tmp_path, capsys, monkeypatch, case):
    template, word = OS_AND_INPUT_ERRORS[case]
    args = [str(MAKERS[a](tmp_path)) if a in MAKERS else a for a in template]
    capsys.readouterr()
    monkeypatch.chdir(tmp_path)  # default output folders stay in tmp_path
    assert main(args) == 2
    one_line(capsys.readouterr().err, word)


def test_broken_pipe_has_no_traceback():
    """``granpde steady | head -1``: the reader is gone when the summary comes."""
    # a process: a real closed pipe on its standard output
    proc = start_cli("steady")
    proc.stdout.close()  # before anything is written: every write hits EPIPE
    try:
        err = proc.stderr.read()
        proc.wait(GUARD)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert proc.returncode == 141  # 128 + SIGPIPE, as a shell pipeline reports


for _root in UNWRITABLE:
    OS_AND_INPUT_ERRORS.update(
        {
            f"steady{_root}": (["steady", "--out", f"{_root}/x.nc"], f"{_root}/x.nc"),
            f"relax{_root}": (["relax", "--out", f"{_root}/x.nc"], f"{_root}/x.nc"),
        }
    )
OS_AND_INPUT_ERRORS.update(
    {
        # a folder: mkdir in /sys is a PermissionError, even for root
        "sweep/sys": (
            ["sweep", "GRID", "--scheduler", "synchronous", "--out", "/sys/x"],
            "/sys/x",
        ),
        "stress/sys": (["stress", "--quick", "--out", "/sys/x"], "/sys/x"),
        "bench/sys": (["bench", "--quick", "--out", "/sys/x"], "/sys/x"),
        "sweep-out-file": (
            ["sweep", "GRID", "--scheduler", "synchronous", "--out", "FILE"],
            "file",
        ),
        "long-scene-name": (["run", "LONG"], "name"),
        "compare-foreign": (["compare", "FOREIGN"], "foreign.nc"),
        "compare-no-phi": (["compare", "NOPHI"], "phi"),
        "huge-int-params": (["run", "HUGE_PARAMS"], "params"),
        "huge-int-sweep": (["run", "HUGE_SWEEP"], "sweep.S"),
        "n-1e8": (["relax", "--n", "100000000"], "n="),
    }
)
