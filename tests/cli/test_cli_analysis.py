"""``granpde stability`` and ``granpde branch``: files, CF, exit statuses."""

from __future__ import annotations

import pytest
import xarray as xr
from conftest import error_lines
from helpers.cf import assert_cf_clean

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


def test_stability_dataset_round_trip(tmp_path):
    from granpde import Params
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
