"""Figures and animations of steady and relaxed granular-flow profiles.

Every function that writes a file draws on a bare :class:`matplotlib.figure.Figure`
with an Agg canvas, so it never touches pyplot's global state and works without a
display. Only :class:`ProfilePlotTracker` with ``show=True`` uses pyplot. matplotlib
is imported inside the functions, so ``import granpde`` stays fast.
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr
from pde.tools.parse_duration import parse_duration
from pde.trackers.base import TrackerBase
from pde.trackers.interrupts import RealtimeInterrupts

from ..core.deprecation import renamed_keyword
from ..core.params import Params
from ..io.files import write_via
from ..io.netcdf import last_frame

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "plot_profiles",
    "plot_spacetime",
    "plot_residual",
    "write_animation",
    "plot_sweep_maps",
    "plot_stress_map",
    "plot_work_precision",
    "ProfilePlotTracker",
    "FrameInterrupts",
    "has_display",
]

#: resolution of the saved figures
DPI = 120
#: about this many relaxation markers per curve in :func:`plot_profiles`
N_MARKERS = 18
#: animation suffixes and the matplotlib writer each needs
ANIMATION_SUFFIXES = (".gif", ".mp4")
#: bar colours of the outcomes in :func:`plot_stress_map`, in order
OUTCOME_COLOURS = (
    "tab:green",
    "tab:orange",
    "tab:red",
    "black",
    "tab:purple",
    "tab:blue",
    "magenta",
)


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

    Written atomically (:func:`granpde.io.files.write_via`): a full disk or a
    kill leaves the previous figure or none, never a truncated one; a full
    disk is a :class:`~granpde.io.files.DiskFullError` naming the file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = path.suffix[1:].lower() or "png"
    return write_via(
        path, lambda staged: fig.savefig(staged, dpi=DPI, format=fmt), overwrite=True
    )


#: the paper's symbols (matplotlib mathtext) of the parameters' code names
SYMBOLS = {
    "B31": r"B_{31}",
    "B32": r"B_{32}",
    "k": r"k",
    "M1": r"M_1",
    "M2": r"M_2",
    "Bp": r"B_p",
    "Br": r"B_r",
    "phi_c": r"\phi_c",
    "S": r"S",
    "alpha_deg": r"\alpha",
    "alpha": r"\alpha",
    "G": r"G",
    "N": r"N",
    "2M1+M2": r"2M_1 + M_2",
}
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_ASSIGNMENT = None  # compiled on first use (re is cheap, the table is not)

#: what the axes of every profile figure show
Y_LABEL = "y (dimensionless)"
U_LABEL = "U (dimensionless)"
PHI_LABEL = r"volume fraction $\phi$"
#: the relaxation's clock: physical time of U, pseudo-time of phi (the phi
#: equation's rate is scaled by the mobility)
T_LABEL = r"t (dimensionless): time of U, pseudo-time of $\phi$"


def symbols(text: str) -> str:
    """Code names in a label as the paper's symbols, in mathtext:
    ``"2M1+M2 = 3, alpha_deg = 20"`` -> ``"$2M_1 + M_2 = 3$, $\\alpha = 20^\\circ$"``.

    ``NAME = VALUE`` pairs of known names (an angle with its degree sign; a
    trailing ``deg`` is taken as that unit) and bare ``2M1+M2`` or ``phi_c``
    are converted; the rest of the text stays.
    """
    import re

    global _ASSIGNMENT
    if _ASSIGNMENT is None:
        names = "|".join(re.escape(k) for k in sorted(SYMBOLS, key=len, reverse=True))
        _ASSIGNMENT = (
            re.compile(rf"(?<![\w$])({names}) = ({_NUMBER})(?: deg\b)?"),
            re.compile(r"(?<![\w$\\])(2M1\+M2|phi_c)(?![\w$])"),
        )
    pair, bare = _ASSIGNMENT

    def assignment(m) -> str:
        name, value = m.group(1), m.group(2)
        unit = r"^\circ" if name.startswith("alpha") else ""
        return f"${SYMBOLS[name]} = {value}{unit}$"

    out = pair.sub(assignment, text)
    return bare.sub(lambda m: f"${SYMBOLS[m.group(1)]}$", out)


def _parameter_label(name: str) -> str:
    """A parameter's axis label: its symbol, with the angle's unit."""
    if name not in SYMBOLS:
        return name
    return f"${SYMBOLS[name]}$" + (" (degrees)" if name == "alpha_deg" else "")


def case_caption(attrs: Mapping[str, Any]) -> str:
    """The case of a result in words: the parameters that differ from the base
    case (``Params()``), in the paper's symbols, or "base case"."""

    try:
        p = Params.from_attrs(attrs)
    except (KeyError, TypeError, ValueError):
        return ""
    base = Params()
    changed = []
    c, c0 = 2 * p.M1 + p.M2, 2 * base.M1 + base.M2
    for name in Params.names():
        value = getattr(p, name)
        if name in ("M1", "M2"):
            continue
        if value != getattr(base, name):
            changed.append(f"{name} = {value:g}")
    if c != c0 or (p.M1, p.M2) != (base.M1, base.M2):
        changed.insert(0, f"2M1+M2 = {c:g}")
    return symbols(", ".join(changed)) if changed else "base case"


