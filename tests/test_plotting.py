"""Tests of granpde.plotting: every figure and animation is written and valid."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
from PIL import Image

import granpde
from granpde import plotting

PNG_MAGIC = b"\x89PNG"
GIF_MAGIC = b"GIF8"
BR_VALUES = (-10.0, -5.0)
LABELS = [f"Br = {br:g}" for br in BR_VALUES]


def _params() -> list[granpde.Params]:
    return [dataclasses.replace(granpde.Params(), Br=br) for br in BR_VALUES]


@pytest.fixture(scope="module")
def steady_cases() -> xr.Dataset:
    y = np.linspace(-1, 1, 101)
    runs = [granpde.solve_steady(p, y=y)[["U", "phi"]] for p in _params()]
    return xr.concat(runs, dim="case", combine_attrs="drop_conflicts")


@pytest.fixture(scope="module")
def relaxed_runs() -> list[xr.Dataset]:
    return [granpde.relax(p, n=32) for p in _params()]


@pytest.fixture(scope="module")
def relaxed_cases(relaxed_runs) -> xr.Dataset:
    finals = [r[["U", "phi"]].isel(t=-1, drop=True) for r in relaxed_runs]
    return xr.concat(finals, dim="case", combine_attrs="drop_conflicts")


@pytest.fixture(scope="module")
def traj(relaxed_runs) -> xr.Dataset:
    return relaxed_runs[0]


def _magic(path, n: int = 4) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


def test_import_is_lazy():
    # matplotlib is imported only when a figure is made
    code = "import sys, granpde.plotting; sys.exit('matplotlib' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_has_display_follows_environment(monkeypatch):
    monkeypatch.setattr(plotting.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert plotting.has_display() is False
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert plotting.has_display() is True


@pytest.mark.parametrize("which", ["both", "steady", "relaxed"])
def test_plot_profiles_writes_png(tmp_path, steady_cases, relaxed_cases, which):
    steady = steady_cases if which != "relaxed" else None
    relaxed = relaxed_cases if which != "steady" else None
    out = plotting.plot_profiles(
        steady,
        relaxed,
        labels=LABELS,
        title="two cases",
        path=tmp_path / "sub" / "profiles.png",
        phi_c=0.68,
    )
    assert out == tmp_path / "sub" / "profiles.png"
    assert out.stat().st_size > 1000
    assert _magic(out) == PNG_MAGIC
    with Image.open(out) as im:
        assert im.size[0] > im.size[1]  # two panels side by side


def test_plot_profiles_checks_labels(tmp_path, steady_cases):
    with pytest.raises(ValueError, match="label"):
        plotting.plot_profiles(steady_cases, labels=["only one"], path=tmp_path / "a")
    with pytest.raises(ValueError, match="None"):
        plotting.plot_profiles(None, None, labels=[], path=tmp_path / "b.png")


def test_plot_profiles_accepts_trajectory_datasets(tmp_path, relaxed_runs):
    # relax() results combined as they are: the last frame is plotted
    both = xr.concat(relaxed_runs, dim="case", join="outer", combine_attrs="drop")
    out = plotting.plot_profiles(None, both, labels=LABELS, path=tmp_path / "r.png")
    assert _magic(out) == PNG_MAGIC


def test_plot_spacetime_writes_png(tmp_path, traj):
    out = plotting.plot_spacetime(traj, tmp_path / "spacetime.png")
    assert out.stat().st_size > 1000
    assert _magic(out) == PNG_MAGIC


def test_plot_residual_writes_png(tmp_path, traj):
    assert "steady_tol" in traj.attrs
    out = plotting.plot_residual(traj, tmp_path / "residual.png")
    assert out.stat().st_size > 1000
    assert _magic(out) == PNG_MAGIC


def test_edges_are_monotonic_and_bracket_points():
    t = np.array([0.01, 0.02, 0.5, 30.0])
    e = plotting._edges(t, log=True)
    assert e.size == t.size + 1
    assert np.all(e > 0) and np.all(np.diff(e) > 0)
    assert np.all((e[:-1] < t) & (t < e[1:]))
    y = np.linspace(-1, 1, 5)
    ey = plotting._edges(y, clip=(-1, 1))
    np.testing.assert_allclose(ey, [-1, -0.75, -0.25, 0.25, 0.75, 1])


def test_write_animation_gif_has_one_frame_per_time(tmp_path, traj):
    out = plotting.write_animation(traj, tmp_path / "relax.gif", fps=20)
    assert _magic(out) == GIF_MAGIC
    with Image.open(out) as im:
        assert im.n_frames == traj.sizes["t"]


def test_write_animation_rejects_bad_suffix(tmp_path, traj):
    bad = tmp_path / "relax.avi"
    with pytest.raises(ValueError, match=r"relax\.avi.*\.gif"):
        plotting.write_animation(traj, bad)
    assert not bad.exists()


def test_write_animation_mp4_needs_ffmpeg(tmp_path, traj):
    from matplotlib import animation

    if animation.writers.is_available("ffmpeg"):
        pytest.skip("ffmpeg is installed: the error path cannot be exercised")
    with pytest.raises(RuntimeError, match="ffmpeg.*gif"):
        plotting.write_animation(traj, tmp_path / "relax.mp4")


def test_live_plot_tracker_writes_frames(tmp_path):
    outdir = tmp_path / "frames"
    tracker = plotting.LivePlotTracker(outdir=outdir, show=False)
    result = granpde.relax(n=32, trackers=[tracker])
    files = sorted(outdir.glob("frame_*.png"))
    assert len(files) >= 1
    assert files == sorted(tracker.frames)
    assert files[0].name == "frame_0000.png"
    assert all(_magic(f) == PNG_MAGIC for f in files)
    # the final frame shows the final state: the lines hold the last U and phi
    np.testing.assert_allclose(tracker._line_phi.get_ydata(), result.phi[-1])
    np.testing.assert_allclose(tracker._line_U.get_ydata(), result.U[-1])


def test_live_plot_tracker_default_show_is_false_without_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(plotting.sys, "platform", "linux")
    assert plotting.LivePlotTracker().show is False
