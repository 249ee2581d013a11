"""granpde.cli.parser: the ``granpde`` parser, its ``--version`` and the
help of its sub-commands."""

from __future__ import annotations

import pytest

import granpde
from granpde.cli import main, make_parser


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"granpde {granpde.__version__}"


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
