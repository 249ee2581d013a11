"""Steady and relaxed profiles U(y) and phi(y) of one or several cases
(:func:`plot_profiles`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from ..io.netcdf import last_frame
from .backend import _new_figure, _save
from .labels import U_LABEL, Y_LABEL, case_description, symbols

__all__ = ["N_MARKERS", "plot_profiles"]
#: about this many relaxation markers per curve in :func:`plot_profiles`
N_MARKERS = 18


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
    described = steady if steady is not None else relaxed
    return _save(
        fig,
        path,
        source="granpde.plot_profiles",
        description=case_description(described, f"cases: {'; '.join(labels)}"),
    )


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
