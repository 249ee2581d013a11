"""granpde.branch: defects found by review (the last point of a fold-free
branch, an option that does not apply, the figure of a one-point branch)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import xarray as xr
from conftest import one_line

import granpde
from granpde.analysis.branch import branch, make_steady_problem
from granpde.analysis.continuation import END_FRACTION, ends_early
from granpde.cli import main
from granpde.plotting.figures import plot_branch
from granpde.settings.specs import IgnoredOptionWarning, SettingsError

pytestmark = pytest.mark.filterwarnings(
    "ignore:The ioos_sos checker is deprecated:DeprecationWarning"
)


def test_end_rule():
    # the one rule of trace and of the fast part: the end at once where it is
    # closer than a third of the next step (either sign of the step)
    assert END_FRACTION == pytest.approx(1 / 3)
    assert ends_early(0.0013, 0.083) and ends_early(0.15, -0.5)
    assert not ends_early(0.17, 0.5) and not ends_early(-0.1, 0.5)


@pytest.mark.parametrize(("name", "stop"), [("G", 5.0), ("alpha_deg", 5.0)])
def test_fold_free_branch_has_no_near_duplicate_last_point(name, stop):
    # the fast part stepped to G = 4.99874 and then 5 (a last step of 0.0013
    # after 0.083: ratio 0.015), and alpha 5.15 -> 5 (0.3); trace went to the
    # end at once: the last step is now at least a third of the one before
    ds = branch(granpde.Params(), name, stop, stability_n=None)
    v = ds[name].values
    steps = np.abs(np.diff(v))
    assert v[-1] == stop and ds.attrs["fold_count"] == 0
    assert steps[-1] >= END_FRACTION * steps[-2]
    assert steps[-1] <= (1 + END_FRACTION) * 1.5 * steps[-2]
    assert float(ds["error_estimate"].max()) <= 3e-9  # remesh_tol still held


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


class _CountingProblem:
    """A steady problem that counts its solves and has none to give."""

    name = "counting"

    def __init__(self):
        self.calls = 0

    def _called(self, *args):
        self.calls += 1
        raise AssertionError("a solve ran before the arguments were checked")

    start = residual = jacobian = profiles = error_estimate = needs_remesh = _called


@pytest.mark.parametrize("bad", [2, 1.5, 0])
def test_bad_grid_sizes_are_branch_arguments_checked_before_any_solve(bad):
    problem = _CountingProblem()
    with pytest.raises(
        SettingsError, match=rf"^branch: stability_n={bad} is not allowed"
    ):
        branch(granpde.Params(), "alpha_deg", 30.0, method=problem, stability_n=bad)
    assert problem.calls == 0  # growth rates come last, their grid is checked first
    with pytest.raises(
        SettingsError, match=rf"^branch: n={bad} is not allowed"
    ) as info:
        branch(granpde.Params(), "alpha_deg", 30.0, method="finite-volume", n=bad)
    assert "RelaxSettings" not in str(info.value)
    assert (info.value.name, info.value.value) == ("n", bad)


def test_bad_grid_size_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["branch", "--name", "alpha_deg", "--stop", "30", "--out", str(out)]
    assert main([*args, "--method", "finite-volume", "--n", "2"]) == 2
    one_line(
        capsys.readouterr().err, "granpde branch: error: branch: n=2 is not allowed"
    )
    assert main([*args, "--stability_n", "3"]) == 2
    one_line(capsys.readouterr().err, "stability_n=3", "[4, 1000000]")
    assert not out.exists()


def test_n_with_collocation_warns_on_the_command_line(tmp_path, capsys):
    args = ["branch", "--name", "alpha_deg", "--stop", "20.5", "--n", "2"]
    args += ["--stability_n", "0", "--out", str(tmp_path / "out")]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert one_line(err) == (
        "granpde branch: warning: branch: option(s) n do not apply to method "
        "'collocation' and are ignored"
    )


def _one_point(rate: float) -> xr.Dataset:
    ds = branch(granpde.Params(), "alpha_deg", 20.5, stability_n=None)
    one = ds.isel(point=[0])
    return one.assign(growth_rate=("point", [rate]))


@pytest.mark.parametrize("rate", [-1.0, np.nan])
def test_figure_of_a_one_point_branch_has_its_legend(tmp_path, rate):
    # a one-point branch (a failure after the start) drew no line, and
    # matplotlib warned "No artists with labels found to put in legend"
    import matplotlib.pyplot as plt

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig_path = plot_branch(_one_point(rate), tmp_path / "b.png")
    assert fig_path.stat().st_size > 0
    plt.close("all")
