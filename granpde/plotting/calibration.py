"""Figures of the calibration analyses: the sensitivities of the steady
profiles by the parameters (:func:`plot_sensitivity`) and a fit against
measured profiles (:func:`plot_fit`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import xarray as xr

from ..core.params import Params
from .backend import _new_figure, _save
from .labels import (
    U_LABEL,
    Y_LABEL,
    _parameter_label,
    all_params_line,
    case_caption,
    case_description,
    footer,
    symbols,
)

__all__ = ["plot_sensitivity", "plot_fit"]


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
            label=_parameter_label(str(name), unit=False),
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
    a = sens.attrs
    model = _model_line(a.get("method"), a.get("n", "?"), a.get("tol", "?"))
    fig.suptitle(
        "relative change of the steady profile per relative change of p "
        r"($s_p = |p|$; dimensionless)"
        f"\n{case_caption(sens.attrs) or 'a case'}, {model}",
        fontsize="medium",
    )
    footer(fig, all_params_line(sens.attrs))
    return _save(
        fig, path, source="granpde.plot_sensitivity", description=case_description(sens)
    )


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
        ax.set_ylabel(U_LABEL if v == "U" else r"$\phi$ (dimensionless)")
        ax.set_title("velocity" if v == "U" else "volume fraction")
        ax.grid(alpha=0.3)
        # U vanishes at both plates: its lower middle is free of data
        ax.legend(fontsize="small", loc="lower center" if v == "U" else "best")
        axr.plot(ds["y"].values, ds[f"{v}_residual"].values, "o", ms=3, color="C0")
        axr.axhline(0.0, color="0.4", lw=0.8)
        estimated = result.weighting.get(v) == "estimated"
        axr.set_ylabel(
            r"(fit $-$ data) / $\sigma$" + ("\n(σ estimated)" if estimated else "")
        )
        axr.set_xlabel(Y_LABEL)
        axr.set_xlim(-1, 1)
        axr.grid(alpha=0.3)
    text = ", ".join(
        f"{q} = {getattr(result.params, q):.4g}"
        + (f" ± {result.stderr[q]:.2g}" if math.isfinite(result.stderr[q]) else " (?)")
        for q in result.free
    )
    fitted = " and ".join("U" if v == "U" else r"$\phi$" for v in names)
    # the case without what was fitted: the fixed parameters that differ
    base = Params()
    fixed = {**result.params.as_dict(), **{q: getattr(base, q) for q in result.free}}
    free = ", ".join(_parameter_label(q, unit=False) for q in result.free)
    fig.suptitle(
        f"fit of {free} to {fitted}; fixed: {case_caption(fixed) or 'a case'} "
        f"({_model_line(result.method, result.n)})\n"
        f"{symbols(text)};  reduced $\\chi^2$ = {result.reduced_chi2:.3g}",
        fontsize="medium",
    )
    footer(fig, all_params_line(result.params.as_dict()), "best fit: ")
    described = f"fitted: {', '.join(result.free)} to the data's {', '.join(names)}"
    return _save(
        fig,
        path,
        source="granpde.plot_fit",
        description=case_description(result.params, described),
    )


def _model_line(method: str | None, n, tol=None) -> str:
    """The discretisation of a sensitivity or fit result, for its title:
    the collocation (its tol where known) or the finite volumes (n cells)."""
    if method == "collocation":
        known = "" if tol is None else f", tol = {tol}"
        return "spectral-element collocation" + known
    return f"finite volumes of n = {n} cells"
