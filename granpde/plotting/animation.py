"""Animations of a relaxation, GIF or MP4 (:func:`write_animation`): U(y)
and phi(y), one frame per stored time.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

from ..io.atomic import write_via
from .backend import DPI, _new_figure
from .labels import U_LABEL, Y_LABEL, all_params_line, case_caption, footer

__all__ = ["ANIMATION_SUFFIXES", "write_animation"]
#: animation suffixes and the matplotlib writer each needs
ANIMATION_SUFFIXES = (".gif", ".mp4")


def _limits(values: np.ndarray, pad: float = 0.05) -> tuple[float, float]:
    """Padded (lo, hi) over the finite values, never a zero-width range."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    return lo - pad * span, hi + pad * span


def write_animation(traj: xr.Dataset, path: str | os.PathLike, *, fps: int = 8) -> Path:
    """Animate a relaxation: U(y) and phi(y), one frame per stored time.

    A GIF's frames are drawn by blitting: the axes, ticks and labels are
    drawn once and only the two curves and the title per frame (38 frames in
    0.7 s instead of 4.4 s with a full draw of each); Pillow writes the file.
    An MP4 goes through matplotlib's ``FFMpegWriter``, which draws each frame
    whole.

    Args:
        traj: a :func:`granpde.relax` result (``U(t, y_face)``, ``phi(t, y)``,
            ``residual(t)``).
        path: ``.gif`` (Pillow) or ``.mp4`` (needs ffmpeg).
        fps: frames per second.

    Returns:
        The path written (atomically, as every figure: see ``_save``).

    Raises:
        ValueError: the suffix is neither ``.gif`` nor ``.mp4``.
        RuntimeError: ``.mp4`` asked for but ffmpeg is not available.
    """
    from matplotlib import animation

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        msg = (
            f"cannot write animation {str(path)!r}: the suffix must be one of "
            f"{', '.join(ANIMATION_SUFFIXES)}"
        )
        raise ValueError(msg)
    if suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        msg = (
            f"cannot write {path}: ffmpeg is not available; "
            "install ffmpeg or use a .gif path"
        )
        raise RuntimeError(msg)
    fig, artists, draw_frame = _animation_figure(traj, blit=suffix == ".gif")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        from PIL import Image

        canvas = fig.canvas
        canvas.draw()  # everything but the animated artists
        background = canvas.copy_from_bbox(fig.bbox)
        frames = []
        for k in range(traj.sizes["t"]):
            canvas.restore_region(background)
            draw_frame(k)
            for artist in artists:
                (artist.axes or fig).draw_artist(artist)
            size, rgba = canvas.get_width_height(), bytes(canvas.buffer_rgba())
            frames.append(Image.frombuffer("RGBA", size, rgba, "raw", "RGBA", 0, 1))
        return write_via(
            path,
            lambda staged: frames[0].save(
                staged,
                format="GIF",
                save_all=True,
                append_images=frames[1:],
                duration=round(1000 / fps),
                loop=0,
            ),
            overwrite=True,
        )

    def mp4(staged: Path) -> None:
        writer = animation.FFMpegWriter(fps=fps)
        with writer.saving(fig, str(staged), dpi=DPI):
            for k in range(traj.sizes["t"]):
                draw_frame(k)
                writer.grab_frame()

    return write_via(path, mp4, overwrite=True)


def _animation_figure(traj: xr.Dataset, *, blit: bool):
    """The animation's figure, its changing artists (marked animated where
    ``blit``) and ``draw_frame(k)``, which sets them to frame ``k``. The
    layout is computed once, for the first frame."""
    U, phi = traj["U"], traj["phi"]
    t = np.asarray(traj["t"].values, dtype=float)
    residual = (
        np.asarray(traj["residual"].values, dtype=float)
        if "residual" in traj
        else np.full(t.size, np.nan)
    )
    from matplotlib.ticker import MaxNLocator

    fig = _new_figure(2, width=9.0, height=4.4)
    fig.set_dpi(DPI)
    ax_U, ax_phi = fig.axes
    (line_U,) = ax_U.plot(U[U.dims[1]].values, U.values[0], "C0-", animated=blit)
    (line_phi,) = ax_phi.plot(
        phi[phi.dims[1]].values, phi.values[0], "C1-", animated=blit
    )
    for ax, da, name in ((ax_U, U, U_LABEL), (ax_phi, phi, r"$\phi$ (dimensionless)")):
        ax.set_xlim(-1, 1)
        ax.set_ylim(*_limits(da.values))
        ax.set_xlabel(Y_LABEL)
        ax.set_ylabel(name)
        ax.xaxis.set_major_locator(MaxNLocator(5))  # 9 labels crowded at 120 dpi
        ax.grid(alpha=0.3)
    case = case_caption(traj.attrs)
    footer(fig, all_params_line(traj.attrs))
    title = fig.suptitle("", animated=blit)
    head = f"relaxation of {case}: " if case else ""

    def draw_frame(k: int) -> None:
        line_U.set_ydata(U.values[k])
        line_phi.set_ydata(phi.values[k])
        title.set_text(
            f"{head}t = {t[k]:.4g} (time of U, pseudo-time of $\\phi$), "
            f"residual {residual[k]:.3g}"
        )

    draw_frame(0)
    fig.draw_without_rendering()
    fig.set_layout_engine("none")  # redone for every frame it took half the time
    return fig, (line_U, line_phi, title), draw_frame
