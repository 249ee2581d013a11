"""What a fit's result says about itself: the identifiability test
(:func:`identifiability`: the SVD of the weighted Jacobian), the covariance
of the estimates, and the notes (each also warned) on undetermined
parameters, bounds reached, starts that disagree, chi-squares and a
model-data mismatch.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from ...core.errors import FitWarning, IdentifiabilityWarning
from ...core.params import Params, caller_stacklevel

__all__ = [
    "CHI2_ALPHA",
    "MISMATCH_CONSTANT",
    "identifiability",
]

#: two-sided probability below which a chi-square is flagged
CHI2_ALPHA = 1e-3


def identifiability(Jw: np.ndarray, free: Sequence[str], rcond: float) -> dict:
    """SVD of the column-scaled weighted Jacobian: rank, null space, covariance.

    Columns are scaled to unit norm (so the test does not depend on the
    parameters' units); singular values below ``rcond`` times the largest
    span the undetermined directions. A parameter is unidentifiable if more
    than 1% of its unit vector lies in that null space (or it has no effect).

    Returns:
        dict with ``rank``, ``singular_values`` (relative), ``unidentifiable``
        (names), ``null_directions`` (physical directions, unit norm) and
        ``pinv`` (pseudo-inverse of Jw^T Jw in physical units).
    """
    norms = np.linalg.norm(Jw, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    _, s, Vt = np.linalg.svd(Jw / safe, full_matrices=False)
    rank = int(np.sum(s > rcond * s[0])) if s.size and s[0] > 0 else 0
    null = Vt[rank:].T
    leak = np.linalg.norm(null, axis=1) if null.size else np.zeros(len(free))
    bad = (leak > 0.01) | (norms == 0)
    directions = []
    for v in null.T:
        d = v / safe
        directions.append(d / np.linalg.norm(d))
    inv = Vt[:rank].T @ np.diag(1.0 / s[:rank] ** 2) @ Vt[:rank]
    return {
        "rank": rank,
        "singular_values": s / s[0] if s.size and s[0] > 0 else s,
        "unidentifiable": tuple(q for q, b in zip(free, bad, strict=True) if b),
        "null_directions": directions,
        "pinv": inv / np.outer(safe, safe),
        "mask": bad,
        "rcond": rcond,
    }


def _direction_text(d: np.ndarray, free) -> str:
    terms = [f"{c:+.3g} {q}" for c, q in zip(d, free, strict=True) if abs(c) > 1e-3]
    return " ".join(terms)


# -- the result ------------------------------------------------------------------


@dataclass
class _Search:
    """How the optimiser reached its best point: what the result reports
    besides the point itself.

    Attributes:
        best: the best run (a ``least_squares`` result).
        runs: every run, the starts first, then the retries away from bounds.
        notes: the notes of the retries.
        retries: how many runs are retries.
        main_best: chi2 of the best start, before the retries.
        reweights: refits of the estimated noise scales.
        settled: whether those scales settled.
    """

    best: Any
    runs: list
    notes: list[str]
    retries: int
    main_best: float
    reweights: int = 0
    settled: bool = True


def _uncertainties(info: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The covariance with NaN for the undetermined parameters, the standard
    errors and the correlations of the estimates.

    The weights carry every variable's scale (given or estimated): no global
    chi2/dof factor on top.
    """
    masked = info["pinv"].copy()
    masked[info["mask"], :] = np.nan
    masked[:, info["mask"]] = np.nan
    err = np.sqrt(np.clip(np.diag(masked), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = masked / np.outer(err, err)
    return masked, err, corr


def _diagnose(info, directions, at_bound, search: _Search, lo, hi, free) -> list[str]:
    """Notes on undetermined parameters, bounds reached and the starts."""
    best, runs, retries = search.best, search.runs, search.retries
    best_cost = search.main_best
    notes = []
    if info["unidentifiable"]:
        msg = (
            f"the data cannot determine {', '.join(info['unidentifiable'])}: "
            f"Jacobian rank {info['rank']} < {len(free)} free parameters "
            f"(relative singular values below rcond = {info['rcond']:g}); "
            f"undetermined direction(s): {'; '.join(directions) or 'no effect'}. "
            "No error bars are given for them; fix some of them"
        )
        _note(notes, msg, IdentifiabilityWarning)
    for q in at_bound:
        j = free.index(q)
        msg = (
            f"{q} stopped at a bound of [{lo[j]:g}, {hi[j]:g}] (value "
            f"{best.x[j]:g}"
            + (f", also after {retries} retries away from it" if retries else "")
            + "): the best fit may lie outside the allowed range or the optimiser "
            "ran into a local minimum; its error bar assumes the bound is not "
            "there; try other starts or fix it"
        )
        _note(notes, msg)
    # the starts (not the retries) against the best of them, at the same weights
    main = runs[: len(runs) - retries]
    costs = [2 * r.cost for r in main if r.success and np.isfinite(r.cost)]
    other = [c for c in costs if c > best_cost * (1 + 1e-6) + 1e-12]
    if other:
        msg = (
            f"{len(other)} of {len(main)} starts ended at worse minima (chi2 "
            f"{', '.join(f'{c:.4g}' for c in other)} vs best {best_cost:.4g}): "
            "the problem has local minima"
        )
        _note(notes, msg)
    failed = sum(1 for r in main if not (r.success and np.isfinite(r.cost)))
    if failed:
        msg = f"{failed} of {len(main)} starts did not converge"
        _note(notes, msg)
    return notes


def _note(notes: list[str], msg: str, category=None) -> None:
    """Keep ``msg`` in the result's notes and warn with it (at the caller of fit)."""
    notes.append(msg)
    warnings.warn(msg, category or FitWarning, stacklevel=caller_stacklevel())


def _poor_notes(poor, x, start: Params, err, corr, free) -> list[str]:
    """Parameters known to worse than 100%, and estimates that ran away."""
    notes = []
    for q in poor:
        j = free.index(q)
        x0 = getattr(start, q)
        others = [(abs(corr[j, i]), free[i]) for i in range(len(free)) if i != j]
        partner = max(others, default=(math.nan, ""), key=lambda t: np.nan_to_num(t[0]))
        msg = f"{q} = {x[j]:.4g} +- {err[j]:.3g} is not determined to better than 100%"
        if partner[1] and partner[0] > 0.9:
            c = corr[j, free.index(partner[1])]
            msg += f" (correlation with {partner[1]}: {c:+.4f})"
        if abs(x[j] - x0) > 10.0 * max(abs(x0), 1e-12):
            msg += (
                f"; it ran far from its start {x0:g}: the minimum may lie at "
                "infinity along a valley (a runaway); bound or fix it"
            )
        _note(notes, msg)
    return notes


#: an estimated noise below this many 1/n^2 of a variable's largest value is
#: of the size of the model's discretisation error (second order; the constants
#: measured against solve_steady are 1-22, docs/calibration.md)
MISMATCH_CONSTANT = 30.0


def _mismatch_notes(problem, weighting) -> list[str]:
    """A note for every estimated noise as small as the discretisation error:
    data without noise made by another discretisation (solve_steady) differ
    from the fitted model by that mismatch, and the error bars measure it.

    The finite-volume model's error is second order, up to
    ``MISMATCH_CONSTANT / n^2``; the collocation model's is its ``tol``
    (1e-10 by default: below the 1e-9 of round-off, so no note)."""
    notes = []
    n = problem.n
    fv = problem.method == "finite-volume"
    bound = MISMATCH_CONSTANT / n**2 if fv else problem.settings.tol
    for v, w in weighting.items():
        if w != "estimated":
            continue
        top = float(np.max(np.abs(problem.obs[problem.blocks[v]])))
        noise = problem.scale[v] * float(np.max(problem.base_sigma[problem.blocks[v]]))
        # above round-off (data made by the model itself at the same n)
        if not 1e-9 * top < noise < bound * top:
            continue
        if fv:
            error = (
                f"discretisation error at n = {n} (second order, up to "
                f"{MISMATCH_CONSTANT:g}/n^2 = {bound:.1e})"
            )
            other, remedy = "solve_steady, or by the model at another n", "a larger n"
        else:
            error = f"error (the collocation's tol = {bound:.1e})"
            other, remedy = "another discretisation", "a smaller tol"
        msg = (
            f"the estimated noise of {v} ({noise:.2g}, {noise / top:.1e} of "
            f"max |{v}|) is as small as the model's {error}: on data without "
            f"noise (made by {other}) it is the mismatch of the discretisations, "
            "and the error bars measure that mismatch, not a measurement noise; "
            f"{remedy} shrinks it"
        )
        _note(notes, msg)
    return notes


def _chi2_notes(chi2_v, dof_v, weighting, dof) -> list[str]:
    """Both tails of chi2 for every variable whose sigma is taken as absolute.

    Estimated scales make chi2 equal its degrees of freedom by construction:
    they are not tested.
    """
    notes = []
    absolute = [v for v, w in weighting.items() if w == "absolute"]
    if absolute and dof <= 0:
        msg = (
            f"dof = {dof}: as many data values as determined parameters, so the "
            "model passes through the data and chi2 cannot be tested; the error "
            "bars follow the given sigmas alone"
        )
        _note(notes, msg)
        return notes
    for v in absolute:
        c, k = chi2_v[v], dof_v[v]
        if not k > 0:
            continue
        high, low = float(stats.chi2.sf(c, k)), float(stats.chi2.cdf(c, k))
        ratio = math.sqrt(c / k)
        if high < CHI2_ALPHA:
            msg = (
                f"chi2 of {v} = {c:.4g} for {k:.4g} degrees of freedom "
                f"(P(chi2 >= this) = {high:.2g}) is inconsistent with the given "
                f"sigma: too large, the residuals are {ratio:.3g}x the sigmas. A "
                "local minimum, a model that misses the data, or sigmas that are "
                "too small; the error bars follow the given sigmas (absolute_sigma) "
                "and are then too small (absolute_sigma=False scales them by the "
                "residuals)"
            )
            _note(notes, msg)
        elif low < CHI2_ALPHA:
            msg = (
                f"chi2 of {v} = {c:.4g} for {k:.4g} degrees of freedom "
                f"(P(chi2 <= this) = {low:.2g}) is inconsistent with the given "
                f"sigma: too small, the residuals are {ratio:.3g}x the sigmas, "
                "which look too large; the error bars follow the given sigmas "
                "(absolute_sigma) and are then too large (absolute_sigma=False "
                "scales them by the residuals)"
            )
            _note(notes, msg)
    return notes
