"""Where every figure is drawn and how it is saved: a bare Agg figure (no
pyplot, no display needed), the resolution, atomic saves; whether a display
and an interactive backend exist (for the live tracker).

matplotlib is imported inside the functions, so ``import granpde`` stays fast.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from .._version import __version__
from ..io.atomic import write_via
from ..io.command import running_command

if TYPE_CHECKING:
    from matplotlib.backends.backend_agg import RendererAgg
    from matplotlib.figure import Figure

__all__ = ["DPI", "has_display", "png_metadata"]

#: resolution of the saved figures
DPI = 120

#: the rcParams under which ``Figure.set_layout_engine(None)`` removes the engine
_NO_LAYOUT = {"figure.autolayout": False, "figure.constrained_layout.use": False}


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


def _plain(text: str) -> str:
    """Mathtext as plain text, for a file's metadata:
    ``"$B_{31} = 1$, $\\alpha = 20^\\circ$"`` -> ``"B_31 = 1, alpha = 20 deg"``."""
    text = text.replace("^\\circ", " deg").replace("$", "")
    text = re.sub(r"\\(?:,|;|\s)", " ", text)  # mathtext spaces
    text = re.sub(r"\\([A-Za-z]+)", r"\1", text)
    return text.replace("{", "").replace("}", "")


def _title(fig: Figure) -> str:
    """The figure's title: its suptitle, else the titles of its axes."""
    if fig._suptitle is not None and fig._suptitle.get_text():
        return _plain(fig._suptitle.get_text())
    return "; ".join(_plain(ax.get_title()) for ax in fig.axes if ax.get_title())


def png_metadata(fig: Figure, description: str, source: str) -> dict[str, str]:
    """The text chunks of a PNG granpde writes, so that the file names its case.

    Args:
        fig: the figure (its title becomes ``Title``).
        description: the case: every parameter with its value (and for a
            sweep, the slice shown).
        source: the function that drew it, e.g. ``"granpde.plot_profiles"``.

    Returns:
        ``Title``, ``Description``, ``Software`` (``granpde <version>``) and
        ``Source`` (the ``granpde`` command line that ran, with the function,
        or the function called from Python).
    """
    command = running_command()
    return {
        "Title": _title(fig),
        "Description": _plain(description),
        "Software": f"granpde {__version__}",
        "Source": f"granpde {command} ({source})" if command is not None else source,
    }


def _save(
    fig: Figure,
    path: str | os.PathLike,
    *,
    source: str,
    description: str = "",
) -> Path:
    """Save ``fig`` (format from the suffix, PNG if none) and return its path.

    Written atomically (:func:`granpde.io.atomic.write_via`): a full disk or a
    kill leaves the previous figure or none, never a truncated one; a full
    disk is a :class:`~granpde.core.errors.DiskFullError` naming the file. A
    PNG carries :func:`png_metadata` in text chunks (the pixels are the same
    as without them).

    Args:
        fig: the figure.
        path: the file.
        source: the function that drew it (for the PNG's ``Source``).
        description: the case shown (for the PNG's ``Description``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = path.suffix[1:].lower() or "png"
    extra = {}
    if fmt == "png":
        extra["metadata"] = png_metadata(fig, description, source)
    return write_via(
        path, lambda staged: _print(fig, staged, fmt, **extra), overwrite=True
    )


def _print(fig: Figure, path: Path, fmt: str, **kwargs) -> None:
    """``fig.savefig(path, dpi=DPI, format=fmt, **kwargs)``, the figure laid
    out once.

    With a layout engine, ``savefig`` first draws the whole figure without
    rendering it (the layout engine runs at the start of that draw), then
    draws it again, without the engine, to render it. For a PNG of a figure
    on a bare Agg canvas (no window) the engine is run here directly, at the
    saving resolution as in that first draw, and the figure saved without an
    engine: the same pixels (106 saves of the suite's figures compared with
    ``savefig``'s own, all equal; ``test_the_metadata_leave_the_pixels_alone``
    keeps comparing them) without the draw that renders nothing, 13-17 % of
    a save (median of 9: profiles 0.281 -> 0.243 s, space-time 0.586 ->
    0.495 s, residual 0.470 -> 0.391 s). The figure keeps its engine. Its
    renderer gets the mathtext parser of the figures saved before it
    (:func:`_share_mathtext`): a further 5-22 % (median of 9: profiles
    0.275 -> 0.260 s, space-time 0.580 -> 0.498 s, residual 0.461 -> 0.361 s).

    Args:
        fig: the figure.
        path: the file.
        fmt: its format (``"png"``, ``"pdf"``, ...).
        **kwargs: passed to ``savefig`` (the PNG's ``metadata``).
    """
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    engine = fig.get_layout_engine()
    if (
        fmt != "png"
        or engine is None
        or fig.canvas.manager is not None  # a window: savefig keeps it as it is
        or type(fig.canvas) is not FigureCanvasAgg
    ):
        fig.savefig(path, dpi=DPI, format=fmt, **kwargs)
        return
    dpi = fig.dpi
    fig.set_dpi(DPI)
    try:
        _share_mathtext(fig.canvas.get_renderer())
        if fig.axes:
            # as Figure.draw runs it: only with axes, a ValueError ignored
            try:
                engine.execute(fig)
            except ValueError:
                pass
        # no engine at all ("none" leaves a placeholder, and savefig draws
        # once more for any engine); None is none only with these two off
        with matplotlib.rc_context(_NO_LAYOUT):
            fig.set_layout_engine(None)
        try:
            fig.savefig(path, dpi=DPI, format=fmt, **kwargs)
        finally:
            fig.set_layout_engine(engine)
    finally:
        fig.set_dpi(dpi)


#: the mathtext parsers of the figures :func:`_print` saves, one per setting
#: of the ``mathtext.*`` rcParams (see :func:`_share_mathtext`)
_MATHTEXT: dict = {}


def _share_mathtext(renderer: RendererAgg) -> None:
    """Give ``renderer`` (an Agg renderer) the mathtext parser of granpde's
    figures saved under the same ``mathtext.*`` rcParams.

    Each Agg renderer has a parser of its own, and the parser caches what it
    parsed (the layout of ``$\\phi$``, ``$10^{-3}$``, ... at a size and dpi)
    per parser: each new figure parsed all its mathtext again, 10 ms a
    string. One parser for all keeps that cache across figures. The cache's
    key holds the text, font properties, dpi and hinting, not the
    ``mathtext.*`` rcParams the parse also reads (``mathtext.default``, the
    fontset's fonts), so the parsers are shared per setting of those: the
    same pixels.

    Args:
        renderer: the renderer of the figure being saved.
    """
    import matplotlib

    own = getattr(renderer, "mathtext_parser", None)
    if own is None:  # a matplotlib without it: each renderer keeps its own
        return
    rc = matplotlib.rcParams
    # the keys first: reading every value would read "backend" too, which
    # chooses one (a command must leave the process's backend as it was)
    setting = tuple(
        (k, repr(rc[k])) for k in sorted(rc.keys()) if k.startswith("mathtext.")
    )
    renderer.mathtext_parser = _MATHTEXT.setdefault(setting, own)
