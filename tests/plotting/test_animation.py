"""What each frame of a GIF written by plotting.write_animation shows."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from PIL import Image

from granpde.plotting import figures as plotting


def _trajectory(frames: int) -> xr.Dataset:
    """A small relax-like trajectory: U(t, y_face), phi(t, y), residual(t)."""
    t = np.geomspace(1e-3, 10.0, frames)
    y_face = np.linspace(-1.0, 1.0, 17)
    y = 0.5 * (y_face[1:] + y_face[:-1])
    growth = (1.0 - np.exp(-t))[:, None]
    return xr.Dataset(
        {
            "U": (("t", "y_face"), growth * (1.0 - y_face**2)),
            "phi": (("t", "y"), 0.4 + 0.2 * growth * y),
            "residual": ("t", 10.0 ** -np.arange(frames)),
        },
        coords={"t": t, "y_face": y_face, "y": y},
    )


def _frames(path) -> list[np.ndarray]:
    out = []
    with Image.open(path) as im:
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB"), dtype=int))
    return out


def _title_pixels(frame: np.ndarray) -> int:
    """Dark pixels in the strip above the axes (they start at row 35): the
    title's text."""
    return int((frame[:30].sum(axis=-1) < 300).sum())


def test_each_frame_has_its_own_title(tmp_path):
    traj = _trajectory(5)
    out = plotting.write_animation(traj, tmp_path / "new" / "dir" / "a.GIF")
    frames = _frames(out)
    assert len(frames) == 5
    # the title (t and the residual) is drawn on every frame and changes
    assert all(_title_pixels(f) > 50 for f in frames)
    assert (frames[0][:30] != frames[4][:30]).any()


@pytest.mark.parametrize("residual", [np.nan, np.inf])
def test_one_frame_and_a_residual_that_is_not_finite(tmp_path, residual):
    traj = _trajectory(1)
    traj["residual"][:] = residual
    traj["U"][:] = 0.0  # U all zero: the axis still has a range
    frames = _frames(plotting.write_animation(traj, tmp_path / "one.gif"))
    assert len(frames) == 1
    assert _title_pixels(frames[0]) > 50
    # the U curve along the bottom of its axes (C0 blue)
    blue = np.abs(frames[0] - np.array([31, 119, 180])).sum(axis=-1) < 60
    assert blue.sum() > 300
