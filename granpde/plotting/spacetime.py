"""Figures of one relaxation over time: space-time images of U and phi
(:func:`plot_spacetime`) and the relative residual (:func:`plot_residual`),
both on a log time axis.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

from .backend import _new_figure, _save
from .labels import PHI_LABEL, T_LABEL, Y_LABEL, _caption, case_description

__all__ = ["plot_spacetime", "plot_residual"]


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
    return _save(
        fig, path, source="granpde.plot_spacetime", description=case_description(traj)
    )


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
    return _save(
        fig, path, source="granpde.plot_residual", description=case_description(traj)
    )
