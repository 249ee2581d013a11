"""granpde.branch, the driver (granpde.analysis.branch.driver): folds,
remeshed segments, failures, the arguments checked before any solve, the
physical range, time and memory budgets, and the command.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from conftest import one_line
from helpers.branch import CircleInG
from helpers.cf import assert_cf_clean

import granpde
from granpde import SettingsError
from granpde.analysis.branch import (
    BranchError,
    branch,
)
from granpde.cli import main

pytestmark = pytest.mark.filterwarnings(
    "ignore:The ioos_sos checker is deprecated:DeprecationWarning"
)


class WideCircleInG(CircleInG):
    """CircleInG whose phi = 0.5 + 0.8 z y leaves [0, 1] where |z| > 5/8."""

    def profiles(self, z, y):
        return z[0] * (1 - y**2), 0.5 + 0.8 * z[0] * y


def test_fold_marked_and_both_sides_traced():
    ds = branch(granpde.Params(G=2.5), "G", 5.0, method=CircleInG(), stability_n=None)
    G, U = ds["G"].values, ds["peak_U"].values
    assert ds.attrs["fold_count"] == 1
    assert ds.attrs["fold_values"] == pytest.approx([4.0], abs=1e-8)
    i = int(np.flatnonzero(ds["fold"].values)[0])
    assert G[i] < 4 and G[i + 1] < 4 and ds["fold"].values.sum() == 1
    # the lower half (peak of z (1 - y^2) at y = 0 is z < 0: the max is at
    # the plates, 0) then the upper half back to G = 2.5
    assert G[0] == 2.5 and G[-1] == pytest.approx(2.5, abs=1e-12)
    z = ds["U"].sel(y=0.0).values
    np.testing.assert_allclose(z**2 + (G - 3) ** 2, 1.0, atol=1e-10)
    assert z[0] < 0 < z[-1]
    assert U[-1] == pytest.approx(z[-1], abs=1e-9)
    assert np.all(np.diff(ds["arclength"].values) > 0)
    assert ds["fold"].dtype == bool
    assert "growth_rate" not in ds


def test_remeshed_segments_join():
    toy = CircleInG(remesh_at=0.3)
    ds = branch(granpde.Params(G=2.5), "G", 5.0, method=toy, stability_n=None)
    ref = branch(granpde.Params(G=2.5), "G", 5.0, method=CircleInG(), stability_n=None)
    assert len(toy.starts) == 2  # the start and one re-solve
    z = ds["U"].sel(y=0.0).values
    np.testing.assert_allclose(z**2 + (ds["G"].values - 3) ** 2, 1.0, atol=1e-10)
    assert np.all(np.diff(ds["arclength"].values) > 0)
    assert ds["arclength"].values[-1] == pytest.approx(
        ref["arclength"].values[-1], rel=1e-9
    )
    assert ds.attrs["fold_values"] == pytest.approx([4.0], abs=1e-8)
    # no duplicate point where the segments meet
    assert np.min(np.diff(ds["arclength"].values)) > 1e-3


def test_a_re_meshed_segment_goes_on_with_the_last_step(monkeypatch):
    # the segment after a re-mesh starts with the step the last one would
    # have taken next (ContinuationResult.step), not with the first step
    # again (at the dilute corner every segment began with a rejected one)
    import importlib

    driver = importlib.import_module("granpde.analysis.branch.driver")
    calls = []
    real = driver.trace

    def recorded(*args, **kwargs):
        res = real(*args, **kwargs)
        calls.append((kwargs["step"], res))
        return res

    monkeypatch.setattr(driver, "trace", recorded)
    toy = CircleInG(remesh_at=0.3)
    branch(granpde.Params(G=2.5), "G", 5.0, method=toy, stability_n=None)
    assert len(calls) == 2
    (first, res), (second, _) = calls
    assert res.status == 5 and res.step > 0.0 and second == res.step != first


def test_a_re_mesh_at_the_last_point_allowed_is_out_of_points():
    # the re-mesh at the max_points-th point: its re-solve would have been a
    # segment of one point, and trace refused max_points=1 with a ValueError
    # (the dilute corner's branch with max_points=9 crashed so)
    ref = branch(granpde.Params(G=2.5), "G", 5.0, method=CircleInG(), stability_n=None)
    z = ref["U"].sel(y=0.0).values
    k = int(np.flatnonzero(z > 0.3)[0])  # the point of the re-mesh
    toy = CircleInG(remesh_at=0.3)
    with pytest.raises(BranchError, match="max_points reached") as info:
        branch(
            granpde.Params(G=2.5),
            "G",
            5.0,
            method=toy,
            stability_n=None,
            max_points=k + 1,
        )
    assert info.value.partial.sizes["point"] == k + 1


def test_out_of_points_names_the_parameter_not_p():
    """A traced branch out of points said "last point p=3.1, arclength ..."
    (trace's name of the parameter) where the rest of the line names it."""
    toy = CircleInG()
    with pytest.raises(BranchError, match="max_points reached") as info:
        branch(granpde.Params(G=2.5), "G", 5.0, method=toy, stability_n=None,
               max_points=3)  # fmt: skip
    text = str(info.value)
    last = float(info.value.partial["G"].values[-1])
    assert f"max_points reached: last point G={last:.10g}, arclength" in text
    assert "p=" not in text


def test_failure_keeps_the_branch_to_the_last_good_point():
    toy = CircleInG(nan_above=3.2)
    with pytest.raises(BranchError) as info:
        branch(granpde.Params(G=2.5), "G", 5.0, method=toy, stability_n=None)
    err = info.value
    part = err.partial
    assert part.attrs["status"] == "failed" and part.sizes["point"] >= 2
    last = float(part["G"].values[-1])
    assert last <= 3.2
    assert f"G={last:.10g}" in str(err)
    assert isinstance(err, granpde.NumericalError)


@pytest.mark.parametrize(
    "kw, err, word",
    [
        ({"name": "foo", "stop": 1.0}, ValueError, "foo"),
        ({"name": "alpha_deg", "stop": 95.0}, ValueError, "alpha_deg"),
        ({"name": "alpha_deg", "stop": 20.0}, ValueError, "stop"),
        ({"name": "alpha_deg", "stop": 30.0, "method": "bvp"}, ValueError, "method"),
        ({"name": "alpha_deg", "stop": 30.0, "method": object()}, TypeError, "lacks"),
        ({"name": "alpha_deg", "stop": 30.0, "points": 2}, ValueError, "points"),
    ],
)
def test_bad_arguments(kw, err, word):
    with pytest.raises(err, match=word):
        branch(granpde.Params(), **kw)


def test_branch_to_the_end_of_the_range():
    # alpha_deg = 90 is the end of its range: iterates past it are refused,
    # and the last point lies exactly there
    ds = branch(
        granpde.Params(alpha_deg=70),
        "alpha_deg",
        90.0,
        method="finite-volume",
        n=32,
        stability_n=None,
    )
    assert ds["alpha_deg"].values[-1] == 90.0
    assert np.all(np.diff(ds["alpha_deg"].values) > 0)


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


def test_points_outside_the_physical_range_are_marked_and_named(tmp_path):
    # branch --name M2 --stop 1e4 --alpha_deg 80 exited 0 with 22 of 38
    # points at phi > 1 and no word
    p = granpde.Params(G=2.5)
    with pytest.warns(granpde.PhysicalRangeWarning) as record:
        ds = branch(p, "G", 5.0, method=WideCircleInG(), stability_n=None)
    assert len(record) == 1  # once for the branch
    z = ds["U"].sel(y=0.0).values
    expected = np.abs(z) <= 5 / 8
    assert 0 < expected.sum() < expected.size  # both kinds of point
    np.testing.assert_array_equal(ds["physical"].values, expected.astype(np.int8))
    assert ds.attrs["unphysical_points"] == int((~expected).sum())
    attrs = ds["physical"].attrs
    assert attrs["flag_meanings"] == "phi_outside_unit_interval phi_in_unit_interval"
    assert list(attrs["flag_values"]) == [0, 1]
    bad = np.flatnonzero(~expected)
    msg = str(record[0].message)
    assert f"phi leaves [0, 1] at {bad.size} of {z.size} points (points {bad[0]}" in msg
    # the file keeps it, CF-clean
    path = granpde.write_netcdf(ds, tmp_path / "branch.nc") or tmp_path / "branch.nc"
    assert_cf_clean(path)


def test_a_branch_within_the_physical_range_is_all_physical():
    ds = branch(granpde.Params(G=2.5), "G", 5.0, method=CircleInG(), stability_n=None)
    assert ds["physical"].values.all() and ds.attrs["unphysical_points"] == 0


@pytest.mark.parametrize(
    ("budget", "words"),
    [({"max_time": 1e-3}, "time budget"), ({"max_memory": 1.0}, "memory budget")],
)
def test_a_spent_budget_ends_the_branch_with_its_points_and_the_reason(budget, words):
    # --stop 1e4 in G ran for more than 14 min at 2.5 GB
    with pytest.raises(BranchError, match=f"failed after 1 points.*{words}") as info:
        branch(granpde.Params(), "alpha_deg", 80.0, stability_n=None, **budget)
    part = info.value.partial
    assert part.sizes["point"] == 1 and part.attrs["status"] == "failed"
    assert part["alpha_deg"].values[0] == 20.0


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, "10", None])
def test_budgets_must_be_positive_numbers(bad):
    with pytest.raises(granpde.SettingsError, match=r"^branch: max_time="):
        branch(granpde.Params(), "alpha_deg", 21.0, max_time=bad)


