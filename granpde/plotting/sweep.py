"""Maps of a parameter sweep: peak velocity and phi at the bottom plate over
the swept values (:func:`plot_sweep_maps`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

from .backend import _new_figure, _save
from .labels import (
    _parameter_label,
    all_params_line,
    case_description,
    footer,
    symbols,
)

__all__ = ["plot_sweep_maps"]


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
    fig = _new_figure(2, width=11.0, height=4.8)
    _sweep_caption(fig, ds, swept)
    for ax, field, label in zip(
        fig.axes,
        (peak, bottom),
        ("peak U (dimensionless)", r"$\phi$ at the bottom plate (dimensionless)"),
        strict=True,
    ):
        if len(swept) == 1:
            ax.plot(np.arange(field.sizes[swept[0]]), field.values, "o-")
            _value_ticks(ax.set_xticks, field, swept[0])
            ax.set_xlabel(_parameter_label(swept[0]))
            ax.set_ylabel(label)
        else:
            a, b = swept[:2]
            img = ax.imshow(field.transpose(b, a).values, origin="lower", aspect="auto")
            _value_ticks(ax.set_xticks, field, a)
            _value_ticks(ax.set_yticks, field, b)
            ax.set_xlabel(_parameter_label(a))
            ax.set_ylabel(_parameter_label(b))
            fig.colorbar(img, ax=ax, label=label)
        ax.set_title(label)
    return _save(
        fig,
        path,
        source="granpde.plot_sweep_maps",
        description=case_description(ds, _slice_shown(ds, swept)),
    )


def _sweep_caption(fig, ds: xr.Dataset, swept: list[str]) -> None:
    """Title: which solver's fields, over what, and the slice of a sweep of
    more than two dimensions; footer: the parameters held fixed."""
    solver = "steady solver" if "U" in ds else "relaxation"
    over = " and ".join(_parameter_label(d, unit=False) for d in swept[:2])
    title = f"sweep over {over} ({solver})"
    if len(swept) > 2:  # which slice of the higher-dimensional study this is
        at = "; ".join(_slice_item(d, ds[d].values) for d in swept[2:])
        title += f"\nslice shown: {at}"
    fig.suptitle(title)
    footer(fig, all_params_line(ds.attrs, set(swept)), "held fixed: ")


def _slice_item(d: str, values) -> str:
    """``"$N = 0.2$ (the first of 0.2, 0.6)"``; a zipped group (``B31,B32``,
    labelled ``"1,5"``) as ``"($B_{31}$, $B_{32}$) = (1,5) (the first of ...)"``."""
    if "," not in d:
        first = symbols(f"{d} = {_value(values[0])}")
        return f"{first} (the first of {', '.join(_value(v) for v in values)})"
    names = ", ".join(_parameter_label(n, unit=False) for n in d.split(","))
    labels = ", ".join(f"({v})" for v in values)
    return f"({names}) = ({values[0]}) (the first of {labels})"


def _value(v) -> str:
    """A swept value: a number as ``%g``, a zipped group's label as it is."""
    return f"{v:g}" if isinstance(v, (int, float, np.number)) else str(v)


def _slice_shown(ds: xr.Dataset, swept: list[str]) -> str:
    """Which part of the sweep the maps show, in words."""
    shown = f"shown over {' x '.join(swept[:2])}"
    for d in swept[2:]:
        values = ", ".join(_value(v) for v in ds[d].values)
        shown += f", at {d} = {_value(ds[d].values[0])} (the first of {d} = {values})"
    return shown
