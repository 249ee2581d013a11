"""What each frame of a GIF written by plotting.write_animation shows."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from PIL import Image

from granpde import plotting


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


def _full_draw(traj: xr.Dataset, k: int) -> np.ndarray:
    """Frame k drawn whole, every artist at once (no blitting)."""
    fig, _, draw_frame = plotting._animation_figure(traj, blit=False)
    draw_frame(k)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)


def test_each_frame_is_the_full_drawing_of_its_state_title_included(tmp_path):
    traj = _trajectory(5)
    out = plotting.write_animation(traj, tmp_path / "new" / "dir" / "a.GIF")
    frames = _frames(out)
    assert len(frames) == 5
    for k in (0, 4):
        full = _full_draw(traj, k)
        assert full.shape == frames[k].shape
        differ = np.abs(frames[k] - full).sum(axis=-1) > 30  # beyond the palette
        assert differ.mean() < 0.0025, (k, differ.mean())  # 0.1 %; no title: 0.4 %
    # the title (t and the residual) is drawn on every frame and changes
    top = (slice(0, 30), slice(None))  # above the axes, which start at row 35
    assert all((f[top].sum(axis=-1) < 300).sum() > 50 for f in frames)
    assert (frames[0][top] != frames[4][top]).any()


@pytest.mark.parametrize("residual", [np.nan, np.inf])
def test_one_frame_and_a_residual_that_is_not_finite(tmp_path, residual):
    traj = _trajectory(1)
    traj["residual"][:] = residual
    traj["U"][:] = 0.0  # U all zero: the axis still has a range
    frames = _frames(plotting.write_animation(traj, tmp_path / "one.gif"))
    assert len(frames) == 1
    differ = np.abs(frames[0] - _full_draw(traj, 0)).sum(axis=-1) > 30
    assert differ.mean() < 0.0025
