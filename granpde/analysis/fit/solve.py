"""The fit itself: :func:`fit`, its options checked, the least-squares runs
from every start, the retries away from bounds, the reweighting of
estimated noise scales, and the :class:`FitResult` of the best run.

The module is not named ``fit``: :mod:`granpde.analysis.fit` (the package)
has the function :func:`fit` as its attribute ``fit``, and a submodule of
that name would shadow it once imported.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import xarray as xr
from scipy import optimize

from ...core.checks import check_request, flag, integer, real
from ...core.errors import NumericalError
from ...core.params import Params
from ...settings.relax import RelaxSettings
from ...settings.steady import SteadySettings
from ..sensitivity.finite_volume import method_settings
from .data import load_profile_data, sigma_names
from .diagnostics import (
    _chi2_notes,
    _diagnose,
    _direction_text,
    _mismatch_notes,
    _note,
    _poor_notes,
    _Search,
    _uncertainties,
    identifiability,
)
from .problem import (
    _bounds,
    _extra_starts,
    _near_bound,
    _Problem,
    _retry_starts,
    _scales,
)
from .result import FitResult, _matrix

__all__ = [
    "fit",
    "MAX_STARTS",
    "MAX_REWEIGHTS",
    "REWEIGHT_RTOL",
]

#: most starts of one fit (each costs about as much as the fit itself)
MAX_STARTS = 100


#: most fits of the per-variable reweighting; it stops when the scales change
#: by less than REWEIGHT_RTOL (it usually takes two or three)
MAX_REWEIGHTS = 10
REWEIGHT_RTOL = 1e-4


# -- checks of the options --------------------------------------------------------
def _check_options(
    method, settings, n, mobility, starts, seed, rcond, tol, absolute_sigma, max_nfev
):
    """The fit's options, checked before any work; returns them converted
    (the model's settings and n first)."""
    # the model's settings as sensitivity takes them; n and mobility mean
    # what they mean to the relaxation: the same checks, and a SettingsError
    # naming the field
    model, cells = method_settings(method, settings, "fit", n=n, mobility=mobility)
    starts = integer("starts", starts, 1, MAX_STARTS, "fit")
    if seed is not None:  # None: fresh entropy, as numpy's default_rng
        seed = integer("seed", seed, 0, 2**63 - 1, "fit")
    max_nfev = integer("max_nfev", max_nfev, 1, 1_000_000, "fit")
    rcond = real("rcond", rcond, 0.0, 1.0, "()", "fit")
    tol = real("tol", tol, 0.0, 1.0, "()", "fit")
    # None: the default (True); else checked as every flag of the settings
    absolute = (
        True
        if absolute_sigma is None
        else flag("absolute_sigma", absolute_sigma, "fit")
    )
    return model, cells, starts, seed, rcond, tol, absolute, max_nfev


def fit(
    data: xr.Dataset | str | Path,
    free: Sequence[str] | str,
    params: Params | None = None,
    *,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    settings: SteadySettings | RelaxSettings | None = None,
    n: int | None = None,
    method: str = "collocation",
    starts: int = 1,
    seed: int | None = 0,
    rcond: float = 1e-7,
    absolute_sigma: bool | None = None,
    mobility: float | None = None,
    max_nfev: int = 200,
    tol: float = 1e-10,
) -> FitResult:
    """Fit parameters to measured steady profiles by weighted least squares.

    Every variable (U, phi) has its own weights. Where the data give its sigma,
    it weighs the points, as an absolute error (the default) or, with
    ``absolute_sigma=False``, as relative weights whose scale is estimated from
    the residuals. Where no sigma is given, the variable's noise (one standard
    deviation for all its points) is estimated from its residuals. Estimated
    scales are refined by refitting until they settle (iteratively reweighted
    least squares); the degrees of freedom are shared out by leverage. See
    ``docs/calibration.md``.

    Args:
        data: Dataset or .nc/.csv path with ``y`` in [-1, 1], ``U`` and/or
            ``phi``, optional sigmas (``U_sigma``, ``U_err``, ``U_std`` or
            ``sigma_U``; likewise for phi); see :func:`load_profile_data`.
        free: names of the parameters to fit (sequence or "B31,Br").
        params: the start, and the values of the fixed parameters (default
            ``Params()``).
        bounds: extra bounds ``{name: (lo, hi)}`` (None: open), intersected with
            :data:`PHYSICAL_BOUNDS`.
        settings: the model's settings: with collocation a
            :class:`~granpde.settings.steady.SteadySettings` (default
            ``SteadySettings()``: tol 1e-10); with finite-volume a
            :class:`~granpde.settings.relax.RelaxSettings` (its ``n`` and
            ``mobility``; its steady states are found with
            ``method="ptc"``). Settings of the other method are a TypeError,
            a ``SteadySettings(method="bvp")`` a ValueError.
        n: collocation: cells of the grid of the best-fit profiles
            (``U_model``, ``phi_model`` of :meth:`FitResult.to_dataset`);
            finite-volume: cells of the discrete model (the fit is
            second-order accurate in 1/n), overriding ``settings.n``.
            Checked like :class:`~granpde.settings.relax.RelaxSettings`
            ``n``; default 256.
        method: the model: ``"collocation"`` (the default: the collocation
            solution of :func:`granpde.solve_steady` and its exact
            sensitivities, :func:`granpde.sensitivity`'s, evaluated at the
            data's positions) or ``"finite-volume"`` (the relaxation's
            discrete steady state at n cells and its sensitivities,
            interpolated linearly to the data's positions).
        starts: number of starts, 1 to :data:`MAX_STARTS`; the extra ones are
            scattered around the start (seeded by ``seed``) and the best is
            kept; disagreeing minima are reported. A fit that ends at a bound is
            retried from up to three starts away from it.
        seed: seed of the scattered starts.
        rcond: relative singular-value threshold of the identifiability test,
            in (0, 1).
        absolute_sigma: True or None (default): given sigmas are absolute
            errors; False: they are relative weights, scaled per variable by the
            residuals. Variables without sigma always have their noise
            estimated.
        mobility: finite-volume only (a ValueError with collocation):
            relaxation mobility (does not change the steady state),
            overriding ``settings.mobility``; checked like
            :class:`~granpde.settings.relax.RelaxSettings` ``mobility``.
        max_nfev: model evaluations per start.
        tol: ``ftol`` and ``xtol`` of ``least_squares`` (``gtol`` is 1e-15), in
            (0, 1).

    Returns:
        :class:`FitResult`. Warns :class:`IdentifiabilityWarning` if the data
        cannot determine some parameters, :class:`FitWarning` for a fit at a
        bound, starts that disagree, or a chi-square too large or too small for
        the given sigmas.

    Raises:
        TypeError: ``settings`` of the other method.
        SettingsError: an option (``n``, ``mobility``, ``starts``, ``seed``,
            ``rcond``, ``tol``, ``absolute_sigma``, ``max_nfev``) out of its
            range, checked as the settings' fields are
            (:mod:`granpde.core.checks`); :class:`SettingsTypeError` (also a
            ``TypeError``) for one of the wrong kind. Both name the option,
            the value and what is allowed.
        ValueError: bad data, names or bounds; an unknown method;
            ``mobility``, or a SteadySettings of method bvp, with collocation.
        TypeError: bounds of the wrong kind.
        NumericalError: the model has no steady state at the start.
    """
    start = Params.or_default(params)
    free = Params.parse_names(free, option="free")
    model, cells, starts, seed, rcond, tol, absolute, max_nfev = _check_options(
        method,
        settings,
        n,
        mobility,
        starts,
        seed,
        rcond,
        tol,
        absolute_sigma,
        max_nfev,
    )
    ds = load_profile_data(data)
    rows = ds.sizes["y"]
    what = f"n={cells}, {rows} data rows, {len(free)} free"
    check_request("fit", what, n=cells, rows=rows, free=len(free))
    lo, hi, x0 = _bounds(free, start, bounds)
    problem = _Problem(ds, free, start, model, cells)
    weighting = {
        v: ("absolute" if absolute else "scaled") if problem.given[v] else "estimated"
        for v in problem.vars
    }
    estimated = [v for v in problem.vars if weighting[v] != "absolute"]
    _check_sizes(problem, free, estimated)
    if problem.evaluate(x0) is None:
        msg = f"the model has no steady state at the start {start!r}"
        raise NumericalError(msg)

    def solve(x, warm=False):
        return _least_squares(problem, x, warm, lo, hi, max_nfev, tol)

    if estimated:
        problem.set_scales(problem.initial_scales(estimated))

    first = solve(x0, warm=True)
    if estimated:
        # the other starts and the retries compare chi2 under the scales of
        # the first fit's residuals (it ran with the scales of the data)
        _set_estimated_scales(problem, first.x, estimated, rcond)
        r = problem.fun(first.x)
        first.cost = 0.5 * float(r @ r)
    extra = _extra_starts(x0, lo, hi, free, starts - 1, np.random.default_rng(seed))
    runs = [first, *(solve(x) for x in extra)]
    best = _best(runs)
    main_best = 2 * best.cost
    best, retry_notes = _retry_at_bounds(problem, best, runs, solve, x0, lo, hi)
    search = _Search(best, runs, retry_notes, len(runs) - starts, main_best)
    if estimated:
        search.reweights, search.settled, search.best = _reweight(
            problem, best, estimated, rcond, solve
        )
    _undrift(problem, search.best, x0, lo, hi, rcond)
    return _result(problem, ds, search, (lo, hi, x0), rcond, weighting)


def _check_sizes(problem, free, estimated) -> None:
    """Enough data for the free parameters, and for every estimated scale."""
    p = len(free)
    if problem.obs.size < p:
        msg = f"data: {problem.obs.size} values cannot determine {p} parameters"
        raise ValueError(msg)
    for v in estimated:
        block = problem.blocks[v]
        m = block.stop - block.start
        if m <= p:
            why = (
                "no sigma is given for it"
                if not problem.given[v]
                else "its sigma is relative (absolute_sigma=False)"
            )
            msg = (
                f"data: {m} value(s) of {v} for {p} free parameter(s): {why}, so "
                f"its noise is estimated from its residuals, which needs more "
                f"values than free parameters; give {v}_sigma (or "
                f"{', '.join(sigma_names(v)[1:])}) or more points"
            )
            raise ValueError(msg)


def _set_estimated_scales(problem, x, estimated, rcond) -> dict:
    new = problem.estimate_scales(x, estimated, rcond)
    problem.set_scales(new)
    return new


def _reweight(problem, best, estimated, rcond, solve):
    """Refit until the estimated scales settle; (passes, settled, best)."""
    for passes in range(1, MAX_REWEIGHTS + 1):
        old = dict(problem.scale)
        new = _set_estimated_scales(problem, best.x, estimated, rcond)
        change = max(abs(new[v] / old[v] - 1.0) for v in estimated)
        if not change >= REWEIGHT_RTOL:  # settled (or NaN: nothing to refit)
            return passes, math.isfinite(change), best
        refit = solve(best.x, warm=True)
        if refit.success and np.isfinite(refit.cost):
            best = refit
    problem.set_scales(problem.estimate_scales(best.x, estimated, rcond))
    return MAX_REWEIGHTS, False, best


def _best(runs):
    good = [r for r in runs if r.success and np.isfinite(r.cost)]
    return min(good or runs, key=lambda r: r.cost if np.isfinite(r.cost) else np.inf)


def _least_squares(problem, x, warm, lo, hi, max_nfev, tol):
    """One bounded trust-region fit from ``x`` with the exact Jacobian.

    Newton starts from the last steady state only for ``warm`` fits (the start
    and the refits of the reweighting); a start where the model has no steady
    state is a failed run, not an error.
    """
    if not warm:
        problem.z = None
    if problem.evaluate(x) is None:
        return optimize.OptimizeResult(
            x=np.array(x, dtype=float),
            cost=math.inf,
            success=False,
            message="the model has no steady state at this start",
            active_mask=np.zeros(len(x), dtype=int),
        )
    return optimize.least_squares(
        problem.fun,
        x,
        jac=problem.jac,
        bounds=(lo, hi),
        method="trf",
        x_scale="jac",
        max_nfev=max_nfev,
        ftol=tol,
        xtol=tol,
        gtol=1e-15,  # a noise-free fit has a tiny gradient long before the end
    )


def _at_bound_side(best, lo, hi, x0, free) -> np.ndarray:
    side = _near_bound(best.x, lo, hi, _scales(x0, free))
    active = np.asarray(best.active_mask, dtype=int)
    return np.where(side != 0, side, active)


def _retry_at_bounds(problem, best, runs, solve, x0, lo, hi):
    """Fits that ended at a bound are retried away from it before reporting."""
    free = problem.free
    side = _at_bound_side(best, lo, hi, x0, free)
    if not side.any():
        return best, []
    tries = _retry_starts(best.x, side, x0, lo, hi, free)
    if not tries:
        return best, []
    new = [solve(x) for x in tries]
    runs.extend(new)
    better = _best([best, *new])
    if not 2 * better.cost < 2 * best.cost * (1 - 1e-6) - 1e-12:
        return best, []  # the same minimum again: the bound holds
    names = [free[j] for j in np.flatnonzero(side)]
    where = "; ".join(
        ", ".join(f"{free[j]} = {x[j]:.4g}" for j in np.flatnonzero(side))
        for x in tries
    )
    msg = (
        f"{', '.join(names)} ended at a bound from the start (chi2 "
        f"{2 * best.cost:.6g}); a retry from {where} found a better minimum "
        f"(chi2 {2 * better.cost:.6g}), which is reported"
    )
    return better, [msg]


def _undrift(problem, best, x0, lo, hi, rcond) -> None:
    """Undo moves along undetermined directions that the data do not see.

    Along an exactly undetermined direction (M1 and M2 with only 2 M1 + M2 in
    the flow) the optimiser may wander arbitrarily far; the estimate is moved
    back to the point of that line (or plane) nearest the start, if chi2 stays
    the same to 1e-8 relative.
    """
    out = problem.evaluate(best.x)
    if out is None:
        return
    directions = identifiability(out[1], problem.free, rcond)["null_directions"]
    if not directions:
        return
    D = np.array(directions).T
    coef = np.linalg.lstsq(D, best.x - x0, rcond=None)[0]
    x = best.x - D @ coef
    if np.any(x < lo) or np.any(x > hi):
        return
    r = problem.fun(x)
    cost = 0.5 * float(r @ r)
    if np.isfinite(cost) and cost <= best.cost * (1 + 1e-8) + 1e-30:
        best.x, best.cost = x, cost


def _result(problem, ds, search: _Search, box, rcond, weighting) -> FitResult:
    """The :class:`FitResult` of ``search`` in the bounds ``box`` = (lo, hi,
    start), with its notes (each also warned)."""
    free, best, (lo, hi, x0) = problem.free, search.best, box
    out = problem.evaluate(best.x)
    if out is None:
        msg = "the model failed at the optimiser's final point"
        raise NumericalError(msg)
    r, Jw, s = out
    info = identifiability(Jw, free, rcond)
    chi2 = float(r @ r)
    dof = problem.obs.size - info["rank"]
    chi2_v, dof_v = problem.block_statistics(best.x, rcond)
    masked, err, corr = _uncertainties(info)
    x = best.x
    side = _at_bound_side(best, lo, hi, x0, free)
    at_bound = tuple(q for j, q in enumerate(free) if side[j] != 0)
    poor = tuple(
        q for j, q in enumerate(free) if math.isfinite(err[j]) and err[j] > abs(x[j])
    )
    directions = tuple(_direction_text(d, free) for d in info["null_directions"])
    notes = []
    for msg in search.notes:
        _note(notes, msg)
    notes += _diagnose(info, directions, at_bound, search, lo, hi, free)
    notes += _poor_notes(poor, x, problem.start, err, corr, free)
    notes += _chi2_notes(chi2_v, dof_v, weighting, dof)
    if not at_bound:  # else the residuals are the misfit the bound forces
        notes += _mismatch_notes(problem, weighting)
    if not search.settled:
        msg = (
            f"the estimated noise scales did not settle in {MAX_REWEIGHTS} refits "
            f"(last {problem.scale}); the error bars are approximate"
        )
        _note(notes, msg)
    return FitResult(
        params=problem.params(x),
        free=free,
        start=problem.start,
        stderr={q: float(e) for q, e in zip(free, err, strict=True)},
        covariance=_matrix(masked, free, "covariance of the estimates"),
        correlation=_matrix(corr, free, "correlation of the estimates"),
        success=bool(best.success and math.isfinite(chi2)),
        message=str(best.message),
        chi2=chi2,
        dof=int(dof),
        reduced_chi2=float(chi2 / dof if dof > 0 else math.nan),
        absolute_sigma=all(w == "absolute" for w in weighting.values()),
        weighting=dict(weighting),
        scale={v: float(problem.scale[v]) for v in problem.vars},
        chi2_by_variable=chi2_v,
        dof_by_variable=dof_v,
        reweights=search.reweights,
        unidentifiable=info["unidentifiable"],
        null_directions=directions,
        singular_values=info["singular_values"],
        at_bound=at_bound,
        poorly_determined=poor,
        starts=[(float(2 * q.cost), bool(q.success)) for q in search.runs],
        notes=notes,
        data=ds,
        residuals={v: r[problem.blocks[v]] for v in problem.vars},
        sensitivity=s,
        n=problem.n,
        vars=problem.vars,
        nfev=problem.evaluations,
        fitted=problem.fitted(s),
        full_covariance=info["pinv"],
        null_space=info["null_directions"],
        method=problem.method,
    )
