"""The granpde command line, run in-process through main().

``python -m granpde`` as a process (its exit statuses, one-line errors,
signals and pipes) is tested in test_faults.py, test_input_edges.py,
test_interrupts.py and test_disk.py.
"""

from __future__ import annotations

import pytest
import xarray as xr

from granpde import Params
from granpde.cli import main, make_parser


def test_steady_writes_netcdf_and_prints_summary(tmp_path, capsys):
    out = tmp_path / "s.nc"
    assert main(["steady", "--alpha_deg", "80", "--B31", "1.5", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "peak U" in text and "status=converged" in text and "mean phi" in text
    with xr.open_dataset(out) as ds:
        assert ds.attrs["alpha_deg"] == 80 and ds.attrs["B31"] == 1.5
        assert ds.U.attrs["units"] == "1"


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--Br", "10"], "Br"),
        (["--N", "1.2"], "N"),
        (["--alpha_deg", "95"], "alpha_deg"),
        (["--S", "0"], "S"),
        (["--G", "nan"], "G"),
    ],
)
def test_bad_value_exits_nonzero_names_parameter_writes_nothing(
    tmp_path, capsys, args, name
):
    out = tmp_path / "never.nc"
    for cmd in ("steady", "relax"):
        assert main([cmd, *args, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert name in err
        assert not out.exists()


def test_br_message_explains_the_sign(capsys):
    assert main(["steady", "--Br", "10"]) == 2
    assert "Br = -10" in capsys.readouterr().err


def test_relax_then_compare(tmp_path, capsys):
    r = tmp_path / "r.nc"
    s = tmp_path / "s.nc"
    assert main(["relax", "--n", "64", "--quiet", "--out", str(r)]) == 0
    assert main(["steady", "--out", str(s)]) == 0
    capsys.readouterr()
    assert main(["compare", str(r), str(s)]) == 0
    text = capsys.readouterr().out
    assert "diff_max_rel_U" in text and "diff_max_phi" in text
    # n = 64 is second-order accurate to about 2e-4
    value = float(text.split("diff_max_rel_U")[1].split()[0])
    assert 1e-5 < value < 1e-3


def test_relax_refuses_to_overwrite(tmp_path, capsys):
    r = tmp_path / "r.nc"
    r.write_bytes(b"keep")
    assert main(["relax", "--n", "32", "--quiet", "--out", str(r)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert r.read_bytes() == b"keep"
    assert main(["relax", "--n", "32", "--quiet", "--out", str(r), "--overwrite"]) == 0


def test_compare_missing_or_bad_file(tmp_path, capsys):
    assert main(["compare", str(tmp_path / "missing.nc")]) == 2
    assert "missing.nc" in capsys.readouterr().err
    bad = tmp_path / "bad.nc"
    bad.write_text("not netcdf")
    assert main(["compare", str(bad)]) == 2
    assert "bad.nc" in capsys.readouterr().err


def test_help_lists_every_parameter_with_default(capsys):
    with pytest.raises(SystemExit) as info:
        main(["steady", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    defaults = Params().as_dict()
    for name in defaults:
        assert f"--{name}" in text
    assert "default 0.68" in text  # phi_c


@pytest.mark.parametrize(
    ("args", "name", "value"),
    [
        (["branch", "--name", "G", "--stop", "3", "--points", "1e3"], "points", 1000),
        (
            ["branch", "--name", "G", "--stop", "3", "--max_points", "1e3"],
            "max_points",
            1000,
        ),
        (["branch", "--name", "G", "--stop", "3", "--n", "1e3"], "n", 1000),
        (
            ["branch", "--name", "G", "--stop", "3", "--stability_n", "1e3"],
            "stability_n",
            1000,
        ),
        (["stability", "--modes", "1e1"], "modes", 10),
        (["stability", "--modes", "12.0"], "modes", 12),
    ],
)
def test_every_integer_option_takes_integral_floats(args, name, value):
    # branch's and stability's options used type=int: "invalid int value:
    # '1e3'", where relax, steady and fit took it (one parser now)
    got = getattr(make_parser().parse_args(args), name)
    assert got == value and type(got) is int


@pytest.mark.parametrize("text", ["1.5", "1e400", "nan", "x"])
def test_integer_options_refuse_what_is_not_an_integer(capsys, text):
    with pytest.raises(SystemExit) as info:
        make_parser().parse_args(["stability", "--modes", text])
    assert info.value.code == 2
    assert "is not an integer" in capsys.readouterr().err
