"""The granpde command line, run in-process through main().

``python -m granpde`` as a process (its exit statuses, one-line errors,
signals and pipes) is tested here too (the tests moved from test_faults.py,
test_input_edges.py and test_disk.py), in io/test_files.py (full disks) and in
core/test_interrupt.py.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import (
    GUARD,
    cli_env,
    error_lines,
    held_lock,
    interrupt_when,
    one_line,
    run_cli,
    run_process,
    start_cli,
    write_scene,
)
from helpers import ROOT
from helpers.fit_data import csv_data
from helpers.race_harness import dead_pid
from helpers.scenes import GRID_SCENE

import granpde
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


# -- issue 24, item 2: writers racing for one --out file -------------------------------
def _steady_at_barrier(barrier, argv, out, err) -> None:
    import os
    import sys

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


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"granpde {granpde.__version__}"


def test_option_prefixes_are_refused(capsys):
    """--alpha is not --alpha_deg (Python refuses alpha= too)."""
    with pytest.raises(SystemExit) as exit_:
        main(["steady", "--alpha", "80"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments: --alpha 80" in err
    for command in ("run", "sweep", "relax", "fit", "branch"):
        parser = make_parser()._subparsers._group_actions[0].choices[command]
        assert parser.allow_abbrev is False, command


def test_overwrite_message_fits_the_caller(tmp_path, capsys):
    out = tmp_path / "s.nc"
    assert main(["steady", "--out", str(out)]) == 0
    assert main(["steady", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "exists; pass --overwrite" in err and "overwrite=True" not in err
    with pytest.raises(FileExistsError, match=r"pass overwrite=True$"):
        granpde.relax(Params(), n=16, out=out)


def test_help_names_the_folders_that_are_written(capsys):
    """run's and sweep's --out help state runner.default_out_dir's rule."""
    from granpde.cli import OUT_DIR_RULE
    from granpde.studies.runner import default_out_dir
    from granpde.studies.scene import load_scene

    sub = make_parser()._subparsers._group_actions[0].choices
    helps = {
        c: next(a.help for a in sub[c]._actions if "--out" in a.option_strings)
        for c in ("run", "sweep")
    }
    assert OUT_DIR_RULE.format(name="<scene name>") in helps["run"]
    assert OUT_DIR_RULE.format(name="<scene name>-sweep") in helps["sweep"]
    # the rule, applied: packaged scenes under runs/out, files beside themselves
    assert default_out_dir(load_scene("fig2")).as_posix() == "runs/out/fig2"
    scene = load_scene("sweep-alpha-G")
    assert default_out_dir(scene, sweep=True).as_posix() == "runs/out/sweep-alpha-G"
    assert "out/{name}/ beside a scene file" in OUT_DIR_RULE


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


def test_resource_warnings_are_not_shown(tmp_path, capsys, monkeypatch):
    # SIGTERM during a run left an os.scandir iterator unclosed; the command
    # showed "granpde run: warning: unclosed scandir iterator ..." before its
    # line (fresh-clone CI check at 07:36); Python's own filters ignore these
    import granpde.cli.solve as solve

    def command(args):
        warnings.warn("unclosed scandir iterator", ResourceWarning, stacklevel=1)
        warnings.warn("a user's warning", UserWarning, stacklevel=1)
        return 0

    monkeypatch.setattr(solve, "_cmd_steady", command)  # make_parser takes it
    assert main(["steady"]) == 0
    err = capsys.readouterr().err
    assert "unclosed" not in err and "a user's warning" in err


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


def test_main_in_process_leaves_the_process_as_it_found_it(tmp_path):
    """A success, a warning, a refused value and ``--help`` through main():
    ``run_cli`` fails if one leaves warnings filters, logging handlers,
    signal handlers, the working folder or matplotlib's backend changed."""
    from conftest import run_cli

    out = tmp_path / "s.nc"
    assert run_cli("steady", "--out", out)[0] == 0
    # stopped by its step budget: a numerical failure, its one line
    code, _, err = run_cli("relax", "--n", "16", "--quiet", "--max_steps", "3")
    assert code == 1 and "numerical failure" in err
    assert run_cli("steady", "--Br", "10")[0] == 2
    code, text, _ = run_cli("steady", "--help", cwd=tmp_path)
    assert code == 0 and "--alpha_deg" in text


def test_broken_pipe_in_process_leaves_the_callers_stdout(monkeypatch, capsys):
    """The program points its closed stdout at /dev/null; a Python caller's
    streams stay its own (main() replaced descriptor 1 of the test run)."""
    import os

    import granpde.cli.solve as solve

    def closed(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(solve, "_cmd_steady", closed)
    before = os.fstat(1)
    assert main(["steady"]) == 141
    after = os.fstat(1)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)


# --- moved from test_input_edges.py ---
def test_pypde_method_refused_by_cli_exit_2(capsys):
    assert main(["relax", "--n", "16", "--method", "py-pde:milstein"]) == 2
    one_line(capsys.readouterr().err, "method='py-pde:milstein'", "euler")


@pytest.mark.slow
def test_pypde_implicit_step_failure_exits_1():
    code, _, err = run_cli("relax", "--n", "16", "--method", "py-pde:crank-nicolson")
    assert code == 1
    one_line(err, "numerical failure", "implicit step")


