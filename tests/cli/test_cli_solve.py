"""granpde.cli.solve: ``granpde steady``, ``granpde relax`` and ``granpde
compare``, in-process through main() and as processes: their files and
summaries, the checks of ``--out`` and ``--initial`` (writers racing for
one file), their one-line errors and Ctrl-C."""

from __future__ import annotations

import sys

import pytest
import xarray as xr
from conftest import (
    error_lines,
    interrupt_when,
    one_line,
    run_cli,
    start_cli,
)

import granpde
from granpde import Params
from granpde.cli import main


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


# -- issue 24, item 2: writers racing for one --out file -------------------------------
def _steady_at_barrier(barrier, argv, out, err) -> None:
    import os

    sys.stdout, sys.stderr = open(out, "w"), open(err, "w")  # noqa: SIM115
    barrier.wait()
    code = main(argv)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def test_six_concurrent_steady_runs_one_file_one_writer(tmp_path):
    """Six ``granpde steady --alpha_deg 10i --out same/s.nc`` started at once
    (forked at a barrier): each passes the early check before any has
    written, so the last step decides. Exactly one exits 0 and says "wrote";
    the others exit 2 saying the file exists; the file is the winner's (on
    d2b46ae all six exited 0)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    barrier = ctx.Barrier(6)
    target = tmp_path / "same" / "s.nc"
    procs = []
    for i in range(1, 7):
        argv = ["steady", "--alpha_deg", str(10 * i), "--out", str(target)]
        files = (tmp_path / f"out{i}", tmp_path / f"err{i}")
        proc = ctx.Process(target=_steady_at_barrier, args=(barrier, argv, *files))
        proc.start()
        procs.append((i, proc))
    codes = {}
    for i, proc in procs:
        proc.join(120)
        codes[i] = proc.exitcode
    winners = [i for i, code in codes.items() if code == 0]
    assert len(winners) == 1, codes
    assert sorted(codes.values()) == [0, 2, 2, 2, 2, 2], codes
    (won,) = winners
    assert f"wrote {target}" in (tmp_path / f"out{won}").read_text()
    for i in codes:
        if i != won:
            err = (tmp_path / f"err{i}").read_text()
            assert "exists" in err and len(err.strip().splitlines()) == 1, err
            assert "wrote" not in (tmp_path / f"out{i}").read_text()
    with xr.open_dataset(target) as ds:
        assert ds.attrs["alpha_deg"] == 10 * won
    assert [p.name for p in target.parent.iterdir()] == ["s.nc"]  # no temporary


def test_dangling_symlink_out_is_an_existing_file(tmp_path, capsys):
    link = tmp_path / "s.nc"
    link.symlink_to(tmp_path / "elsewhere.nc")
    assert main(["steady", "--out", str(link)]) == 2
    assert "exists" in capsys.readouterr().err
    assert link.is_symlink() and not (tmp_path / "elsewhere.nc").exists()


def test_failed_relax_with_overwrite_keeps_the_old_file(tmp_path, capsys):
    """A relaxation that fails with --overwrite leaves the good old file as it
    was (on d2b46ae it was replaced by the failure's one frame); its frames go
    beside it, marked with the outcome, and the line says where."""
    r = tmp_path / "r.nc"
    assert main(["relax", "--n", "32", "--quiet", "--out", str(r)]) == 0
    old = r.read_bytes()
    argv = ["relax", "--n", "32", "--quiet", "--t_max", "1e-3", "--overwrite"]
    assert main([*argv, "--out", str(r)]) == 1
    assert "r.partial.nc" in capsys.readouterr().err
    assert r.read_bytes() == old
    with xr.open_dataset(tmp_path / "r.partial.nc") as ds:
        assert ds.attrs["status"] == "residual stall"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.nc", "r.partial.nc"]


def test_overwrite_message_fits_the_caller(tmp_path, capsys):
    out = tmp_path / "s.nc"
    assert main(["steady", "--out", str(out)]) == 0
    assert main(["steady", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "exists; pass --overwrite" in err and "overwrite=True" not in err
    with pytest.raises(FileExistsError, match=r"pass overwrite=True$"):
        granpde.relax(Params(), n=16, out=out)


def _steps(text: str) -> int:
    return int(text.split(" steps,")[0].rsplit(" ", 1)[1])


def test_relax_and_steady_start_from_a_file(tmp_path, capsys):
    """--initial: a trajectory's last frame (also of a run that stopped early)
    or a steady file; a restart takes fewer steps than the uniform start."""
    steady, traj = str(tmp_path / "s.nc"), str(tmp_path / "r.nc")
    assert main(["steady", "--out", steady]) == 0
    fresh = ["relax", "--n", "32", "--quiet"]
    assert main(fresh) == 0
    cold = _steps(capsys.readouterr().out)
    # a run stopped by t_max is stored (status residual stall) and restarts
    assert main([*fresh, "--t_max", "0.5", "--out", traj]) == 1
    capsys.readouterr()
    with xr.open_dataset(traj) as ds:
        assert ds.attrs["status"] == "residual stall"
    assert main([*fresh, "--initial", traj]) == 0
    restarted = _steps(capsys.readouterr().out)
    assert main([*fresh, "--initial", steady]) == 0
    from_steady = _steps(capsys.readouterr().out)
    assert from_steady < restarted < cold, (from_steady, restarted, cold)
    assert main(["steady", "--alpha_deg", "25", "--initial", steady]) == 0
    assert "status=converged" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("command", "make", "words"),
    [
        ("relax", None, "does not exist"),
        ("steady", "trajectory", "is a relaxation trajectory"),
        ("relax", "foreign", "lacks U and phi"),
    ],
)
def test_bad_initial_files_exit_2(tmp_path, capsys, command, make, words):
    path = tmp_path / "x.nc"
    if make == "trajectory":
        assert main(["relax", "--n", "16", "--quiet", "--out", str(path)]) == 0
    elif make == "foreign":
        xr.Dataset({"T": ("x", [1.0, 2.0])}).to_netcdf(path)
    capsys.readouterr()
    assert main([command, "--initial", str(path)]) == 2
    err = capsys.readouterr().err
    assert "--initial file" in err and words in err and len(error_lines(err)) == 1


def test_refused_last_step_names_the_file_once(tmp_path, monkeypatch, capsys):
    """The last step's refusal (another writer took the name while this one
    wrote, as when two relax --out r.nc race) is one line naming the file
    once (before: "s.nc: output file 's.nc' exists; ...")."""
    import granpde.io.atomic
    from granpde.cli import main

    out = tmp_path / "s.nc"
    real_place = granpde.io.atomic.place  # write_atomic calls it there

    def another_writer_first(staged, path, overwrite):
        out.write_bytes(b"theirs")  # made between the check and the last step
        return real_place(staged, path, overwrite)

    monkeypatch.setattr(granpde.io.atomic, "place", another_writer_first)
    assert main(["steady", "--out", str(out)]) == 2
    line = capsys.readouterr().err.strip()
    assert line.count("s.nc") == 1 and "--overwrite" in line, line
    assert out.read_bytes() == b"theirs"


# --- moved from test_input_edges.py ---
def test_pypde_method_refused_by_cli_exit_2(capsys):
    assert main(["relax", "--n", "16", "--method", "py-pde:milstein"]) == 2
    one_line(capsys.readouterr().err, "method='py-pde:milstein'", "euler")


@pytest.mark.slow
def test_pypde_implicit_step_failure_exits_1():
    code, _, err = run_cli("relax", "--n", "16", "--method", "py-pde:crank-nicolson")
    assert code == 1
    one_line(err, "numerical failure", "implicit step")


# --- moved from test_faults.py ---
# -- 1. Ctrl-C is an interruption, not a numerical failure -----------------------------
def test_ctrl_c_relax_cli_exits_130_file_marked_interrupted(tmp_path):
    out = tmp_path / "int.nc"
    # a process: a real SIGINT while the compiled relaxation runs
    proc = start_cli(
        "relax", "--n", "16384", "--G", "10", "--rtol", "1e-6",
        "--flush_interval", "0", "--quiet", "--out", str(out),
    )  # fmt: skip
    code, _, err = interrupt_when(proc, out.exists, "the first flush")
    assert code == 130
    one_line(err, "interrupted")
    assert "t_max" not in err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "interrupted"
        assert int(ds.attrs["converged"]) == 0
        assert "t_max" not in str(ds.attrs.get("failure", ""))
        assert ds.sizes["t"] >= 1


# -- 5. --compare does not sink a good run ---------------------------------------------
def test_relax_compare_does_not_sink_good_run(tmp_path, capsys):
    out = tmp_path / "cmp.nc"
    args = ["relax", "--compare", "--Br=-1e4", "--S", "5000", "--quiet"]
    code = main([*args, "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "peak U" in captured.out and "vs steady" in captured.out
    assert main(["compare", str(out)]) == 0
    assert "diff_max_rel_U" in capsys.readouterr().out


# -- 6. frame and flush options checked before any work --------------------------------
@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("frames_per_decade", "1e17"),
        ("frames_per_decade", "0.001"),
        ("flush_interval", "nan"),
        ("flush_interval", "-1"),
    ],
)
def test_bad_frame_and_flush_options_exit_2(tmp_path, capsys, option, value):
    out = tmp_path / "never.nc"
    assert main(["relax", f"--{option}", value, "--out", str(out)]) == 2
    line = one_line(capsys.readouterr().err, option)
    assert "must be" in line
    assert not out.exists()