def test_the_command_writes_the_points_of_a_spent_budget(tmp_path, capsys):
    from conftest import one_line

    from granpde.cli import main

    out = tmp_path / "b"
    args = ["branch", "--name", "alpha_deg", "--stop", "80", "--stability_n", "0"]
    assert main([*args, "--max_time", "1e-3", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    one_line(captured.err, "numerical failure", "its time budget was spent")
    assert "wrote the branch up to the failure" in captured.out
    assert (out / "branch.nc").is_file()


@pytest.mark.slow
def test_far_out_in_G_the_branch_ends_with_a_reason_not_a_crash():
    # --stop 1e6 in G exited 70 (ZeroDivisionError in the compiled Newton
    # from the fast part); now the failed steps shorten and the branch ends
    # with its reason and its points: the time budget once (38 points up to
    # G = 14.3 in 40 s); since the step control and the cold-degree re-solves
    # the corrector's failure far out (measured: 94 points up to G = 44.93 in
    # 7.1 s, phi down to 6.7e-22, "step size fell below min_step")
    with (
        pytest.warns(granpde.PhysicalRangeWarning),
        pytest.raises(
            BranchError, match=r"failed after \d+ points, last good point G="
        ) as info,
    ):
        branch(granpde.Params(), "G", 1e6, stability_n=None, max_time=20.0)
    assert info.value.partial.sizes["point"] > 5


@pytest.mark.slow
def test_the_compaction_branch_at_80_degrees_marks_its_unphysical_points():
    # the case: 22 of 38 points with phi > 1 (max 1.417), no word
    p = granpde.Params(alpha_deg=80)
    with pytest.warns(granpde.PhysicalRangeWarning, match=r"phi leaves \[0, 1\] at"):
        ds = branch(p, "M2", 1e4, stability_n=None)
    bad = ds["physical"].values == 0
    assert bad.any() and (ds["phi"].values[bad].max(axis=1) > 1).all()
    assert (ds["phi"].values[~bad] <= 1).all()


# --- moved from test_input_edges.py ---
@pytest.mark.parametrize("bad", [True, "30", None, [30.0]])
def test_branch_stop_must_be_a_number(bad):
    # stop=True branched to 1.0 and stop="30" was accepted
    with pytest.raises(
        granpde.SettingsTypeError, match=r"^branch: stop=.* is not allowed"
    ):
        granpde.branch(None, "alpha_deg", bad)


def test_branch_stop_must_lie_in_the_parameters_range():
    # --name k --stop 1e300 gave 16 overflow warnings and exit 0
    with pytest.raises(
        SettingsError,
        match=r"stop=1e\+300 is not allowed: must be a real number in \[0, 1e\+15\] "
        "for k",
    ):
        granpde.branch(None, "k", 1e300)
    with pytest.raises(SettingsError, match=r"in \[0, 90\] for alpha_deg"):
        granpde.branch(None, "alpha_deg", 91.0)


def test_integral_floats_are_integers_for_branch_too():
    ds = granpde.branch(
        None, "alpha_deg", 21.0, stability_n=16.0, points=11.0, max_points=20.0
    )
    assert ds.sizes["y"] == 11 and np.isfinite(ds["growth_rate"]).all()