def all_params_line(attrs: Mapping[str, Any]) -> str:
    """Every parameter of a result, for a figure's footer."""
    try:
        p = Params.from_attrs(attrs)
    except (KeyError, TypeError, ValueError):
        return ""
    items = [f"{k} = {v:g}" for k, v in p.as_dict().items()]
    half = len(items) // 2  # two lines: the footer fits a narrow figure too
    return "\n".join(symbols(", ".join(part)) for part in (items[:half], items[half:]))


def _caption(fig: Figure, attrs: Mapping[str, Any], what: str) -> None:
    """Title (what the figure shows, for which case) and a footer with every
    parameter: a figure says what it shows without its file name."""
    case = case_caption(attrs)
    fig.suptitle(f"{what}: {case}" if case else what)
    footer = all_params_line(attrs)
    if footer:
        fig.supxlabel(footer, fontsize=7, color="0.35")


def _by_case(ds: xr.Dataset, name: str) -> xr.DataArray:
    """Variable ``name`` with a leading ``case`` dimension (added if missing).

    A trajectory variable (with a ``t`` dimension) is reduced to its last frame.
    """
    da = last_frame(ds, name)
    if "case" not in da.dims:
        da = da.expand_dims("case")
    if da.ndim != 2:
        msg = f"{name} must have dims ('case', position), got {da.dims}"
        raise ValueError(msg)
    return da.transpose("case", ...)


def _position(da: xr.DataArray) -> np.ndarray:
    """The position coordinate of a (case, position) array."""
    dim = da.dims[1]
    return np.asarray(da[dim].values if dim in da.coords else np.arange(da.shape[1]))


def plot_profiles(
    steady: xr.Dataset | None,
    relaxed: xr.Dataset | None = None,
    *,
    labels: Sequence[str],
    title: str = "",
    path: str | os.PathLike,
    phi_c: float | None = None,
) -> Path:
    """Velocity and volume-fraction profiles, the paper's two-panel layout.

    Velocity U against y on the left, volume fraction phi against y on the
    right, one colour per case. When both results are given the steady
    solutions are lines and the relaxed ones markers of the same colour.

    Args:
        steady: :func:`granpde.solve_steady` results combined along a ``case``
            dimension (dims ``("case", "y")``, variables U and phi), or None.
        relaxed: :func:`granpde.relax` results combined along ``case``: U on
            ``("case", "y_face")``, phi on ``("case", "y")``; a ``t`` dimension
            is reduced to its last frame. Or None.
        labels: legend text per case, e.g. ``["Br = -10", "Br = -5"]``.
        title: figure title.
        path: file to write (PNG unless the suffix says otherwise, 120 dpi).
        phi_c: if given, draw a thin dashed line at this volume fraction.

    Returns:
        The path written.

    Raises:
        ValueError: both results are None, or the number of labels differs
            from the number of cases.
    """

    if steady is None and relaxed is None:
        msg = "plot_profiles needs a steady or a relaxed result (both are None)"
        raise ValueError(msg)
    labels = list(labels)
    sources = {"steady": steady, "relaxed": relaxed}
    arrays = {
        key: (_by_case(ds, "U"), _by_case(ds, "phi"))
        for key, ds in sources.items()
        if ds is not None
    }
    for key, (U, _) in arrays.items():
        if U.sizes["case"] != len(labels):
            msg = (
                f"{len(labels)} labels for {U.sizes['case']} {key} cases: "
                "give one label per case"
            )
            raise ValueError(msg)
    both = len(arrays) == 2

    fig = _new_figure(2)
    ax_U, ax_phi = fig.axes
    for i in range(len(labels)):
        colour = f"C{i % 10}"
        for key, (U, phi) in arrays.items():
            for ax, da in ((ax_U, U), (ax_phi, phi)):
                y, v = _position(da), da.isel(case=i).values
                if key == "steady":
                    ax.plot(y, v, "-", color=colour, lw=1.5)
                elif both:
                    step = max(1, math.ceil(y.size / N_MARKERS))
                    ax.plot(y[::step], v[::step], "o", color=colour, ms=4, mfc="none")
                else:
                    ax.plot(y, v, "-", color=colour, lw=1.5)
    if phi_c is not None:
        _mark_level(ax_phi, phi_c, r"$\phi_c$")
    _profile_legend(fig, [symbols(x) for x in labels], steady is not None, both)
    for ax, name, long_name in (
        (ax_U, U_LABEL, "velocity"),
        (ax_phi, r"$\phi$ (dimensionless)", "volume fraction"),
    ):
        ax.set_xlabel(Y_LABEL)
        ax.set_ylabel(name)
        ax.set_title(long_name)
        ax.set_xlim(-1, 1)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(symbols(title))
    return _save(fig, path)


def _mark_level(ax, value: float, label: str) -> None:
    """A thin dashed horizontal line at ``value``, labelled at the right edge,
    below the line: inside the frame also when the line runs along its top
    (phi_c over a packed layer; above the line the label was clipped)."""
    ax.axhline(value, color="0.4", ls="--", lw=0.8, label=None)
    ax.annotate(
        label,
        (1.0, value),
        xycoords=("axes fraction", "data"),
        xytext=(-4, -3),
        textcoords="offset points",
        ha="right",
        va="top",
        color="0.4",
        annotation_clip=False,
    )


