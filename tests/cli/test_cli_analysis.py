"""granpde.cli.analysis: ``granpde stability`` and ``granpde branch`` (files,
CF, exit statuses), ``granpde fit`` and ``granpde sensitivity`` (their output
folders checked before any work, locked, written as a set)."""

from __future__ import annotations

import json
import sys

import pytest
import xarray as xr
from conftest import (
    error_lines,
    held_lock,
    one_line,
    run_cli,
    start_cli,
)
from helpers.cf import assert_cf_clean
from helpers.fit_data import csv_data
from helpers.race_harness import dead_pid

from granpde import Params
from granpde.cli import main
from granpde.io.netcdf import write_netcdf

pytestmark = pytest.mark.filterwarnings(
    "ignore:The ioos_sos checker is deprecated:DeprecationWarning"
)


def _files(capsys, out, command: str, *args: str) -> str:
    """``granpde COMMAND ARGS --out OUT`` in-process: exit status 0, a figure
    COMMAND.png of more than 10 kB and a CF-clean COMMAND.nc; its stdout."""
    code = main([command, *args, "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert (out / f"{command}.png").stat().st_size > 10_000
    assert_cf_clean(out / f"{command}.nc")
    return captured.out


def test_stability_cli_writes_cf_clean_files(tmp_path, capsys):
    out = tmp_path / "st"
    args = ["--n", "32", "--alpha_deg", "80", "--M2", "94", "--modes", "4"]
    stdout = _files(capsys, out, "stability", *args)
    assert "relaxation time" in stdout and "conserved-mass" in stdout
    with xr.open_dataset(out / "stability.nc") as ds:
        assert ds.sizes["mode"] == 4 and ds.attrs["alpha_deg"] == 80
        assert ds.attrs["n"] == 32
        assert float(ds["growth_rate"][0]) == pytest.approx(-0.594, abs=2e-3)
        assert "conserved-mass" in ds.attrs["excluded_mode"]
        assert ds.attrs["growth_rate_change_2n"] < 0.05


def test_branch_cli_writes_cf_clean_files(tmp_path, capsys):
    out = tmp_path / "br"
    args = ["--name", "alpha_deg", "--stop", "40", "--method", "finite-volume"]
    args += ["--n", "32", "--stability_n", "32", "--points", "41"]
    stdout = _files(capsys, out, "branch", *args)
    assert "0 fold(s)" in stdout and "growth rate" in stdout
    with xr.open_dataset(out / "branch.nc") as ds:
        assert ds.attrs["parameter"] == "alpha_deg" and ds.attrs["n"] == 32
        assert ds["alpha_deg"].attrs["units"] == "degree"
        assert ds["alpha_deg"].values[-1] == 40
        assert (ds["growth_rate"] < 0).all()


def test_branch_cli_bad_input_exits_2(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["branch", "--name", "foo", "--stop", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "foo" in err and len(error_lines(err)) == 1
    assert not (out / "branch.nc").exists()


def test_sensitivity_cli_prints_the_error_estimates(tmp_path, capsys):
    """The collocation default's per-derivative error estimates are in the
    table (they were only in the file), relative to the derivative's max,
    "-" where it is 0 (dU/dN at alpha_deg = 0); the finite volume has none."""
    args = ["--names", "alpha_deg,N", "--n", "32", "--alpha_deg", "0"]
    stdout = _files(capsys, tmp_path / "c", "sensitivity", *args)
    head, *rows = stdout.splitlines()[1:4]
    assert head.endswith("est. error dU  est. error dphi"), stdout
    table = {r.split()[0]: r.split()[1:] for r in rows}
    with xr.open_dataset(tmp_path / "c" / "sensitivity.nc") as ds:
        # the names are param_label in the file (alpha_deg first)
        dU = ds["dU_dp"].isel(param=0)
        rel = float(ds["dU_dp_error"].isel(param=0) / abs(dU).max())
    assert float(table["alpha_deg"][2]) == pytest.approx(rel, rel=0.05)
    assert table["N"][2] == "-" and float(table["N"][3]) < 1e-6
    stdout = _files(
        capsys, tmp_path / "f", "sensitivity", *args, "--method", "finite-volume"
    )
    assert "est. error" not in stdout


def test_stability_dataset_round_trip(tmp_path):
    from granpde.analysis.linear_stability import stability

    ds = stability(Params(), n=16, modes=3)
    path = write_netcdf(ds, tmp_path / "s.nc")
    with xr.open_dataset(path) as back:
        back.load()
    xr.testing.assert_allclose(back, ds)


@pytest.mark.parametrize(
    "args, word",
    [(["--modes", "0"], "modes=0"), (["--n", "2"], "n=2"), (["--G", "-1"], "G")],
)
def test_stability_cli_bad_input_exits_2(tmp_path, capsys, args, word):
    out = tmp_path / "never"
    assert main(["stability", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert word in err and len(error_lines(err)) == 1
    assert not (out / "stability.nc").exists()


def test_stability_cli_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "st"
    out.mkdir()
    (out / "stability.nc").write_text("x")
    assert main(["stability", "--n", "16", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_stability_cli_lists_a_complex_pair_once(tmp_path, capsys):
    """Figure 5's hardest case has a complex pair at modes 5 and 6 (rate
    -56.3 +- 2.15i at n = 32): one row "5-6" with +-frequency, and the
    mobility column is named for what it is (it may pass 1: 1.058 here)."""
    argv = ["stability", "--alpha_deg", "80", "--M2", "94", "--modes", "8"]
    assert main([*argv, "--n", "32", "--out", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    assert "dln(rate)/dln(mobility)" in out and "share" not in out
    rows = [line.split() for line in out.splitlines() if line[:6].strip()[:1].isdigit()]
    labels = [r[0] for r in rows]
    assert labels == ["0", "1", "2", "3", "4", "5-6", "7"], out
    pair = rows[labels.index("5-6")]
    assert pair[2].startswith("+-") and float(pair[2][2:]) > 0
    assert "complex-conjugate pair" in out


# --- moved from test_disk.py ---
# -- 7. fit and sensitivity outputs: checked first, locked, written as a set -----------
def _never(*args, **kwargs):
    pytest.fail("the computation ran although the outputs were refused")


@pytest.mark.parametrize("command", ["fit", "sensitivity"])
def test_busy_output_folder_refused_before_work(tmp_path, capsys, monkeypatch, command):
    """Another run writing into the folder (its lock is held by a live
    process): refused with exit 2, with or without --overwrite, before any
    work; the lock file of a dead process locks nothing."""
    csv = csv_data(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", _never)
    monkeypatch.setattr(
        sys.modules["granpde.analysis.sensitivity"], "sensitivity", _never
    )
    args = {
        "fit": ["fit", str(csv), "--free", "B31", "--n", "64"],
        "sensitivity": ["sensitivity", "--n", "64"],
    }[command] + ["--out", str(out)]
    with held_lock(out, "fit") as holder:
        for extra in ([], ["--overwrite"]):
            assert main([*args, *extra]) == 2
            one_line(capsys.readouterr().err, "busy", f"fit process {holder}")
        assert sorted(p.name for p in out.iterdir()) == [".lock"]
    monkeypatch.undo()
    (out / ".lock").write_text(str(dead_pid()))
    assert main(args) == 0
    assert not (out / ".lock").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


@pytest.mark.slow
def test_two_fits_into_one_folder_do_not_mix(tmp_path):
    """Two fits a second apart into the same folder: the second is refused
    while the first runs, and the set on disk is the first one's."""
    import time

    csv = csv_data(tmp_path)
    out = tmp_path / "fit"
    args = ["fit", str(csv), "--free", "B31,Br", "--n", "128", "--out", str(out)]
    # a process: a second live writer holding the folder's lock
    first = start_cli(*args, "--starts", "3")
    deadline = time.monotonic() + 60
    while not (out / ".lock").exists():
        assert first.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    code, _, err = run_cli(*args, "--overwrite")
    assert code == 2, err
    one_line(err, "busy", str(first.pid))
    _, err1 = first.communicate(timeout=120)
    assert first.returncode == 0, err1
    d = json.loads((out / "fit.json").read_text())
    with xr.open_dataset(out / "fit.nc") as ds:
        assert ds.attrs["B31"] == pytest.approx(d["estimates"]["B31"], rel=1e-12)
    assert sorted(p.name for p in out.iterdir()) == ["fit.json", "fit.nc", "fit.png"]


def test_unwritable_out_refused_before_work(tmp_path, capsys, monkeypatch):
    csv = csv_data(tmp_path)
    (tmp_path / "afile").write_text("x")
    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", _never)
    bad = tmp_path / "afile" / "fit"  # under a file: cannot be created
    assert main(["fit", str(csv), "--free", "B31", "--out", str(bad)]) == 2
    one_line(capsys.readouterr().err, str(bad))


def test_existing_output_refused_before_work(tmp_path, capsys, monkeypatch):
    """One output of the set exists (``fit.nc`` only): refused before work,
    and nothing else is written."""
    csv = csv_data(tmp_path)
    out = tmp_path / "fit"
    out.mkdir()
    (out / "fit.nc").write_bytes(b"old")
    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", _never)
    assert main(["fit", str(csv), "--free", "B31", "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, "fit.nc", "exists")
    assert sorted(p.name for p in out.iterdir()) == ["fit.nc"]