# -- 15. command-line numbers ---------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "name", "value"),
    [
        (["steady", "--Br", "-1.2e1"], "Br", -12.0),
        (["relax", "--dt", "-1e-3"], "dt", -1e-3),
        (["fit", "data.csv", "--free", "Br", "--Br", "-5E+0"], "Br", -5.0),
        (["sensitivity", "--M2", "-.5"], "M2", -0.5),
        (["relax", "--n", "1e3"], "n", 1000),
        (["relax", "--max_steps", "2.0e4"], "max_steps", 20000),
        (["steady", "--max_nodes", "1e5"], "max_nodes", 100000),
        (["sensitivity", "--n", "1e2"], "n", 100),
        (
            ["sweep", "s.toml", "--workers", "2.0", "--max_cases", "1e4"],
            "max_cases",
            10000,
        ),
        (["stress", "--workers", "1e0"], "workers", 1),
    ],
)
def test_cli_numbers_negative_exponents_and_integral_floats(argv, name, value):
    got = getattr(make_parser().parse_args(argv), name)
    assert got == value and type(got) is type(value)


def test_cli_negative_value_reaches_the_check(capsys):
    # --dt -1e-3 used to be "expected one argument"; now the settings refuse it
    assert main(["relax", "--dt", "-1e-3", "--n", "16"]) == 2
    one_line(capsys.readouterr().err, "dt=-0.001", "positive")
    assert main(["steady", "--Br", "-inf"]) == 2
    one_line(capsys.readouterr().err, "Br=-inf", "finite")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["relax", "--n", "1.5"], ["--n", "'1.5' is not an integer"]),
        (["steady", "--max_nodes", "1e400"], ["--max_nodes", "not an integer"]),
        (["sweep", "s.toml", "--workers", "x"], ["--workers"]),
        (["steady", "--Br"], ["--Br", "expected one argument"]),
        (["steady", "--bogus"], ["granpde steady: error:", "--bogus"]),
        (["bogus"], ["invalid choice"]),
        ([], ["required"]),
    ],
)
def test_argparse_errors_are_one_line_exit_2(capsys, argv, words):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    captured = capsys.readouterr()
    assert "usage:" not in captured.err
    one_line(captured.err, "granpde", "error:", *words)


def test_argparse_error_one_line_from_the_command():
    # a process: the program name comes from the interpreter's argv[0]
    # (``python -m granpde``), and argparse exits the interpreter itself
    code, out, err = run_process("relax", "--n", "1.5")
    assert code == 2 and not out
    one_line(err, "granpde relax: error: argument --n", "--help")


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


SLOW_SCENE = """
name = "slow"
solvers = ["relax"]
[sweep]
G = [2.0, 2.5, 3.0]
[relax]
n = 8192
"""


#: ``granpde ARGS`` whose relaxations announce that they are stepping: a
#: tracker (the test's hook) creates the file named by the first argument at
#: its first call, so a signal sent after that comes while a relaxation runs
ANNOUNCING_CLI = """
import sys
from pathlib import Path
from pde.trackers.base import TrackerBase
import granpde.cli, granpde.studies.runner

sentinel = Path(sys.argv.pop(1))
module = sys.modules["granpde.relaxation.run"]
real = module.relax

class Announce(TrackerBase):
    def handle(self, state, t):
        sentinel.touch()

def relax(*args, trackers=None, **kwargs):
    return real(*args, trackers=[*(trackers or []), Announce(0.01)], **kwargs)

# every module that bound the function (relax's own, case's, ...) gets the hook
for loaded in list(sys.modules.values()):
    if getattr(loaded, "__name__", "").startswith("granpde."):
        for key, value in list(vars(loaded).items()):
            if value is real:
                setattr(loaded, key, relax)
sys.exit(granpde.cli.main(sys.argv[1:]))
"""


def test_ctrl_c_run_exits_130_without_further_cases(tmp_path):
    scene = write_scene(tmp_path / "slow.toml", SLOW_SCENE)
    out, sentinel = tmp_path / "out", tmp_path / "stepping"
    # a process: a real SIGINT between the cases of a scene
    proc = subprocess.Popen(
        [sys.executable, "-c", ANNOUNCING_CLI, str(sentinel)]
        + ["run", str(scene), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(),
    )
    code, stdout, err = interrupt_when(
        proc, sentinel.exists, "the first case's relaxation"
    )
    assert code == 130
    one_line(err, "interrupted")
    cached = list((out / "cache").glob("*.nc")) if (out / "cache").exists() else []
    assert len(cached) < 3  # it stopped: no further cases
    assert (
        not (out / "summary.json").exists()
        or "failed" not in (out / "summary.json").read_text()
    )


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


@pytest.mark.slow
def test_unreachable_scheduler_exits_3_leaves_no_folder(tmp_path):
    scene = _grid_scene(tmp_path)
    out = tmp_path / "out"
    # a process: the exit status of a command that cannot reach its scheduler
    code, _, err = run_cli(
        "sweep", str(scene), "--scheduler", "tcp://127.0.0.1:1", "--out", str(out)
    )
    assert code == 3
    one_line(err, "tcp://127.0.0.1:1")
    assert not out.exists()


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


def test_bogus_scheduler_leaves_no_out_folder(tmp_path, capsys):
    scene = _grid_scene(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(scene), "--scheduler", "bogus", "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, "bogus")
    assert not out.exists()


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

    from conftest import start_cli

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
