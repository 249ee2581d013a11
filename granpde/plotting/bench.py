"""Figures of the solver studies: the outcome map of ``granpde stress``
(:func:`plot_stress_map`) and the work-precision diagram of ``granpde
bench`` (:func:`plot_work_precision`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.params import Params
from .backend import _new_figure, _save
from .labels import case_description

__all__ = ["OUTCOME_COLOURS", "plot_stress_map", "plot_work_precision"]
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
    base: Params | None = None,
) -> Path:
    """Share of each outcome per parameter level, one row of bars per solver.

    Args:
        rows: :func:`granpde.studies.stress.run_case` results: the parameter values
            under the names in ``levels`` and each solver's outcome.
        path: file to write (PNG unless the suffix says otherwise).
        levels: the levels of each parameter (one column of axes each).
        outcomes: the outcome classes, stacked in this order.
        solvers: the row keys of the solvers' outcomes.
        base: the parameters not at a level (default ``Params()``, as
            :func:`granpde.studies.stress.run_stress`), for the PNG's metadata.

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
    shown = "levels: " + "; ".join(
        f"{name} = {', '.join(f'{v:g}' for v in values)}"
        for name, values in levels.items()
    )
    return _save(
        fig,
        path,
        source="granpde.plot_stress_map",
        description=case_description(base or Params(), f"{len(rows)} cases, {shown}"),
    )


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
    rows: Sequence[Mapping[str, Any]],
    case: str,
    path: str | os.PathLike,
    *,
    params: Params | None = None,
) -> Path:
    """Wall time against error of every solver path for one case, log-log.

    Args:
        rows: :func:`granpde.studies.bench.run_bench` rows (``case``, ``series``,
            ``solver``, ``n``, ``time_s``, ``error``, ``status``); the relaxation
            points are labelled with n, timed-out runs drawn as dotted lower
            bounds.
        case: the case to draw.
        path: file to write (PNG unless the suffix says otherwise).
        params: the case's parameters, for the PNG's metadata (else only
            its name is recorded).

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
    described = f"case {case}"
    if params is not None:
        described = case_description(params, described)
    return _save(fig, path, source="granpde.plot_work_precision", description=described)