def _profile_legend(fig, labels, has_steady: bool, both: bool) -> None:
    """One legend entry per case, below the panels (never over a curve)."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D(
            [],
            [],
            color=f"C{i % 10}",
            ls="-" if has_steady else "none",
            marker="o" if both else None,
            mfc="none",
            ms=4,
            label=label,
        )
        for i, label in enumerate(labels)
    ]
    if both:
        title = "lines: steady solver, markers: relaxation"
    else:
        title = "steady solver" if has_steady else "relaxation"
    fig.legend(
        handles=handles,
        title=title,
        fontsize="small",
        loc="outside lower center",
        ncol=min(len(handles), 4),
    )


def _edges(x: np.ndarray, *, log: bool = False, clip=None) -> np.ndarray:
    """Cell edges around the points ``x`` (geometric midpoints if ``log``)."""
    x = np.asarray(x, dtype=float)
    if x.size == 1:
        return x * np.array([0.5, 2.0]) if log else x + np.array([-0.5, 0.5])
    u = np.log(x) if log else x
    mid = 0.5 * (u[1:] + u[:-1])
    e = np.concatenate([[2 * u[0] - mid[0]], mid, [2 * u[-1] - mid[-1]]])
    e = np.exp(e) if log else e
    if clip is not None:
        e = np.clip(e, *clip)
    return e


def _positive_frames(traj: xr.Dataset) -> xr.Dataset:
    """The frames with t > 0 and strictly increasing t, for a log time axis."""
    t = np.asarray(traj["t"].values, dtype=float)
    keep, last = [], 0.0
    for i, ti in enumerate(t):
        if ti > last:
            keep.append(i)
            last = ti
    if not keep:
        msg = "the trajectory has no frame with t > 0 to plot on a log time axis"
        raise ValueError(msg)
    return traj.isel(t=keep)


def plot_spacetime(traj: xr.Dataset, path: str | os.PathLike) -> Path:
    """Space-time images of U and phi during a relaxation.

    Position y runs horizontally, time t vertically on a log scale (the t = 0
    frame is left out).

    Args:
        traj: a :func:`granpde.relax` result (``U(t, y_face)``, ``phi(t, y)``).
        path: file to write (PNG unless the suffix says otherwise).

    Returns:
        The path written.

    Raises:
        ValueError: no frame with t > 0.
    """
    frames = _positive_frames(traj)
    t_edges = _edges(frames["t"].values, log=True)
    fig = _new_figure(2, height=4.6)
    clocks = ("time t (dimensionless)", "pseudo-time t (dimensionless)")
    for ax, name, label, clock in zip(
        fig.axes,
        ("U", "phi"),
        ("velocity U (dimensionless)", PHI_LABEL),
        clocks,
        strict=True,
    ):
        da = frames[name]
        ydim = da.dims[1]
        y_edges = _edges(da[ydim].values, clip=(-1.0, 1.0))
        mesh = ax.pcolormesh(
            y_edges, t_edges, da.values, shading="flat", cmap="viridis"
        )
        ax.set_yscale("log")
        ax.set_xlabel(Y_LABEL)
        ax.set_ylabel(clock)
        ax.set_title(label)
        fig.colorbar(mesh, ax=ax, label=label)
    _caption(fig, traj.attrs, "relaxation")
    return _save(fig, path)


def plot_residual(traj: xr.Dataset, path: str | os.PathLike) -> Path:
    """The relaxation's residual against time, on log-log axes.

    Args:
        traj: a :func:`granpde.relax` result with ``residual(t)``; the steady
            tolerance ``attrs["tol"]``, if present, is drawn dashed.
        path: file to write (PNG unless the suffix says otherwise).

    Returns:
        The path written.

    Raises:
        ValueError: the trajectory has no frame with t > 0.
    """
    frames = _positive_frames(traj)
    t, res = frames["t"].values, frames["residual"].values
    fig = _new_figure(1, width=6.5, height=4.8)
    (ax,) = fig.axes
    ax.plot(t, res, "o-", ms=3, label="relative residual of the relaxation")
    tol = traj.attrs.get("tol")
    if tol is not None and np.isfinite(tol) and tol > 0:
        ax.axhline(
            tol,
            color="0.3",
            ls="--",
            lw=1,
            label=f"its stopping tolerance tol = {tol:g}",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(T_LABEL)
    ax.set_ylabel("relative residual (dimensionless)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small")
    _caption(fig, traj.attrs, "residual")
    return _save(fig, path)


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
    footer = all_params_line(traj.attrs)
    if footer:
        fig.supxlabel(footer, fontsize=7, color="0.35")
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


def _sweep_fields(ds: xr.Dataset) -> tuple[list[str], xr.DataArray, xr.DataArray]:
    """(swept dimensions, peak U, phi at the bottom plate) of a sweep result.

    The relaxation's fields are used when the steady ones are missing; swept
    dimensions past the second are taken at their first value.
    """
    steady = "U" in ds
    U = ds["U"] if steady else ds["U_relax"]
    phi = ds["phi"] if steady else ds["phi_relax"]
    space = next(d for d in U.dims if d in ("y", "y_face"))
    pspace = next(d for d in phi.dims if d in ("y", "y_cell"))
    swept = [str(d) for d in U.dims if d != space]
    if not swept:
        msg = f"plot_sweep_maps needs a swept dimension, U has dims {U.dims}"
        raise ValueError(msg)
    peak = U.max(space)
    bottom = phi.isel({pspace: 0})
    for d in swept[2:]:
        peak, bottom = peak.isel({d: 0}), bottom.isel({d: 0})
    return swept, peak, bottom


def _value_ticks(set_ticks, field: xr.DataArray, dim: str) -> None:
    """Label the ticks 0, 1, ... of ``dim`` with its coordinate values."""
    set_ticks(range(field.sizes[dim]), [str(v) for v in field[dim].values], fontsize=7)


def plot_sweep_maps(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Peak velocity and phi at the bottom plate over a sweep.

    One swept dimension gives two line plots; two or more give two colour maps
    over the first two (further dimensions at their first value).

    Args:
        ds: a :func:`granpde.sweep` result (U and phi, or U_relax and phi_relax,
            with one dimension per swept parameter or group).
        path: file to write (PNG unless the suffix says otherwise).

    Returns:
        The path written.

    Raises:
        ValueError: the result has no swept dimension.
    """
    swept, peak, bottom = _sweep_fields(ds)
    fig = _new_figure(2, width=11.0)
    if len(swept) > 2:  # which slice of the higher-dimensional study this is
        fixed = ", ".join(f"{d} = {ds[d].values[0]}" for d in swept[2:])
        fig.suptitle(
            symbols(f"slice at the first value of the further dimensions: {fixed}")
        )
    for ax, field, label in zip(
        fig.axes,
        (peak, bottom),
        ("peak U (dimensionless)", r"$\phi$ at the bottom plate"),
        strict=True,
    ):
        if len(swept) == 1:
            ax.plot(np.arange(field.sizes[swept[0]]), field.values, "o-")
            _value_ticks(ax.set_xticks, field, swept[0])
            ax.set_xlabel(symbols(swept[0]))
            ax.set_ylabel(label)
        else:
            a, b = swept[:2]
            img = ax.imshow(field.transpose(b, a).values, origin="lower", aspect="auto")
            _value_ticks(ax.set_xticks, field, a)
            _value_ticks(ax.set_yticks, field, b)
            ax.set_xlabel(SYMBOLS.get(a) and f"${SYMBOLS[a]}$" or a)
            ax.set_ylabel(SYMBOLS.get(b) and f"${SYMBOLS[b]}$" or b)
            fig.colorbar(img, ax=ax, label=label)
        ax.set_title(label)
    return _save(fig, path)


