"""The granpde command line, run in-process through main().

``python -m granpde`` as a process (its exit statuses, one-line errors,
signals and pipes) is tested in test_faults.py, test_input_edges.py,
test_interrupts.py and test_disk.py.
"""

from __future__ import annotations

import signal
import warnings

import pytest
import xarray as xr
from conftest import error_lines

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
    from pathlib import Path

    from granpde.cli import exits

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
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
