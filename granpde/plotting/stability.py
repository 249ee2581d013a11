"""Figures of the stability analyses: the leading eigenvalues and modes of
the relaxation's linearisation (:func:`plot_stability`) and a branch of
steady states with its folds and stability (:func:`plot_branch`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

from .backend import _new_figure, _save
from .labels import (
    Y_LABEL,
    _parameter_label,
    all_params_line,
    case_caption,
    case_description,
    footer,
)

__all__ = ["plot_stability", "plot_branch"]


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
    return _save(
        fig, path, source="granpde.plot_stability", description=case_description(ds)
    )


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
        3 if has_rate else 2, width=15.0 if has_rate else 11.0, height=4.8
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
    ax_U.set_ylabel("peak U (dimensionless)")
    ax_phi.set_ylabel(r"$\phi$ at the plates (dimensionless)")
    ax_phi.legend(fontsize="small", loc="best")
    if has_rate:
        ax_g = fig.axes[2]
        ax_g.plot(x, rate, "o-", color="C3", ms=3)
        ax_g.axhline(0.0, color="0.5", lw=0.8)
        for value in folds:
            ax_g.axvline(float(value), color="k", lw=0.8, ls=":")
        ax_g.set_xlabel(_parameter_label(name))
        # the relaxation's clock: time of U, pseudo-time of phi
        ax_g.set_ylabel("leading growth rate (dimensionless)")
        ax_g.set_title(
            r"of the relaxation, per unit t (time of U, pseudo-time of $\phi$)",
            fontsize="small",
        )
        ax_g.grid(alpha=0.3)
    stable = np.isfinite(rate) & (rate < 0)
    fig.suptitle(
        f"branch of steady states in {_parameter_label(name, unit=False)}, "
        f"starting from {case_caption(ds.attrs) or 'a case'}\n"
        f"{ds.sizes['point']} points, {len(folds)} fold(s), "
        f"{int(stable.sum())} stable; solid: stable, dashed: unstable, "
        "dotted: growth rate not computed",
        fontsize="medium",
    )
    footer(fig, all_params_line(ds.attrs), "start: ")
    shown = f"branch in {name}" + (
        f" from {x[0]:g} to {x[-1]:g}, {x.size} points" if x.size else ", no point"
    )
    return _save(
        fig,
        path,
        source="granpde.plot_branch",
        description=case_description(ds, shown),
    )
