"""One case of any study: steady solve -> relaxation -> comparison -> outcome.

:func:`run_case` is the single per-case pipeline that scenes
(:func:`granpde.runner.run_scene`), sweeps (:func:`granpde.sweep`) and the
stress harness (:mod:`granpde.stress`) use. It never raises for a numerical
failure: each solver's outcome is classified from status codes (one of
:data:`OUTCOMES`), and the summary :attr:`CaseResult.row` uses one vocabulary
of keys for every caller:

``steady_status``, ``steady_reason``, ``steady_wall_time``, ``steady_nodes``,
``steady_residual``, ``steady_continuation_steps``; ``relax_status``,
``relax_reason``, ``relax_wall_time``, ``relax_steps``,
``relax_rejected_steps``, ``relax_residual``; ``diff_max_rel_U``,
``diff_max_phi``, ``diff_rms_phi`` (relaxation against the steady solution);
and the profile measures ``peak_U``, ``y_peak_U``, ``phi_bottom``,
``phi_top``, ``phi_max``, ``sediment_thickness``, ``phi_rms`` (from the steady
solution if there is one, else from the relaxation).

A Ctrl-C (:class:`~granpde.errors.RelaxationInterrupted`, a ``KeyboardInterrupt``)
is not an outcome: it propagates, so that callers treat the case as not
computed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from .compare import compare
from .errors import RelaxationError
from .params import Params
from .relax import relax as run_relax
from .settings import RelaxSettings, SteadySettings
from .steady import (
    STATUS_NODE_LIMIT,
    SteadyInterpolant,
    SteadyStateError,
    solve_steady,
)
from .storage import last_frame

__all__ = [
    "OUTCOMES",
    "NUMBERS",
    "CaseResult",
    "run_case",
    "classify_steady",
    "classify_relax",
    "profile_measures",
    "SEDIMENT_MARGIN",
]

#: every outcome a solver can have on a case
OUTCOMES = (
    "converged",
    "phi leaves [0, 1]",
    "node limit",
    "no steady solution",
    "blow-up",
    "residual stall",
    "error",
)

#: numeric per-case results of a case that every study stores (the vocabulary)
NUMBERS = (
    "steady_wall_time",
    "steady_nodes",
    "steady_residual",
    "steady_continuation_steps",
    "relax_wall_time",
    "relax_steps",
    "relax_rejected_steps",
    "relax_residual",
    "diff_max_rel_U",
    "diff_max_phi",
    "diff_rms_phi",
    "peak_U",
    "y_peak_U",
    "phi_bottom",
    "phi_top",
    "phi_max",
)
#: phi above phi_c - SEDIMENT_MARGIN counts as the packed (sedimentation) layer
SEDIMENT_MARGIN = 0.05


def _outside_unit(phi: np.ndarray) -> bool:
    return bool(np.max(phi) > 1.0 or np.min(phi) < 0.0)


def classify_steady(result: xr.Dataset | Exception) -> str:
    """Outcome of a steady solve: a converged Dataset or the error it raised.

    A converged profile with phi outside [0, 1] is outside the model's physical
    range ("phi leaves [0, 1]"); a :class:`SteadyStateError` is classified by its
    status code; any other exception is a bug ("error").
    """
    if isinstance(result, SteadyStateError):
        return (
            "node limit" if result.status == STATUS_NODE_LIMIT else "no steady solution"
        )
    if isinstance(result, Exception):
        return "error"
    return "phi leaves [0, 1]" if _outside_unit(result["phi"].values) else "converged"


def classify_relax(result: xr.Dataset | Exception) -> str:
    """Outcome of a relaxation: a converged Dataset or the error it raised."""
    if isinstance(result, RelaxationError):
        return "blow-up" if result.reason in ("blow-up", "NaN") else "residual stall"
    if isinstance(result, Exception):
        return "error"
    phi = last_frame(result, "phi")
    return "phi leaves [0, 1]" if _outside_unit(phi.values) else "converged"


def profile_measures(phi: np.ndarray, y: np.ndarray, p: Params) -> dict[str, float]:
    """phi at the plates and its maximum, the packed-layer thickness (phi above
    phi_c - :data:`SEDIMENT_MARGIN`) and the RMS of phi - N, from phi on the
    points ``y`` (trapezoidal weights)."""
    dy = np.gradient(y)
    packed = phi > p.phi_c - SEDIMENT_MARGIN
    return {
        "phi_bottom": float(phi[0]),
        "phi_top": float(phi[-1]),
        "phi_max": float(phi.max()),
        "sediment_thickness": float(np.sum(dy[packed])),
        "phi_rms": float(np.sqrt(np.sum(dy * (phi - p.N) ** 2) / np.sum(dy))),
    }


@dataclass
class CaseResult:
    """What :func:`run_case` produced for one parameter set.

    Attributes:
        params: the parameters.
        steady: the steady solution on the solver's mesh (None if not run or
            failed).
        relaxed: the relaxation's Dataset (None if not run or failed).
        row: the summary, in the vocabulary of the module docstring.
        errors: the exception of each failed solver, by "steady" / "relax".
    """

    params: Params
    steady: xr.Dataset | None = None
    relaxed: xr.Dataset | None = None
    row: dict[str, Any] = field(default_factory=dict)
    errors: dict[str, Exception] = field(default_factory=dict)

    @property
    def failed(self) -> int:
        """How many solvers failed numerically (or with an error)."""
        return len(self.errors)


def _solver_part(case: CaseResult, solver: str, solve, known, expected, numbers):
    """Run one solver (or take its ``known`` result) and record the outcome.

    Args:
        case: the case, whose ``row``, ``errors`` and Dataset are filled in.
        solver: ``"steady"`` or ``"relax"``, the prefix of the row's keys.
        solve: () -> Dataset, the solver call.
        known: a result computed before, used instead of solving.
        expected: the solver's numerical-failure exception class.
        numbers: row key suffix -> (attribute, type) taken from the Dataset.
    """
    row, start = case.row, time.perf_counter()
    classify = classify_steady if solver == "steady" else classify_relax
    try:
        ds = known if known is not None else solve()
    except expected as err:
        case.errors[solver] = err
        reason = err.reason if solver == "steady" else str(err)
        row.update({f"{solver}_status": classify(err), f"{solver}_reason": reason})
    except Exception as err:  # a bug, not a numerical outcome: record it loudly
        case.errors[solver] = err
        row.update({f"{solver}_status": "error", f"{solver}_reason": repr(err)})
    else:
        setattr(case, "steady" if solver == "steady" else "relaxed", ds)
        row[f"{solver}_status"] = classify(ds)
        for key, (attr, kind) in numbers.items():
            row[f"{solver}_{key}"] = kind(ds.attrs[attr])
    elapsed = time.perf_counter() - start
    wall = float(known.attrs["wall_time"]) if known is not None else elapsed
    row[f"{solver}_wall_time"] = wall


#: row numbers taken from each solver's Dataset attributes
_STEADY_NUMBERS = {
    "nodes": ("nodes", int),
    "residual": ("max_residual", float),
    "continuation_steps": ("continuation_steps", int),
}
_RELAX_NUMBERS = {
    "steps": ("steps", int),
    "rejected_steps": ("rejected_steps", int),
    "residual": ("final_residual", float),
}


def _measures(case: CaseResult, points: int) -> None:
    """Profile measures from the steady solution, else from the relaxation."""
    p, row = case.params, case.row
    if case.steady is not None:
        spline = SteadyInterpolant(case.steady)
        row["peak_U"], row["y_peak_U"] = spline.peak_U()
        y = np.linspace(-1.0, 1.0, points)
        row.update(profile_measures(spline.phi(y), y, p))
    if case.relaxed is not None:
        last = case.relaxed.isel(t=-1)
        U, y_face = last["U"].values, last["y_face"].values
        i = int(np.argmax(U))
        row["relax_peak_U"], row["relax_y_peak_U"] = float(U[i]), float(y_face[i])
        if case.steady is None:
            row["peak_U"], row["y_peak_U"] = row["relax_peak_U"], row["relax_y_peak_U"]
            row.update(profile_measures(last["phi"].values, last["y"].values, p))


def run_case(
    params: Params,
    steady: SteadySettings | None = None,
    relax: RelaxSettings | None = None,
    *,
    points: int = 201,
    steady_initial: xr.Dataset | None = None,
    relax_initial: xr.Dataset | None = None,
    progress: bool | None = False,
    known: dict[str, xr.Dataset] | None = None,
) -> CaseResult:
    """Run the steady solver and/or the relaxation on one case and compare them.

    Args:
        params: the parameters.
        steady: settings of the steady solver, or None not to run it.
        relax: settings of the relaxation, or None not to run it.
        points: uniform points on which the steady profile measures are taken.
        steady_initial, relax_initial: warm starts (a neighbour's results).
        progress: progress bar of the relaxation (None: on a terminal).
        known: results computed before (e.g. from a cache), by "steady" /
            "relax": used instead of solving; their settings must be the ones
            given.

    Returns:
        A :class:`CaseResult`; a failed solver leaves its Dataset None, its
        outcome in ``row`` and its exception in ``errors``.

    Raises:
        ValueError: neither solver was asked for.
        RelaxationInterrupted: Ctrl-C during the relaxation.
    """
    if steady is None and relax is None:
        msg = "run_case: give steady and/or relax settings (both are None)"
        raise ValueError(msg)
    case = CaseResult(params)
    known = known or {}
    if steady is not None:
        _solver_part(
            case,
            "steady",
            lambda: solve_steady(params, steady, initial=steady_initial),
            known.get("steady"),
            SteadyStateError,
            _STEADY_NUMBERS,
        )
    if relax is not None:
        _solver_part(
            case,
            "relax",
            lambda: run_relax(params, relax, initial=relax_initial, progress=progress),
            known.get("relax"),
            RelaxationError,
            _RELAX_NUMBERS,
        )
    _measures(case, points)
    if case.steady is not None and case.relaxed is not None:
        c = compare(case.relaxed, case.steady)
        case.row.update(
            diff_max_rel_U=float(c.max_rel_dU),
            diff_max_phi=float(c.max_abs_dphi),
            diff_rms_phi=float(c.rms_dphi),
        )
    return case


def finite_or_none(value: Any) -> Any:
    """A float that JSON can hold: NaN and infinities become None."""
    if isinstance(value, (float, np.floating)) and not math.isfinite(value):
        return None
    return value
