"""Joint calibration: one set of material coefficients fitted to several cases.

Each case (a measured profile: a DEM run of ``granpde.datasets``, or any
Dataset ``granpde.fit`` reads) has its own fixed parameters, the
inclination ``alpha_deg``, the mean volume fraction ``N`` and ``G`` (the gap),
and shares the material's coefficients. Because the model's numbers are made
dimensionless with the gap, the same material has different dimensionless
coefficients in a wider gap: with the velocity scale u0 = sqrt(g d) and the
half-gap L as length (docs/dem.md),

    B31 = b31 d / L,  B32 = b32 d / L,  k = k_g d / L,  M1 = m1 (d / L)^2,
    M2 = m2 (d / L)^2,  Bp, Br, phi_c, S unchanged,  G = L / d,

where the lower-case values are the material's in grain units. The joint fit
estimates those (reported under the model's names, ``scaling="gap"``); with
``scaling="none"`` every case shares the dimensionless values themselves.

The residuals of all cases are stacked: U relative to each case's largest
|U| (so that a fast case does not outweigh a slow one), phi as it is, each of
the two divided by one noise level estimated from the residuals (iteratively
reweighted, as ``granpde.fit`` does for data without sigma). The model of
each case is ``granpde.fit``'s (by default the collocation solution, with
``method="finite-volume"`` the relaxation's discrete steady state) with its
exact parameter derivatives (``granpde.sensitivity``), chained through the
scaling. Error bars, correlations and the identifiability test come from the
stacked weighted Jacobian (:func:`granpde.analysis.fit.identifiability`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr
from scipy import optimize

from ...core.checks import integer, real
from ...core.errors import FitWarning, IdentifiabilityWarning, NumericalError
from ...core.params import ParameterWarning, Params
from ..sensitivity.finite_volume import method_settings
from .cases import (
    MATERIAL,
    JointCase,
    make_case,
    predict,
    profile_errors,
)
from .diagnostics import _uncertainties, identifiability
from .problem import AT_BOUND_RTOL, _bounds, _Problem, _scales

__all__ = [
    "fit_joint",
    "JointFitResult",
]

#: most refits of the two noise levels; they stop when they change by less
#: than REWEIGHT_RTOL
MAX_REWEIGHTS = 8

#: steady states kept per case as warm starts for a point where Newton from
#: the last one fails
KEEP_STATES = 6
REWEIGHT_RTOL = 1e-3


@dataclass(frozen=True, eq=False)
class JointFitResult:
    """Outcome of ``fit_joint``.

    Attributes:
        params: the shared coefficients (scaling "gap": in grain units, see
            the module's docstring) as a ``Params`` (its alpha_deg, N, G
            are those of the start, unused).
        free: the fitted names.
        scaling: "gap" or "none".
        stderr: name -> standard error (NaN where not identifiable).
        covariance, correlation: DataArrays over (param, param2).
        chi2, dof, reduced_chi2: of the weighted residuals (with the estimated
            noise levels, reduced_chi2 is about 1 by construction).
        noise: variable -> the estimated noise level (U: relative to each
            case's largest |U|; phi: absolute).
        chi2_sigma: chi-square of the residuals against the data's own
            standard errors (block averages for the DEM) over their count:
            far above 1 means the misfit is the model's, not the data's noise.
        unidentifiable, null_directions, singular_values: the identifiability
            test on the stacked Jacobian.
        cases: the ``JointCase`` objects.
        case_params: every case's dimensionless ``Params`` at the best fit.
        errors: case name -> {"U_rel_l2", "phi_max", "phi_rms"} at the data's
            points.
        fitted: case name -> {variable: model at the data's points}.
        success, message, nfev: of the optimiser; notes: the warnings.
        reweights: refits of the noise levels.
        method: the model of every case (see :func:`fit_joint`).
        n: the fit's ``n``: finite-volume, the cells of every case's model;
            collocation, the grid of its profiles.
    """

    params: Params
    free: tuple[str, ...]
    scaling: str
    stderr: dict[str, float]
    covariance: xr.DataArray
    correlation: xr.DataArray
    chi2: float
    dof: int
    reduced_chi2: float
    noise: dict[str, float]
    chi2_sigma: dict[str, float]
    unidentifiable: list[str]
    null_directions: list[str]
    singular_values: np.ndarray
    cases: list[JointCase]
    case_params: list[Params]
    errors: dict[str, dict[str, float]]
    fitted: dict[str, dict[str, np.ndarray]] = field(repr=False)
    success: bool = True
    message: str = ""
    nfev: int = 0
    reweights: int = 0
    notes: list[str] = field(default_factory=list)
    method: str = "collocation"
    n: int | None = None

    def predict(self, case: JointCase, n: int | None = None) -> dict[str, np.ndarray]:
        """The model of ``case`` (possibly one not fitted) at the shared values:
        :func:`predict` with this fit's coefficients, scaling and model.

        ``n`` (None: the model fitted) is the grid of the profiles, and with
        finite volumes the cells of the model: by default the fit's own
        ``n`` there (a fit at n = 64 was predicted at 128 cells, another
        model: its errors at the data differed from :attr:`errors`), 128
        with collocation (whose values at the data do not depend on n).
        """
        if n is None:
            fitted = self.method == "finite-volume" and self.n is not None
            n = self.n if fitted else 128
        return predict(self.params, case, scaling=self.scaling, n=n, method=self.method)

    def summary(self) -> str:
        """A few lines: the estimates with error bars, the noise, the errors."""
        lines = [
            f"joint fit of {len(self.cases)} cases (scaling {self.scaling}, "
            f"{self.method} model)"
        ]
        for q in self.free:
            lines.append(
                f"  {q} = {getattr(self.params, q):.6g} +- {self.stderr[q]:.3g}"
            )
        lines.append(
            "  noise: " + ", ".join(f"{v} {s:.3g}" for v, s in self.noise.items())
        )
        for name, e in self.errors.items():
            lines.append(
                f"  {name}: U rel L2 {e.get('U_rel_l2', math.nan):.3f}, "
                f"phi max {e.get('phi_max', math.nan):.3f}"
            )
        return "\n".join(lines)


class _Joint:
    """The stacked weighted residuals of all cases and their Jacobian."""

    def __init__(self, cases, free, start: Params, scaling: str, model, n: int):
        self.cases, self.free, self.start, self.scaling = cases, free, start, scaling
        self.problems = [
            _Problem(c.data, free, c.params(start, scaling), model, n) for c in cases
        ]
        self.factors = [np.array([c.factor(q, scaling) for q in free]) for c in cases]
        self.vars = sorted(
            {v for c in cases for v in c.data.data_vars if v in ("U", "phi")}
        )
        self.noise = dict.fromkeys(self.vars, 1.0)
        self._cache: dict = {}
        self.nfev = 0
        self.states: list[list] = [[] for _ in cases]

    def _retry(self, k: int, prob, xc):
        """Case k at xc from the stored states nearest to it, then from rest.

        Newton from the last state can miss a state that a start nearer to xc
        finds (or a cold relaxation, where the relaxation is well posed).
        """
        scale = np.maximum(np.abs(xc), 1e-12)
        near = sorted(
            self.states[k], key=lambda s: float(np.sum(((s[0] - xc) / scale) ** 2))
        )
        for z in [z for _, z in near] + [None]:
            prob._raw.pop(xc.tobytes(), None)
            prob.z = z
            r = prob._model(xc)
            if r is not None:
                return r
        return None

    def shared(self, x) -> Params:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=ParameterWarning)
            return self.start.replace(
                **dict(zip(self.free, map(float, x), strict=True))
            )

    def raw(self, x):
        """Per case (diff, jac wrt the shared x, sensitivity) or None."""
        key = np.asarray(x, dtype=float).tobytes()
        if key in self._cache:
            return self._cache[key]
        self.nfev += 1
        out = []
        for k, (prob, f) in enumerate(zip(self.problems, self.factors, strict=True)):
            xc = np.asarray(x, dtype=float) * f
            r = prob._model(xc)
            if r is None:
                r = self._retry(k, prob, xc)
            if r is None:
                out = None
                break
            diff, jac, s = r
            self.states[k] = [*self.states[k][-(KEEP_STATES - 1) :], (xc, s.initial)]
            out.append((diff, jac * f[None, :], s))
        if len(self._cache) > 16:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = out
        return out

    def weights(self):
        """Per case, the divisor of every residual (noise times case scale)."""
        ws = []
        for case, prob in zip(self.cases, self.problems, strict=True):
            w = np.empty(prob.obs.size)
            for v, b in prob.blocks.items():
                w[b] = self.noise[v] * (case.u_scale if v == "U" else 1.0)
            ws.append(w)
        return ws

    def fun(self, x):
        raw = self.raw(x)
        if raw is None:
            m = sum(p.obs.size for p in self.problems)
            return np.full(m, np.nan)
        return np.concatenate(
            [d / w for (d, _, _), w in zip(raw, self.weights(), strict=True)]
        )

    def jac(self, x):
        raw = self.raw(x)
        if raw is None:
            m = sum(p.obs.size for p in self.problems)
            return np.zeros((m, len(self.free)))
        return np.concatenate(
            [j / w[:, None] for (_, j, _), w in zip(raw, self.weights(), strict=True)]
        )

    def by_variable(self, x):
        """chi2 and point count of every variable at unit noise."""
        raw = self.raw(x)
        chi2 = dict.fromkeys(self.vars, 0.0)
        count = dict.fromkeys(self.vars, 0)
        for case, prob, (d, _, _) in zip(self.cases, self.problems, raw, strict=True):
            for v, b in prob.blocks.items():
                r = d[b] / (case.u_scale if v == "U" else 1.0)
                chi2[v] += float(r @ r)
                count[v] += b.stop - b.start
        return chi2, count


def fit_joint(
    cases: Sequence[JointCase | xr.Dataset | str | Path],
    free: Sequence[str] | str,
    params: Params | None = None,
    *,
    scaling: str = "gap",
    n: int = 64,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    rcond: float = 1e-7,
    max_nfev: int = 100,
    tol: float = 1e-8,
    method: str = "collocation",
) -> JointFitResult:
    """Fit shared material coefficients to several cases at once.

    Args:
        cases: ``JointCase`` objects, or Datasets / NetCDF paths with the
            case parameters in their attributes (``make_case`` with its
            defaults).
        free: the material coefficients to fit (of ``MATERIAL``).
        params: the start of the shared coefficients and the values of the
            fixed ones (scaling "gap": in grain units); default ``Params()``.
        scaling: "gap" (coefficients in grain units, scaled by each case's
            half-gap) or "none" (dimensionless values shared).
        n: finite-volume: cells of the discrete model of every case;
            collocation: of the grid of the model profiles.
        method: the model of every case, as :func:`granpde.fit`'s:
            ``"collocation"`` (the default) or ``"finite-volume"``.
        bounds: extra bounds as in ``granpde.fit``.
        rcond: relative singular-value threshold of the identifiability test,
            in (0, 1).
        max_nfev: model evaluations (of all cases) per fit.
        tol: ``ftol`` and ``xtol`` of ``least_squares``, in (0, 1).

    Returns:
        ``JointFitResult``. Warns ``IdentifiabilityWarning`` if the
        cases cannot determine some coefficients, ``FitWarning`` if a
        coefficient ends at a bound.

    Raises:
        ValueError: an unknown method.
        SettingsError: ``n``, ``rcond``, ``tol`` or ``max_nfev`` out of its
            range (:class:`SettingsTypeError`, also a ``TypeError``: of the
            wrong kind), checked as :func:`granpde.fit` checks them.
        ValueError: no cases, a free name that is not a material coefficient,
            an unknown scaling, or bad bounds.
        NumericalError: the model of some case has no steady state at the start.
    """
    # the options of fit, checked as fit (and the settings' fields) check them
    rcond = real("rcond", rcond, 0.0, 1.0, "()", "fit_joint")
    tol = real("tol", tol, 0.0, 1.0, "()", "fit_joint")
    max_nfev = integer("max_nfev", max_nfev, 1, 1_000_000, "fit_joint")
    model, cells = method_settings(method, None, "fit_joint", n=n)
    if isinstance(cases, (str, Path, xr.Dataset, JointCase)):
        cases = [cases]
    cases = [c if isinstance(c, JointCase) else make_case(c) for c in cases]
    if not cases:
        msg = "cases: give at least one case"
        raise ValueError(msg)
    if scaling not in ("gap", "none"):
        msg = f"scaling={scaling!r}: allowed are 'gap' and 'none'"
        raise ValueError(msg)
    start = Params.or_default(params)
    free = Params.parse_names(free, option="free")
    bad = [q for q in free if q not in MATERIAL]
    if bad:
        msg = (
            f"free: {bad} are case parameters, fixed per case; a joint fit frees "
            f"material coefficients only: {list(MATERIAL)}"
        )
        raise ValueError(msg)
    lo, hi, x0 = _bounds(free, start, bounds)
    problem = _Joint(cases, free, start, scaling, model, cells)
    if problem.raw(x0) is None:
        msg = f"the model has no steady state at the start for some case ({start!r})"
        raise NumericalError(msg)

    def solve(x):
        return optimize.least_squares(
            problem.fun, x, jac=problem.jac, bounds=(lo, hi), method="trf",
            x_scale="jac", max_nfev=max_nfev, ftol=tol, xtol=tol, gtol=1e-15,
        )  # fmt: skip

    # noise levels from the start's residuals, then refits until they settle
    chi2, count = problem.by_variable(x0)
    problem.noise = {v: max(math.sqrt(chi2[v] / count[v]), 1e-12) for v in problem.vars}
    best = solve(x0)
    reweights = 0
    m = sum(count.values())
    for reweights in range(1, MAX_REWEIGHTS + 1):  # noqa: B007
        if problem.raw(best.x) is None:
            msg = (
                "the model has no steady state at the fit's end point "
                f"{dict(zip(free, map(float, best.x), strict=True))}"
            )
            raise NumericalError(msg)
        chi2, count = problem.by_variable(best.x)
        p = len(free)
        new = {
            v: max(math.sqrt(chi2[v] / max(count[v] - p * count[v] / m, 1.0)), 1e-12)
            for v in problem.vars
        }
        change = max(abs(new[v] / problem.noise[v] - 1.0) for v in problem.vars)
        problem.noise = new  # the cached model results do not depend on it
        if change < REWEIGHT_RTOL:
            break
        best = solve(best.x)
    return _result(problem, best, lo, hi, rcond, reweights)


def _result(problem: _Joint, best, lo, hi, rcond, reweights) -> JointFitResult:
    free = problem.free
    x = best.x
    Jw = problem.jac(x)
    r = problem.fun(x)
    info = identifiability(Jw, free, rcond)
    cov, err, corr = _uncertainties(info)
    notes: list[str] = []
    if info["unidentifiable"]:
        text = (
            f"the cases cannot determine {list(info['unidentifiable'])}; "
            "undetermined directions: "
            + "; ".join(
                " ".join(
                    f"{c:+.3g} {q}"
                    for c, q in zip(d, free, strict=True)
                    if abs(c) > 1e-3
                )
                for d in info["null_directions"]
            )
        )
        notes.append(text)
        warnings.warn(text, IdentifiabilityWarning, stacklevel=3)
    # closeness relative to each coefficient's scale, as fit's AT_BOUND_RTOL
    scale = _scales(np.array([getattr(problem.start, q) for q in free]), free)
    at = [q for q, xi, a, b, s in zip(free, x, lo, hi, scale, strict=True)
          if min(abs(xi - a), abs(b - xi)) <= AT_BOUND_RTOL * s]  # fmt: skip
    if at:
        text = f"{at} ended at a bound ({dict(zip(free, map(float, x), strict=True))})"
        notes.append(text)
        warnings.warn(text, FitWarning, stacklevel=3)
    fitted, errors, chi2_sigma = _case_outcomes(problem, problem.raw(x))
    shared = problem.shared(x)
    chi2 = float(r @ r)
    dof = int(r.size - info["rank"])

    def matrix(values, long_name):
        return xr.DataArray(
            values, dims=("param", "param2"),
            coords={"param": list(free), "param2": list(free)},
            attrs={"long_name": long_name, "units": "1"},
        )  # fmt: skip

    return JointFitResult(
        params=shared,
        free=tuple(free),
        scaling=problem.scaling,
        stderr={q: float(e) for q, e in zip(free, err, strict=True)},
        covariance=matrix(cov, "covariance of the shared coefficients"),
        correlation=matrix(corr, "correlation of the shared coefficients"),
        chi2=chi2,
        dof=dof,
        reduced_chi2=chi2 / dof if dof > 0 else math.nan,
        noise=dict(problem.noise),
        chi2_sigma=chi2_sigma,
        unidentifiable=list(info["unidentifiable"]),
        null_directions=[
            " ".join(
                f"{c:+.3g} {q}" for c, q in zip(d, free, strict=True) if abs(c) > 1e-3
            )
            for d in info["null_directions"]
        ],
        singular_values=info["singular_values"],
        cases=list(problem.cases),
        case_params=[c.params(shared, problem.scaling) for c in problem.cases],
        errors=errors,
        fitted=fitted,
        success=bool(best.success) and math.isfinite(chi2),
        message=str(best.message),
        nfev=problem.nfev,
        reweights=reweights,
        notes=notes,
        method=problem.problems[0].method,
        n=problem.problems[0].n,
    )


def _case_outcomes(problem: _Joint, raw) -> tuple[dict, dict, dict]:
    """Per case the model at its points and its errors; chi2 per point against
    the data's own sigmas, per variable."""
    fitted, errors, chi2_sigma = {}, {}, {}
    sig_sum = dict.fromkeys(problem.vars, 0.0)
    sig_n = dict.fromkeys(problem.vars, 0)
    for case, prob, (d, _, _s) in zip(
        problem.cases, problem.problems, raw, strict=True
    ):
        model = {v: prob.obs[b] + d[b] for v, b in prob.blocks.items()}
        fitted[case.name] = model
        errors[case.name] = profile_errors(case, model)
        for v, b in prob.blocks.items():
            if prob.given[v]:
                sig_sum[v] += float(np.sum((d[b] / prob.base_sigma[b]) ** 2))
                sig_n[v] += b.stop - b.start
    for v in problem.vars:
        if sig_n[v]:
            chi2_sigma[v] = sig_sum[v] / sig_n[v]
    return fitted, errors, chi2_sigma
