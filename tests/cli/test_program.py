"""A command that fails leaves no folder behind, the parents it made included
(``granpde fit missing.csv`` left an empty ``runs/out/`` in the working folder)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from conftest import (
    GUARD,
    cli_env,
    one_line,
)
from helpers.signals import (
    NOISE,
    start_group,
)

from granpde.cli import main


@pytest.mark.parametrize("command", ["fit", "sensitivity"])
def test_a_refused_command_leaves_no_default_folder(tmp_path, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    argv = {
        "fit": ["fit", "missing.csv", "--free", "B31"],
        "sensitivity": ["sensitivity", "--names", "nope"],
    }[command]
    assert main(argv) == 2  # bad input, after the default runs/out/... was made
    assert list(tmp_path.iterdir()) == []


def test_a_failed_steady_removes_the_folders_of_its_out(tmp_path, capsys):
    # a failed `steady --out a/b/s.nc` left the empty folders a/b
    out = tmp_path / "a" / "b" / "s.nc"
    args = ["steady", "--S", "3000", "--max_nodes", "41", "--out", str(out)]
    assert main(args) == 1  # the node limit: a numerical failure
    assert "max_nodes=41" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_failed_command_keeps_the_folders_it_found(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    args = ["steady", "--S", "3000", "--max_nodes", "41"]
    assert main([*args, "--out", str(tmp_path / "a" / "b" / "s.nc")]) == 1
    capsys.readouterr()
    assert [p.name for p in tmp_path.iterdir()] == ["a"]
    assert list((tmp_path / "a").iterdir()) == []


@pytest.mark.parametrize(
    "args",
    [
        ["fit", "data.csv", "--free", "B31"],
        ["sensitivity"],
        ["stability"],
        ["branch", "--name", "G", "--stop", "3"],
        ["steady"],
        ["relax"],
        ["sweep", "fig5"],
        ["run", "quickstart"],
    ],
    ids=lambda args: args[0],
)
def test_an_empty_out_is_refused_by_every_command(tmp_path, monkeypatch, capsys, args):
    # fit --out '' wrote into the working folder, steady --out '' was refused
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data.csv").write_text("y,U\n0,0.1\n")
    assert main([*args, "--out", ""]) == 2
    err = capsys.readouterr().err
    assert f"granpde {args[0]}: error: --out '' is empty: give a " in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.csv"]


# --- moved from test_interrupts.py ---


# -- 18. Ctrl-C after the last line ----------------------------------------------------
#: ``granpde ARGS`` that receives a Ctrl-C at interpreter exit (an atexit
#: callback, which runs after main has returned): the moment the issue hit
AT_EXIT = """
import atexit, os, signal, sys
import granpde.cli
atexit.register(lambda: os.kill(os.getpid(), signal.SIGINT))
raise SystemExit(granpde.cli.main())
"""


def run_with_ctrl_c_at_exit(*args: str) -> subprocess.CompletedProcess:
    # a process: Ctrl-C during the interpreter's own exit
    return subprocess.run(
        [sys.executable, "-c", AT_EXIT, *args],
        capture_output=True,
        text=True,
        env=cli_env(),
        timeout=GUARD,
    )


def test_ctrl_c_after_total_exits_130_output_complete():
    proc = run_with_ctrl_c_at_exit("steady")
    assert proc.returncode == 130, proc.stderr
    assert proc.stdout.splitlines()[-1].startswith("total ")
    assert proc.stdout.endswith(" s\n")  # the last byte is there
    for word in NOISE:
        assert word not in proc.stderr, proc.stderr
    one_line(proc.stderr, "interrupted", "complete")


def test_ctrl_c_after_a_failure_keeps_its_status():
    proc = run_with_ctrl_c_at_exit("steady", "--tol", "-1")
    assert proc.returncode == 2, proc.stderr
    assert "Exception ignored" not in proc.stderr
    one_line(proc.stderr, "tol")


def test_ctrl_c_right_after_total_real_signal():
    """A real Ctrl-C sent as soon as ``total`` is read from the pipe."""
    proc = start_group("steady")
    text = ""
    while "total" not in text:
        chunk = proc.stdout.readline()
        if not chunk:
            break
        text += chunk
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=GUARD)
    text += out
    assert text.splitlines()[-1].startswith("total ") and text.endswith(" s\n")
    for word in NOISE:
        assert word not in err, err
    # the signal may come after Python's own exit has begun (killed by it),
    # else it is the quiet exit with its one line; on a loaded machine the
    # test may be descheduled between reading "total" and sending it, and the
    # process has ended first (exit 0, seen in CI): no outcome has noise
    assert proc.returncode in (130, -signal.SIGINT, 0), err
    if proc.returncode == 130:
        one_line(err, "interrupted", "complete")
    elif proc.returncode == 0:
        assert err == "", err


def test_in_process_main_keeps_the_callers_handler(capsys):
    """main() called from Python does not change the caller's SIGINT handler."""
    from granpde.cli import main

    before = signal.getsignal(signal.SIGINT)
    assert main(["steady"]) == 0
    assert signal.getsignal(signal.SIGINT) is before


#: a fresh ``granpde`` that sends itself ``SIGNAL`` from the interpreter's
#: shut-down (a module's ``__del__``: after Python restored the default
#: actions), the worst moment of "right after the last line"
SIGNAL_AT_SHUTDOWN = """
import os, signal, sys
class Late:
    def __del__(self):
        os.kill(os.getpid(), signal.{sig})
sys.modules["_late_signal"] = Late()
from granpde.cli import main
sys.argv = ["granpde", *sys.argv[1:]]
sys.exit(main())
"""


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_signal_after_the_last_line_keeps_the_status(tmp_path, sig):
    """A command that has printed its last line ends with its own status:
    the process ends before the interpreter's shut-down (which brings back
    the default action: on main at d977331 the error's exit 2 became a death
    by SIGTERM, returncode -15, after its line)."""
    code = SIGNAL_AT_SHUTDOWN.format(sig=sig)
    proc = subprocess.run(
        [sys.executable, "-c", code, "steady", "--alpha_deg", "200"],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
        timeout=GUARD,
    )
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    one_line(proc.stderr, "alpha_deg=200")