def _share(flags: Sequence[bool]) -> float:
    """The fraction of true flags, 0 for none."""
    return float(np.mean(flags)) if len(flags) else 0.0


def plot_stress_map(
    rows: Sequence[Mapping[str, Any]],
    path: str | os.PathLike,
    *,
    levels: Mapping[str, Sequence[float]],
    outcomes: Sequence[str],
    solvers: Sequence[str] = ("steady", "relax"),
) -> Path:
    """Share of each outcome per parameter level, one row of bars per solver.

    Args:
        rows: :func:`granpde.studies.stress.run_case` results: the parameter values
            under the names in ``levels`` and each solver's outcome.
        path: file to write (PNG unless the suffix says otherwise).
        levels: the levels of each parameter (one column of axes each).
        outcomes: the outcome classes, stacked in this order.
        solvers: the row keys of the solvers' outcomes.

    Returns:
        The path written.

    Raises:
        ValueError: more outcomes than :data:`OUTCOME_COLOURS`.
    """
    if len(outcomes) > len(OUTCOME_COLOURS):
        msg = (
            f"plot_stress_map draws at most {len(OUTCOME_COLOURS)} outcomes, "
            f"got {len(outcomes)}: {list(outcomes)}"
        )
        raise ValueError(msg)
    fig = _new_figure(
        len(levels), nrows=len(solvers), width=16.0, height=6.0, sharey=True
    )
    axes = np.reshape(np.array(fig.axes, dtype=object), (len(solvers), len(levels)))
    for r_i, solver in enumerate(solvers):
        axes[r_i, 0].set_ylabel("share of cases")
        for c_i, (name, values) in enumerate(levels.items()):
            ax = axes[r_i, c_i]
            bottom = np.zeros(len(values))
            for outcome, colour in zip(outcomes, OUTCOME_COLOURS, strict=False):
                share = np.array(
                    [
                        _share([r[solver] == outcome for r in rows if r[name] == v])
                        for v in values
                    ]
                )
                ax.bar(
                    range(len(values)),
                    share,
                    bottom=bottom,
                    color=colour,
                    label=outcome if (r_i, c_i) == (0, 0) else None,
                )
                bottom += share
            ax.set_xticks(range(len(values)), [f"{v:g}" for v in values], fontsize=7)
            ax.set_title(f"{solver}: {name}", fontsize=9)
    fig.legend(loc="outside lower center", ncol=len(outcomes), fontsize=8)
    return _save(fig, path)


def _work_precision_series(
    rows: Sequence[Mapping[str, Any]], case: str
) -> dict[str, list[Mapping[str, Any]]]:
    """The converged rows of ``case`` by curve: solver, or the tolerance series."""
    series: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        if r["case"] != case or r["status"] != "converged":
            continue
        key = r["solver"] if r["series"] != "relax tolerance" else "ros2 n=256, tol"
        series.setdefault(key, []).append(r)
    return series


