"""granpde.analysis.branch.base: the steady problem of a method
(make_steady_problem) and the options that do not apply to it.
"""

from __future__ import annotations

import warnings

import pytest
from conftest import one_line

import granpde
from granpde.analysis.branch import (
    branch,
    make_steady_problem,
)
from granpde.cli import main
from granpde.core.errors import IgnoredOptionWarning

pytestmark = pytest.mark.filterwarnings(
    "ignore:The ioos_sos checker is deprecated:DeprecationWarning"
)


def test_n_with_collocation_warns():
    with pytest.warns(IgnoredOptionWarning, match=r"option\(s\) n do not apply"):
        ds = branch(granpde.Params(), "alpha_deg", 20.5, n=2, stability_n=None)
    assert ds.attrs["method"] == "collocation" and "n" not in ds.attrs


def test_settings_with_finite_volume_warn_and_n_does_not():
    with pytest.warns(IgnoredOptionWarning, match="settings do not apply"):
        make_steady_problem("finite-volume", settings=granpde.SteadySettings())
    with warnings.catch_warnings():
        warnings.simplefilter("error", IgnoredOptionWarning)
        assert make_steady_problem("finite-volume", n=64).n == 64
        assert make_steady_problem("finite-volume").n == 256  # the default
        make_steady_problem("collocation", settings=granpde.SteadySettings())


def test_n_with_collocation_warns_on_the_command_line(tmp_path, capsys):
    args = ["branch", "--name", "alpha_deg", "--stop", "20.5", "--n", "2"]
    args += ["--stability_n", "0", "--out", str(tmp_path / "out")]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert one_line(err) == (
        "granpde branch: warning: branch: option(s) n do not apply to method "
        "'collocation' and are ignored"
    )
