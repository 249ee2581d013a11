"""One case of any study: steady solve -> relaxation -> comparison -> outcome.

:func:`run_case` is the single per-case pipeline that scenes
(:func:`granpde.studies.runner.run_scene`), sweeps (:func:`granpde.sweep`) and the
stress harness (:mod:`granpde.studies.stress`) use. It never raises for a numerical
failure: each solver's outcome is classified from status codes (one of
:data:`OUTCOMES`), and the summary :attr:`CaseResult.row` uses one vocabulary
of keys for every caller, declared once in :data:`granpde.io.rows.ROW` (name,
kind, units, long name): the same names are the columns of ``summary.json``, the
variables of ``sweep.nc`` (with the CF attributes of :func:`row_attrs`) and the
columns of ``stress.csv``. :data:`NUMBERS` and :data:`TEXTS` are its numeric and
text columns.

A Ctrl-C (:class:`~granpde.core.errors.RelaxationInterrupted`, a ``KeyboardInterrupt``)
is not an outcome: it propagates, so that callers treat the case as not
computed.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from ..analysis.comparison import compare
from ..core.errors import (
    CONVERGED,
    ERROR,
    PHI_OUTSIDE,
    RelaxationError,
)
from ..core.params import Params
from ..io.netcdf import last_frame
from ..io.rows import DIFFERENCES, ROW
from ..relaxation.run import relax as run_relax
from ..settings.relax import RelaxSettings
from ..settings.steady import SteadySettings
from ..steady.solve import SteadyInterpolant, SteadyStateError, solve_steady

__all__ = [
    "CaseResult",
    "run_case",
    "classify_steady",
    "classify_relax",
    "profile_measures",
    "SEDIMENT_MARGIN",
]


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
        return result.outcome
    if isinstance(result, Exception):
        return ERROR
    return PHI_OUTSIDE if _outside_unit(result["phi"].values) else CONVERGED


def classify_relax(result: xr.Dataset | Exception) -> str:
    """Outcome of a relaxation: a converged Dataset or the error it raised."""
    if isinstance(result, RelaxationError):
        return result.reason
    if isinstance(result, Exception):
        return ERROR
    phi = last_frame(result, "phi")
    return PHI_OUTSIDE if _outside_unit(phi.values) else CONVERGED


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


def _solver_part(case: CaseResult, solver: str, solve, known, expected):
    """Run one solver (or take its ``known`` result) and record the outcome.

    Args:
        case: the case, whose ``row``, ``errors`` and Dataset are filled in.
        solver: ``"steady"`` or ``"relax"``, the prefix of the row's keys.
        solve: () -> Dataset, the solver call.
        known: a result computed before, used instead of solving.
        expected: the solver's numerical-failure exception class.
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
        row.update({f"{solver}_status": ERROR, f"{solver}_reason": repr(err)})
    else:
        setattr(case, "steady" if solver == "steady" else "relaxed", ds)
        row[f"{solver}_status"] = classify(ds)
        for column in ROW:
            if column.attr is not None and column.name.startswith(f"{solver}_"):
                row[column.name] = column.kind(ds.attrs[column.attr])
    elapsed = time.perf_counter() - start
    wall = float(known.attrs["wall_time"]) if known is not None else elapsed
    row[f"{solver}_wall_time"] = wall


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
    initial: Mapping[str, xr.Dataset] | None = None,
    progress: bool | None = None,
    known: Mapping[str, xr.Dataset] | None = None,
    **deprecated: xr.Dataset | None,
) -> CaseResult:
    """Run the steady solver and/or the relaxation on one case and compare them.

    Args:
        params: the parameters.
        steady: settings of the steady solver, or None not to run it.
        relax: settings of the relaxation, or None not to run it.
        points: uniform points on which the steady profile measures are taken.
        initial: warm starts (a neighbour's results), by "steady" / "relax",
            each passed to its solver as ``initial``. The keywords
            ``steady_initial`` and ``relax_initial`` are deprecated aliases.
        progress: progress bar of the relaxation (None: on a terminal, as in
            :func:`granpde.relax`).
        known: results computed before (e.g. from a cache), by "steady" /
            "relax": used instead of solving; their settings must be the ones
            given.

    Returns:
        A :class:`CaseResult`; a failed solver leaves its Dataset None, its
        outcome in ``row`` and its exception in ``errors``.

    Raises:
        ValueError: neither solver was asked for.
        TypeError: an unknown keyword, or ``initial`` with a key other than
            "steady" / "relax".
        RelaxationInterrupted: Ctrl-C during the relaxation.
    """
    if steady is None and relax is None:
        msg = "run_case: give steady and/or relax settings (both are None)"
        raise ValueError(msg)
    initial = _initial(initial, deprecated)
    case = CaseResult(params)
    known = known or {}
    if steady is not None:
        _solver_part(
            case,
            "steady",
            lambda: solve_steady(params, steady, initial=initial.get("steady")),
            known.get("steady"),
            SteadyStateError,
        )
    if relax is not None:
        _solver_part(
            case,
            "relax",
            lambda: run_relax(
                params, relax, initial=initial.get("relax"), progress=progress
            ),
            known.get("relax"),
            RelaxationError,
        )
    _measures(case, points)
    if case.steady is not None and case.relaxed is not None:
        c = compare(case.relaxed, case.steady)
        case.row.update({name: float(c[name]) for name in DIFFERENCES})
    return case


#: the deprecated warm-start keywords of :func:`run_case` and their solver
_DEPRECATED_INITIAL = {"steady_initial": "steady", "relax_initial": "relax"}


def _initial(initial, deprecated: dict) -> dict[str, xr.Dataset]:
    """The warm starts by solver, from ``initial`` and the deprecated keywords."""
    out = dict(initial or {})
    unknown = set(out) - {"steady", "relax"}
    if unknown:
        msg = f"run_case: initial has keys {sorted(unknown)}; allowed: steady, relax"
        raise TypeError(msg)
    for name, ds in deprecated.items():
        if name not in _DEPRECATED_INITIAL:
            msg = f"run_case() got an unexpected keyword argument {name!r}"
            raise TypeError(msg)
        solver = _DEPRECATED_INITIAL[name]
        warnings.warn(
            f"run_case({name}=...) is deprecated; use initial={{{solver!r}: ...}}",
            DeprecationWarning,
            stacklevel=3,
        )
        if ds is not None:
            out[solver] = ds
    return out


def finite_or_none(value: Any) -> Any:
    """A float that JSON can hold: NaN and infinities become None."""
    if isinstance(value, (float, np.floating)) and not math.isfinite(value):
        return None
    return value
