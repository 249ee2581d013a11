"""``granpde stability`` and ``granpde branch``: files, CF, exit statuses."""

from __future__ import annotations

import pytest
import xarray as xr
from test_netcdf_cf import assert_cf_clean

from granpde.cli import main
from granpde.storage import write_netcdf

pytestmark = pytest.mark.filterwarnings(
    "ignore:The ioos_sos checker is deprecated:DeprecationWarning"
)


def test_stability_cli_writes_cf_clean_files(tmp_path, capsys):
    out = tmp_path / "st"
    code = main(
        [
            "stability",
            "--n",
            "32",
            "--alpha_deg",
            "80",
            "--M2",
            "94",
            "--modes",
            "4",
            "--out",
            str(out),
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "relaxation time" in captured.out and "conserved-mass" in captured.out
    nc, png = out / "stability.nc", out / "stability.png"
    assert png.stat().st_size > 10_000
    assert_cf_clean(nc)
    with xr.open_dataset(nc) as ds:
        assert ds.sizes["mode"] == 4 and ds.attrs["alpha_deg"] == 80
        assert ds.attrs["n"] == 32
        assert float(ds["growth_rate"][0]) == pytest.approx(-0.594, abs=2e-3)
        assert "conserved-mass" in ds.attrs["excluded_mode"]
        assert ds.attrs["growth_rate_change_2n"] < 0.05


def test_stability_dataset_round_trip(tmp_path):
    from granpde import Params
    from granpde.stability import stability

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
    assert word in err and len(err.splitlines()) == 1
    assert not (out / "stability.nc").exists()


def test_stability_cli_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "st"
    out.mkdir()
    (out / "stability.nc").write_text("x")
    assert main(["stability", "--n", "16", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
