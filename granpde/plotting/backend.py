"""Where every figure is drawn and how it is saved: a bare Agg figure (no
pyplot, no display needed), the resolution, atomic saves; whether a display
and an interactive backend exist (for the live tracker).

matplotlib is imported inside the functions, so ``import granpde`` stays fast.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ..io.atomic import write_via

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["DPI", "has_display"]

#: resolution of the saved figures
DPI = 120


def has_display() -> bool:
    """Whether a graphical display is available.

    Returns:
        True on macOS and Windows, elsewhere when ``DISPLAY`` or
        ``WAYLAND_DISPLAY`` is set.
    """
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _interactive_backend() -> bool:
    """Whether matplotlib's configured backend is an interactive one."""
    import matplotlib

    backend = matplotlib.rcParams._get_backend_or_none()  # None: not chosen yet
    if backend is None:
        # the automatic choice is interactive exactly when a display exists
        return has_display()
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        interactive = backend_registry.list_builtin(BackendFilter.INTERACTIVE)
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        interactive = rcsetup.interactive_bk
    return backend.lower() in {b.lower() for b in interactive}


def _new_figure(
    ncols: int,
    *,
    nrows: int = 1,
    width: float = 10.0,
    height: float = 4.2,
    sharey: bool = False,
) -> Figure:
    """A pyplot-free figure with an Agg canvas and a grid of axes.

    Args:
        ncols: axes side by side.
        nrows: rows of axes; ``fig.axes`` lists them row by row.
        width: figure width in inches.
        height: figure height in inches.
        sharey: whether all axes share the y axis.

    Returns:
        The figure, with constrained layout.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    fig.subplots(nrows, ncols, sharey=sharey)
    return fig


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    """Save ``fig`` (format from the suffix, PNG if none) and return its path.

    Written atomically (:func:`granpde.io.atomic.write_via`): a full disk or a
    kill leaves the previous figure or none, never a truncated one; a full
    disk is a :class:`~granpde.core.errors.DiskFullError` naming the file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = path.suffix[1:].lower() or "png"
    return write_via(
        path, lambda staged: fig.savefig(staged, dpi=DPI, format=fmt), overwrite=True
    )