def plot_work_precision(
    rows: Sequence[Mapping[str, Any]], case: str, path: str | os.PathLike
) -> Path:
    """Wall time against error of every solver path for one case, log-log.

    Args:
        rows: :func:`granpde.studies.bench.run_bench` rows (``case``, ``series``,
            ``solver``, ``n``, ``time_s``, ``error``, ``status``); the relaxation
            points are labelled with n, timed-out runs drawn as dotted lower
            bounds.
        case: the case to draw.
        path: file to write (PNG unless the suffix says otherwise).

    Returns:
        The path written.
    """
    fig = _new_figure(1, width=9.5, height=5.0)
    (ax,) = fig.axes
    for key, rs in _work_precision_series(rows, case).items():
        ax.loglog([r["error"] for r in rs], [r["time_s"] for r in rs], "o-", label=key)
        if key.startswith(("granpde", "py-pde")):
            for j, r in enumerate(rs):
                # above and below the line in turn: neighbouring n no longer
                # print over each other
                ax.annotate(
                    str(r["n"]),
                    (r["error"], r["time_s"]),
                    fontsize=6,
                    xytext=(3, 3) if j % 2 == 0 else (3, -8),
                    textcoords="offset points",
                )
    for r in rows:
        if r["case"] == case and r["status"] == "timeout":
            ax.axhline(r["time_s"], ls=":", color="gray")
            ax.text(
                ax.get_xlim()[0],
                r["time_s"],
                f" {r['solver']} n={r['n']}: > cap",
                fontsize=7,
                va="bottom",
            )
    ax.set_xlabel("max error vs steady solution (tol 1e-10)")
    ax.set_ylabel("wall time [s] (median of warm runs)")
    ax.set_title(f"work-precision, {case} (labels: n)")
    ax.grid(True, which="both", alpha=0.3)
    # beside the axes: inside, it covered the "> cap" notes at the left
    fig.legend(fontsize="small", loc="outside right upper")
    return _save(fig, path)


def _seconds(duration: float | str) -> float:
    """``duration`` in seconds, read as py-pde's RealtimeInterrupts reads it
    (NaN where it is not a duration, for the caller's message)."""
    try:
        return float(duration)
    except (TypeError, ValueError):
        pass
    try:
        return parse_duration(str(duration)).total_seconds()
    except ValueError:
        return math.nan


class FrameInterrupts(RealtimeInterrupts):
    """Interrupts about ``duration`` seconds of computation apart.

    py-pde's :class:`~pde.trackers.interrupts.RealtimeInterrupts` spaces
    interrupts by wall time including the time the tracker itself spends; once
    a frame takes longer than ``duration`` (a slow disk, a loaded machine) it
    shrinks its step to the floor and draws a frame at nearly every step: a
    32-cell relaxation took 210 s instead of 1.5 s that way. Here the time the
    tracker reports through :meth:`handled` is left out of the spacing, and
    the spacing grows to at least the last frame's cost, so drawing takes at
    most about half of a run.

    Attributes:
        duration: the computation time between frames [s].
    """

    def __init__(self, duration: float | str = 0.5, dt_initial: float = 0.01):
        """Set the spacing.

        Args:
            duration: seconds of computation between frames (positive), or a
                duration as py-pde parses it (``"2"``, ``"0:00:30"``).
            dt_initial: the spacing in simulation time the adaptation
                starts from (positive); the first interrupt is at the
                start time, and each spacing after it is adapted.
        """
        seconds = _seconds(duration)
        if not (math.isfinite(seconds) and seconds > 0):
            msg = (
                f"FrameInterrupts: duration={duration!r} must be a positive "
                "number of seconds or a duration such as '0:00:30'"
            )
            raise ValueError(msg)
        if not (math.isfinite(dt_initial) and dt_initial > 0):
            msg = (
                f"FrameInterrupts: dt_initial={dt_initial!r} must be a positive number"
            )
            raise ValueError(msg)
        super().__init__(seconds, dt_initial=dt_initial)
        self._target = self.duration
        self._spent = 0.0

    def handled(self, seconds: float) -> None:
        """Report that the tracker spent ``seconds`` on the last frame."""
        self._spent += max(0.0, seconds)
        self._target = max(self.duration, seconds)

    def next(self, t: float) -> float:
        """The next simulation time to interrupt at."""
        if self._last_time is not None:
            # the frame's own cost does not count as computation time
            self._last_time += self._spent
        self._spent = 0.0
        duration, self.duration = self.duration, self._target
        try:
            return super().next(t)
        finally:
            self.duration = duration


