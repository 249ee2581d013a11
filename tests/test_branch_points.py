"""branch(max_points=...) on a branch without a fold: the fast part's
largest step leaves room for the points allowed."""

from __future__ import annotations

import math
import re

import pytest
from conftest import one_line

import granpde
from granpde.analysis.branch import branch
from granpde.cli import main


def test_a_few_points_allowed_reach_the_end_of_a_fold_free_branch():
    # alpha 20 -> 5 took 22 points before the fast part's largest step went
    # from 1/20 to 1/30 of the range; with 1/30 alone it needs 32, so
    # max_points=25 (and the command's --max_points 25) failed with
    # "max_points reached" (exit status 1) where it had succeeded
    ds = branch(granpde.Params(), "alpha_deg", 5.0, stability_n=None, max_points=25)
    assert ds["alpha_deg"].values[-1] == 5.0
    assert ds.sizes["point"] <= 25
    # and the points keep the solver's accuracy
    assert ds["error_estimate"].max() < 1e-8


@pytest.mark.parametrize("bad", [0, 1, -1, 2.5, "3", True])
def test_max_points_refused_before_any_solve(bad):
    # was a BranchError "max_points reached" after a start solve (0, 1, -1,
    # 2.5) or a TypeError from a comparison ("3")
    # (the one message of a bad value: "branch: max_points=... is not allowed")
    value = re.escape(repr(bad))
    match = rf"^branch: max_points={value} is not allowed: must be an integer"
    with pytest.raises(ValueError, match=match):
        branch(granpde.Params(), "alpha_deg", 21.0, max_points=bad)


def test_max_points_refused_by_the_command_with_exit_2(tmp_path, capsys):
    args = ["branch", "--name", "alpha_deg", "--stop", "21", "--max_points", "0"]
    args += ["--out", str(tmp_path / "out")]
    assert main(args) == 2
    line = one_line(capsys.readouterr().err)
    assert line == (
        "granpde branch: error: branch: max_points=0 is not allowed: must be an "
        "integer in [2, 100000]"
    )
    assert not (tmp_path / "out").exists()  # refused before any file


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "x", True])
def test_step_refused_before_any_solve(bad):
    # step=0 ran for ever (the fast part halved a zero step); inf, "x" and
    # True failed elsewhere or not at all; -1 and nan were refused only by
    # the continuation, after the start solve
    with pytest.raises(ValueError, match=r"step=.* must be a positive finite number"):
        branch(granpde.Params(), "alpha_deg", 21.0, stability_n=None, step=bad)
