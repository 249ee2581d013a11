"""The granpde command line's face, :func:`granpde.cli.main` run in-process:
it leaves the caller's process (warning filters, streams, handlers) as it
found it and shows only the warnings a user should see.

The commands are tested by group, beside their modules: test_cli_solve.py
(steady, relax, compare), test_cli_run.py (run, watch, sweep),
test_cli_analysis.py (sensitivity, fit, stability, branch), test_options.py,
test_parser.py, test_exits.py, test_program.py and test_warmup.py; full disks
in io/test_files.py, signals in core/test_interrupt.py.
"""

from __future__ import annotations

import warnings

from conftest import (
    run_cli,
)

from granpde.cli import main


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


def test_main_in_process_leaves_the_process_as_it_found_it(tmp_path):
    """A success, a warning, a refused value and ``--help`` through main():
    ``run_cli`` fails if one leaves warnings filters, logging handlers,
    signal handlers, the working folder or matplotlib's backend changed."""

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