class ProfilePlotTracker(TrackerBase):
    """A py-pde tracker that plots U(y) and phi(y) while a relaxation runs.

    Pass it to :func:`granpde.relax` as ``trackers=[ProfilePlotTracker(...)]``.
    With ``show`` it draws into a pyplot window; with ``out_dir`` it writes
    numbered PNG frames ``frame_0000.png``, ... (and a final one when the run
    ends). Their paths are collected in :attr:`frames`.

    It was called ``LivePlotTracker``, which is py-pde's name for a tracker with
    another signature (``pde.trackers.LivePlotTracker`` plots a field); that
    name is a deprecated alias.

    Attributes:
        out_dir: folder of the PNG frames, or None.
        show: whether a pyplot window is updated.
        frames: the frame files written so far.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike | None = None,
        interrupts: Any = None,
        show: bool | None = None,
        *,
        outdir: str | os.PathLike | None = None,
        case: str = "",
    ):
        """Set up the tracker (the figure is made in :meth:`initialize`).

        Args:
            out_dir: folder for PNG frames (created when the first is written).
            interrupts: when to plot, any py-pde interrupt specification
                (default: :class:`FrameInterrupts`, the initial state, then
                every 0.5 s of computation); a duration string such as
                ``"2"`` is :class:`FrameInterrupts` of that duration too.
            show: update a window on screen (default: when a display is
                available and matplotlib's backend is interactive).
            outdir: deprecated name of ``out_dir``.
            case: the case in words, for the frames' title (e.g.
                :func:`case_caption` of the parameters).
        """
        out_dir = renamed_keyword(
            "ProfilePlotTracker", "outdir", outdir, "out_dir", out_dir
        )
        self.case = case
        if interrupts is None:
            interrupts = FrameInterrupts(0.5, dt_initial=1e-2)
        elif isinstance(interrupts, str) and not interrupts.startswith("geometric"):
            # py-pde reads such a string as wall time between frames, frames
            # included (RealtimeInterrupts): spaced by computation instead
            interrupts = FrameInterrupts(interrupts, dt_initial=1e-2)
        super().__init__(interrupts=interrupts)
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.show = (
            (has_display() and _interactive_backend()) if show is None else bool(show)
        )
        self.frames: list[Path] = []
        self._fig: Figure | None = None
        self._state = None
        self._t = math.nan

    def _heading(self, t: float) -> str:
        what = f"relaxation of {self.case}: " if self.case else ""
        return f"{what}t = {t:.4g} (time of U, pseudo-time of $\\phi$)"

    @staticmethod
    def _profiles(state) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(y_face, U at all faces, y at cell centres, phi) from a py-pde state."""
        phi = np.array(state.data[0], dtype=float)
        n = phi.size
        y_c = -1.0 + (np.arange(n) + 0.5) * 2.0 / n
        y_f = -1.0 + np.arange(n + 1) * 2.0 / n
        U = np.append(np.asarray(state.data[1], dtype=float), 0.0)  # top plate
        return y_f, U, y_c, phi

    def initialize(self, state, info: dict | None = None) -> float:
        """Make the figure for ``state``.

        Args:
            state: the py-pde FieldCollection (phi at cell centres, U at the
                lower cell faces).
            info: extra information from the simulation.

        Returns:
            The first time the tracker wants to handle the state.
        """
        if self.show:
            import matplotlib

            if not has_display():
                matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            plt.ion()
            fig, _ = plt.subplots(1, 2, figsize=(9.0, 4.0), layout="constrained")
        else:
            fig = _new_figure(2, width=9.0, height=4.0)
        ax_U, ax_phi = fig.axes
        y_f, U, y_c, phi = self._profiles(state)
        (self._line_U,) = ax_U.plot(y_f, U, "C0-")
        (self._line_phi,) = ax_phi.plot(y_c, phi, "C1-")
        for ax, name in ((ax_U, U_LABEL), (ax_phi, r"$\phi$ (dimensionless)")):
            ax.set_xlim(-1, 1)
            ax.set_xlabel(Y_LABEL)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
        if self.case:
            fig.supxlabel(self.case, fontsize=7, color="0.35")
        self._title = fig.suptitle(self._heading(0.0))
        self._fig, self._state, self._t = fig, state, 0.0
        if self.show:
            import matplotlib.pyplot as plt

            plt.show(block=False)
        return super().initialize(state, info)

    def _update(self, state, t: float) -> None:
        y_f, U, y_c, phi = self._profiles(state)
        self._line_U.set_data(y_f, U)
        self._line_phi.set_data(y_c, phi)
        for ax in self._fig.axes:
            ax.relim()
            ax.autoscale_view(scalex=False)
        self._title.set_text(self._heading(t))

    def _write_frame(self) -> None:
        if self.out_dir is None:
            return
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"frame_{len(self.frames):04d}.png"
        # atomic as every figure: a full disk or a kill leaves no half frame
        write_via(path, lambda staged: self._fig.savefig(staged, dpi=DPI), True)
        self.frames.append(path)

    def handle(self, state, t: float) -> None:
        """Redraw with ``state`` at time ``t`` and show or save it.

        Args:
            state: the current py-pde state.
            t: its time.
        """
        start = time.monotonic()
        self._state, self._t = state, t
        self._update(state, t)
        if self.show:
            import matplotlib.pyplot as plt

            plt.pause(0.001)
        self._write_frame()
        if isinstance(self.interrupt, FrameInterrupts):
            self.interrupt.handled(time.monotonic() - start)

    def finalize(self, info: dict | None = None) -> None:
        """Draw the last state and save it as the final frame.

        Args:
            info: the controller's diagnostics (its ``t_final`` labels the frame).
        """
        if self._fig is None:
            return
        t = (info or {}).get("controller", {}).get("t_final", self._t)
        if self._state is not None:
            # py-pde evolves the state in place: this is the final state
            self._update(self._state, float(t))
        if self.show:
            import matplotlib.pyplot as plt

            plt.pause(0.001)
        self._write_frame()


# -- sensitivities and fits (calibration) ---------------------------------------------
def plot_sensitivity(sens: xr.Dataset, path: str | os.PathLike) -> Path:
    """Normalised sensitivities of U and phi, one curve per parameter.

    Args:
        sens: a :func:`granpde.sensitivity` Dataset.
        path: file to write.

    Returns:
        The path written.
    """
    fig = _new_figure(2, width=11.0, height=4.6)
    ax_U, ax_phi = fig.axes
    styles = ["-", "--", ":", "-."]
    for i, name in enumerate(sens["param"].values):
        style = {"color": f"C{i % 10}", "ls": styles[(i // 10) % 4], "lw": 1.4}
        ax_U.plot(
            sens["y_face"].values,
            sens["dU_dp_normalised"].isel(param=i).values,
            label=str(name),
            **style,
        )
        ax_phi.plot(
            sens["y"].values, sens["dphi_dp_normalised"].isel(param=i).values, **style
        )
    for ax, var, key in ((ax_U, "U", "dU"), (ax_phi, r"\phi", "dphi")):
        ax.set_xlabel(Y_LABEL)
        divided = (
            f"{key}_dp_normalised" not in sens
            or "comment" not in sens[f"{key}_dp_normalised"].attrs
        )
        # max|X| = 0 (no flow at alpha = 0): the curves are s_p dX/dp
        ax.set_ylabel(
            rf"$s_p\,\partial {var}/\partial p\ /\ \max|{var}|$"
            if divided
            else rf"$s_p\,\partial {var}/\partial p$  (${var} \equiv 0$)"
        )
        ax.set_xlim(-1, 1)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.grid(alpha=0.3)
    ax_U.set_title("velocity")
    ax_phi.set_title("volume fraction")
    fig.legend(
        fontsize="small",
        loc="outside right center",
        title="parameter p",
    )
    fig.suptitle(
        "relative change of the steady profile per relative change of p, "
        f"{case_caption(sens.attrs) or 'a case'} (n = {sens.attrs.get('n', '?')})",
        fontsize="medium",
    )
    return _save(fig, path)


def plot_fit(result: Any, path: str | os.PathLike) -> Path:
    """Data with error bars, the fitted profiles, and weighted residuals.

    Args:
        result: a :class:`granpde.FitResult`.
        path: file to write.

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ds = result.to_dataset()
    names = result.vars
    fig = Figure(figsize=(5.0 * len(names), 5.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(names), squeeze=False, height_ratios=[3, 1], sharex=True)
    model_y = {"U": ds["y_face"].values, "phi": ds["y_model"].values}
    for k, v in enumerate(names):
        ax, axr = axes[0, k], axes[1, k]
        sigma = ds[f"{v}_sigma"].values if f"{v}_sigma" in ds else None
        ax.errorbar(
            ds["y"].values, ds[v].values, yerr=sigma, fmt="o", ms=3.5, mfc="none",
            color="C0", ecolor="0.6", elinewidth=0.8, capsize=1.5, label="data",
        )  # fmt: skip
        ax.plot(model_y[v], ds[f"{v}_model"].values, "-", color="C3", label="fit")
        ax.set_ylabel("U" if v == "U" else r"$\phi$")
        ax.set_title("velocity" if v == "U" else "volume fraction")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
        axr.plot(ds["y"].values, ds[f"{v}_residual"].values, "o", ms=3, color="C0")
        axr.axhline(0.0, color="0.4", lw=0.8)
        axr.set_ylabel("(fit - data) / sigma")
        axr.set_xlabel(Y_LABEL)
        axr.set_xlim(-1, 1)
        axr.grid(alpha=0.3)
    text = ", ".join(
        f"{q} = {getattr(result.params, q):.4g}"
        + (f" ± {result.stderr[q]:.2g}" if math.isfinite(result.stderr[q]) else " (?)")
        for q in result.free
    )
    fig.suptitle(
        f"{symbols(text)};  reduced $\\chi^2$ = {result.reduced_chi2:.3g}",
        fontsize="medium",
    )
    return _save(fig, path)


# -- stability spectrum and branches -------------------------------------------------
def plot_stability(ds: xr.Dataset, path: str | os.PathLike, *, shown: int = 3) -> Path:
    """The spectrum of the relaxation and its slowest modes.

    Left: the eigenvalues in the complex plane, coloured by their pseudo-time
    share (1: a mode of the phi relaxation, whose rate scales with the
    mobility; 0: a mode of U in physical time). Middle and right: the U and
    phi parts of the ``shown`` slowest modes.

    Args:
        ds: a :func:`granpde.stability` Dataset.
        path: file to write.
        shown: how many modes to draw.

    Returns:
        The path written.
    """
    fig = _new_figure(3, width=13.0, height=4.2)
    ax_s, ax_U, ax_phi = fig.axes
    rate, freq = ds["growth_rate"].values, ds["frequency"].values
    share = ds["pseudo_time_share"].values if "pseudo_time_share" in ds else None
    points = ax_s.scatter(
        rate,
        freq,
        c=share if share is not None else "C0",
        cmap="coolwarm",
        # 0 (U, physical time) to 1 (phi, pseudo-time), and beyond where the
        # left/right eigenvector projection leaves [0, 1] (1.06 on the base case)
        vmin=min(0.0, float(np.nanmin(share))) if share is not None else 0.0,
        vmax=max(1.0, float(np.nanmax(share))) if share is not None else 1.0,
        s=36,
        zorder=3,
    )
    if share is not None:
        fig.colorbar(points, ax=ax_s, label=r"pseudo-time share $d\ln\lambda / d\ln m$")
    ax_s.axvline(0.0, color="0.5", lw=0.6)
    span = max(abs(float(rate.min())), abs(float(rate.max())), 1e-12)
    ax_s.set_xlim(min(-1.05 * span, 0.0), max(0.1 * span, 1.05 * float(rate.max())))
    ax_s.set_xlabel("growth rate (real part)")
    ax_s.set_ylabel("angular frequency (imaginary part)")
    ax_s.set_title(
        f"spectrum; relaxation time {float(ds['relaxation_time']):.4g}",
        fontsize="medium",
    )
    ax_s.grid(alpha=0.3)
    for i in range(min(shown, ds.sizes["mode"])):
        label = f"mode {i}: {rate[i]:.4g}" + (f" {freq[i]:+.3g}i" if freq[i] else "")
        ax_U.plot(ds["y_face"], ds["U_mode"].isel(mode=i), color=f"C{i}", label=label)
        ax_phi.plot(ds["y"], ds["phi_mode"].isel(mode=i), color=f"C{i}")
    for ax, name in ((ax_U, "U"), (ax_phi, r"\phi")):
        ax.set_xlabel(Y_LABEL)
        ax.set_ylabel(rf"eigenmode of ${name}$ (real part)")
        ax.set_xlim(-1, 1)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.grid(alpha=0.3)
    ax_U.legend(fontsize="small")
    fig.suptitle(
        f"linear stability of the steady flow of {case_caption(ds.attrs) or 'a case'} "
        f"(n = {ds.attrs.get('n', '?')}, "
        f"mobility {ds.attrs.get('mobility', 1.0):g}; the conserved-mass mode, "
        "eigenvalue 0, is excluded)",
        fontsize="medium",
    )
    return _save(fig, path)


def plot_branch(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Peak U and phi at the plates along a branch of steady states.

    Stable parts (leading growth rate < 0) are drawn solid, unstable ones
    dashed, parts without a growth rate dotted; folds are marked with a cross
    at their refined parameter value.

    Args:
        ds: a :func:`granpde.branch` Dataset.
        path: file to write.

    Returns:
        The path written.
    """
    name = ds.attrs["parameter"]
    x = ds[name].values
    rate = ds["growth_rate"].values if "growth_rate" in ds else np.full(x.size, np.nan)
    has_rate = bool(np.any(np.isfinite(rate)))
    fig = _new_figure(
        3 if has_rate else 2, width=15.0 if has_rate else 11.0, height=4.4
    )
    ax_U, ax_phi = fig.axes[:2]
    series = [
        (ax_U, ds["peak_U"].values, "C0", "peak U"),
        (ax_phi, ds["phi_bottom"].values, "C1", r"$\phi$ at the bottom plate"),
        (ax_phi, ds["phi_top"].values, "C2", r"$\phi$ at the top plate"),
    ]
    for ax, values, colour, label in series:
        for i in range(x.size - 1):
            r = (
                np.nanmax(rate[i : i + 2])
                if np.any(np.isfinite(rate[i : i + 2]))
                else np.nan
            )
            ls = ":" if not np.isfinite(r) else ("-" if r < 0 else "--")
            ax.plot(
                x[i : i + 2],
                values[i : i + 2],
                color=colour,
                ls=ls,
                lw=1.6,
                label=label if i == 0 else None,
            )
        # a branch of one point (a failure after the start) has no segment:
        # its marker carries the label, so the legend is never empty
        ax.plot(x, values, "o", color=colour, ms=3, label=None if x.size > 1 else label)
        for i in np.flatnonzero(ds["fold"].values):
            ax.plot(x[i], values[i], "x", color="k", ms=9, mew=2)
    folds = np.atleast_1d(ds.attrs.get("fold_values", []))
    for ax in (ax_U, ax_phi):
        for value in folds:
            ax.axvline(float(value), color="k", lw=0.8, ls=":")
        ax.set_xlabel(_parameter_label(name))
        ax.grid(alpha=0.3)
    ax_U.set_ylabel("peak U")
    ax_phi.set_ylabel(r"$\phi$ at the plates")
    ax_phi.legend(fontsize="small")
    if has_rate:
        ax_g = fig.axes[2]
        ax_g.plot(x, rate, "o-", color="C3", ms=3)
        ax_g.axhline(0.0, color="0.5", lw=0.8)
        for value in folds:
            ax_g.axvline(float(value), color="k", lw=0.8, ls=":")
        ax_g.set_xlabel(_parameter_label(name))
        ax_g.set_ylabel("leading growth rate of the relaxation")
        ax_g.grid(alpha=0.3)
    stable = np.isfinite(rate) & (rate < 0)
    fig.suptitle(
        f"branch of steady states in {_parameter_label(name)} from "
        f"{case_caption(ds.attrs) or 'a case'} ({ds.sizes['point']} points, "
        f"{len(folds)} fold(s), {int(stable.sum())} stable points; solid: stable, "
        "dashed: unstable)",
        fontsize="medium",
    )
    return _save(fig, path)


def __getattr__(name: str):
    # PEP 562: the old name of ProfilePlotTracker still works, with a warning
    if name == "LivePlotTracker":
        warnings.warn(
            "granpde.plotting.LivePlotTracker is deprecated (py-pde has a "
            "tracker of that name with another signature); use ProfilePlotTracker",
            DeprecationWarning,
            stacklevel=2,
        )
        return ProfilePlotTracker
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)
