"""Calibration: parameters fitted to measured steady profiles, with error bars.

Weighted least squares (:func:`scipy.optimize.least_squares`, trust-region
reflective, within the physical bounds of :class:`~granpde.params.Params`) on
the steady state of the relaxation's discrete system at ``n`` cells, with the
exact sensitivities of :mod:`granpde.sensitivity` as the Jacobian. Model
profiles reach the data's positions by linear interpolation (U between faces,
phi between cell centres, extrapolated linearly over the half cells next to the
plates), which is as accurate as the discretisation (second order) and keeps the
Jacobian exact. See ``docs/calibration.md``.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import xarray as xr
from scipy import optimize, stats

from .errors import NumericalError
from .grid import cell_centres, faces
from .params import ParameterWarning, Params, caller_stacklevel
from .sensitivity import steady_sensitivities
from .storage import dimensionless, param_attrs

__all__ = [
    "fit",
    "FitResult",
    "FitWarning",
    "IdentifiabilityWarning",
    "PHYSICAL_BOUNDS",
    "load_profile_data",
]

VARIABLES = ("U", "phi")

#: allowed range of every parameter (open ends where Params needs a strict bound)
PHYSICAL_BOUNDS: dict[str, tuple[float, float]] = {
    "B31": (0.0, math.inf),
    "B32": (0.0, math.inf),
    "k": (0.0, math.inf),
    "M1": (-math.inf, math.inf),
    "M2": (-math.inf, math.inf),
    "Bp": (-math.inf, 0.0),
    "Br": (-math.inf, 0.0),
    "phi_c": (0.0, 1.0),
    "S": (0.0, math.inf),
    "alpha_deg": (0.0, 90.0),
    "G": (0.0, math.inf),
    "N": (0.0, 1.0),
}


class IdentifiabilityWarning(UserWarning):
    """The data cannot determine some of the free parameters."""


class FitWarning(UserWarning):
    """A fit that converged but looks suspicious: at a bound, starts that
    disagree, or a chi-square inconsistent with the given sigma."""


# -- data ----------------------------------------------------------------------
def load_profile_data(data: xr.Dataset | str | Path) -> xr.Dataset:
    """Read and check measured profiles: a Dataset, or a NetCDF or CSV file.

    The data need a coordinate (or CSV column) ``y`` in [-1, 1] and ``U`` and/or
    ``phi``; ``U_sigma`` and ``phi_sigma`` (standard deviations, > 0) are
    optional. NetCDF files are recognised by the suffix .nc/.nc4/.netcdf, CSV by
    .csv (with a header line naming the columns).

    Raises:
        ValueError: a missing or bad variable; the message names it.
        FileNotFoundError: no such file.
    """
    if isinstance(data, (str, Path)):
        data = _read_file(Path(data))
    if not isinstance(data, xr.Dataset):
        kind = type(data).__name__
        msg = f"data must be an xarray.Dataset or a file path, got {kind}"
        raise TypeError(msg)
    if "y" not in data.variables:
        msg = f"data: no coordinate 'y' (has {sorted(map(str, data.variables))})"
        raise ValueError(msg)
    y = np.asarray(data["y"].values, dtype=float)
    if y.ndim != 1 or y.size == 0:
        msg = f"data: y must be a non-empty 1D array, got shape {y.shape}"
        raise ValueError(msg)
    out = {"y": y}
    for name in ("y", *VARIABLES, "U_sigma", "phi_sigma"):
        if name not in data.variables:
            continue
        v = np.broadcast_to(np.asarray(data[name].values, dtype=float), y.shape)
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            i = int(bad[0])
            msg = (
                f"data: {name} is not finite at index {i} (value {v[i]}); "
                "all values must be finite numbers"
            )
            raise ValueError(msg)
        out[name] = v
    if np.any(np.abs(y) > 1):
        i = int(np.argmax(np.abs(y)))
        msg = f"data: y={y[i]:g} (index {i}) is outside [-1, 1]; y must lie in [-1, 1]"
        raise ValueError(msg)
    if not any(v in out for v in VARIABLES):
        msg = "data: has neither 'U' nor 'phi'; at least one of them is needed"
        raise ValueError(msg)
    for v in VARIABLES:
        sname = f"{v}_sigma"
        if sname in out and v not in out:
            msg = f"data: {sname} given without {v}"
            raise ValueError(msg)
        if sname in out and np.any(out[sname] <= 0):
            i = int(np.argmin(out[sname]))
            msg = f"data: {sname}={out[sname][i]:g} at index {i}; sigma must be > 0"
            raise ValueError(msg)
    return xr.Dataset(
        {k: ("y", v, {"units": "1"}) for k, v in out.items() if k != "y"},
        coords={"y": ("y", y, dimensionless("position across the gap"))},
    )


def _read_file(path: Path) -> xr.Dataset:
    if not path.is_file():
        msg = f"data file {str(path)!r} does not exist"
        raise FileNotFoundError(msg)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        import pandas as pd

        try:
            frame = pd.read_csv(path, comment="#")
        except Exception as err:
            msg = f"data file {str(path)!r} is not a readable CSV file: {err}"
            raise ValueError(msg) from err
        frame.columns = [str(c).strip() for c in frame.columns]
        if "y" not in frame.columns:
            msg = f"data file {str(path)!r}: no column 'y' (has {list(frame.columns)})"
            raise ValueError(msg)
        return xr.Dataset(
            {
                c: ("y", frame[c].to_numpy(dtype=float))
                for c in frame.columns
                if c != "y"
            },
            coords={"y": frame["y"].to_numpy(dtype=float)},
        )
    if suffix in (".nc", ".nc4", ".netcdf"):
        try:
            return xr.load_dataset(path)
        except Exception as err:
            msg = f"data file {str(path)!r} is not a readable NetCDF file: {err}"
            raise ValueError(msg) from err
    msg = f"data file {str(path)!r}: expected a .nc or .csv file"
    raise ValueError(msg)


def interpolation_matrix(y: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Dense matrix of piecewise-linear interpolation on uniform ``nodes``.

    Points outside the nodes are extrapolated linearly from the two end nodes.
    """
    dx = nodes[1] - nodes[0]
    i = np.clip(np.floor((y - nodes[0]) / dx).astype(int), 0, nodes.size - 2)
    t = (y - nodes[i]) / dx
    W = np.zeros((y.size, nodes.size))
    rows = np.arange(y.size)
    W[rows, i] = 1.0 - t
    W[rows, i + 1] = t
    return W


# -- bounds and starts -----------------------------------------------------------
def _bounds(free, start: Params, bounds: Mapping | None):
    lo = np.array([PHYSICAL_BOUNDS[q][0] for q in free])
    hi = np.array([PHYSICAL_BOUNDS[q][1] for q in free])
    for q, (a, b) in (bounds or {}).items():
        if q not in free:
            msg = f"bounds: {q!r} is not a free parameter (free: {list(free)})"
            raise ValueError(msg)
        j = free.index(q)
        a = -math.inf if a is None else float(a)
        b = math.inf if b is None else float(b)
        lo[j], hi[j] = max(lo[j], a), min(hi[j], b)
        if not lo[j] < hi[j]:
            msg = (
                f"bounds: {q}=({a:g}, {b:g}) leaves no room within the physical "
                f"range {PHYSICAL_BOUNDS[q]}"
            )
            raise ValueError(msg)
    x0 = np.array([getattr(start, q) for q in free])
    for j, q in enumerate(free):
        if not lo[j] <= x0[j] <= hi[j]:
            msg = f"start {q}={x0[j]:g} is outside its bounds [{lo[j]:g}, {hi[j]:g}]"
            raise ValueError(msg)
    return lo, hi, x0


def _extra_starts(x0, lo, hi, free, count, rng) -> list[np.ndarray]:
    """Starts scattered around x0: factors exp(N(0, 0.5)), kept inside bounds."""
    base = Params().as_dict()
    out = []
    for _ in range(count):
        x = x0.copy()
        for j, q in enumerate(free):
            mag = abs(x0[j]) if x0[j] != 0 else abs(base[q])
            trial = x0[j] + mag * (math.exp(rng.normal(0.0, 0.5)) - 1.0) * (
                1 if x0[j] >= 0 else -1
            )
            if not lo[j] < trial < hi[j]:
                edge = lo[j] if trial <= lo[j] else hi[j]
                trial = 0.5 * (x0[j] + edge)
            x[j] = trial
        out.append(x)
    return out


# -- the least-squares problem -------------------------------------------------------
class _Problem:
    """Weighted residuals and their exact Jacobian at parameter vector x."""

    def __init__(self, data: xr.Dataset, free, start: Params, n: int, mobility: float):
        self.free, self.start, self.n, self.mobility = free, start, n, mobility
        y = data["y"].values
        self.vars = [v for v in VARIABLES if v in data]
        grids = {
            "U": np.linspace(-1.0, 1.0, n + 1),
            "phi": -1.0 + (np.arange(n) + 0.5) * 2.0 / n,
        }
        self.W = {v: interpolation_matrix(y, grids[v]) for v in self.vars}
        self.obs = np.concatenate([data[v].values for v in self.vars])
        self.sigma = np.concatenate(
            [
                data[f"{v}_sigma"].values if f"{v}_sigma" in data else np.ones(y.size)
                for v in self.vars
            ]
        )
        self.absolute_sigma = all(f"{v}_sigma" in data for v in self.vars)
        self._key = None
        self._last = None
        self.z = None
        self.evaluations = 0

    def params(self, x: np.ndarray) -> Params:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=ParameterWarning)
            values = dict(zip(self.free, map(float, x), strict=True))
            return self.start.replace(**values)

    def evaluate(self, x: np.ndarray):
        """(residuals, weighted Jacobian, sensitivities) or None if unsolvable."""
        key = np.asarray(x, dtype=float).tobytes()
        if key == self._key:
            return self._last
        self.evaluations += 1
        try:
            p = self.params(x)
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", category=ParameterWarning)
                s = steady_sensitivities(
                    p, self.free, n=self.n, z0=self.z, mobility=self.mobility
                )
        except (ValueError, NumericalError, FloatingPointError):
            out = None
        else:
            model = np.concatenate([self.W[v] @ getattr(s, v) for v in self.vars])
            jac = np.concatenate(
                [self.W[v] @ getattr(s, "d" + v).T for v in self.vars], axis=0
            )
            out = ((model - self.obs) / self.sigma, jac / self.sigma[:, None], s)
            self.z = s.z
        self._key, self._last = key, out
        return out

    def fun(self, x: np.ndarray) -> np.ndarray:
        out = self.evaluate(x)
        return np.full(self.obs.size, np.nan) if out is None else out[0]

    def jac(self, x: np.ndarray) -> np.ndarray:
        out = self.evaluate(x)
        if out is None:
            return np.zeros((self.obs.size, len(self.free)))
        return out[1]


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
def _matrix(values: np.ndarray, free, long_name: str) -> xr.DataArray:
    return xr.DataArray(
        values,
        dims=("param", "param2"),
        coords={"param": list(free), "param2": list(free)},
        name=long_name.split()[0],
        attrs=dimensionless(long_name),
    )


class FitResult:
    """Outcome of :func:`fit`.

    Attributes:
        params: best-fit :class:`Params` (the fixed ones from the start).
        free: names of the fitted parameters.
        start: the starting parameters.
        stderr: name -> standard error; NaN (JSON null) for parameters the data
            cannot determine.
        covariance, correlation: DataArrays over (param, param2); NaN rows and
            columns for unidentifiable parameters.
        success, message: from the optimiser (success also requires a finite
            chi-square).
        chi2, dof, reduced_chi2: weighted sum of squares, degrees of freedom
            (data points minus Jacobian rank), and their ratio.
        absolute_sigma: True if the data's sigmas were used as absolute errors;
            otherwise the covariance is scaled by the reduced chi-square.
        unidentifiable: names the data cannot determine;
            ``null_directions`` the undetermined parameter directions (text).
        at_bound: names that stopped at a bound.
        poorly_determined: names with stderr > |estimate|.
        starts: (cost, success) of every start.
        notes: the warnings issued, as text.
        data, residuals: the data and (model - data) / sigma per variable.
        sensitivity: the steady state and its derivatives at the best fit.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def combination(self, weights: Mapping[str, float]) -> tuple[float, float]:
        """Estimate and standard error of sum(w_q q): e.g. ``{"M1": 2, "M2": 1}``.

        A combination along an undetermined direction has stderr NaN.
        """
        a = np.array([float(weights.get(q, 0.0)) for q in self.free])
        x = np.array([getattr(self.params, q) for q in self.free])
        along = [abs(a @ d) for d in self._null]
        if any(v > 1e-6 * np.linalg.norm(a) for v in along):
            return float(a @ x), math.nan
        return float(a @ x), float(math.sqrt(max(a @ self._cov_full @ a, 0.0)))

    def to_dict(self) -> dict:
        """Strict-JSON-ready summary (NaN becomes None)."""

        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v

        corr = self.correlation.values
        return {
            "success": bool(self.success),
            "message": self.message,
            "free": list(self.free),
            "estimates": {q: getattr(self.params, q) for q in self.free},
            "stderr": {q: clean(v) for q, v in self.stderr.items()},
            "correlation": {
                q: {r: clean(float(corr[i, j])) for j, r in enumerate(self.free)}
                for i, q in enumerate(self.free)
            },
            "chi2": clean(self.chi2),
            "dof": self.dof,
            "reduced_chi2": clean(self.reduced_chi2),
            "absolute_sigma": self.absolute_sigma,
            "unidentifiable": list(self.unidentifiable),
            "null_directions": list(self.null_directions),
            "at_bound": list(self.at_bound),
            "poorly_determined": list(self.poorly_determined),
            "starts": [{"cost": clean(c), "success": s} for c, s in self.starts],
            "notes": list(self.notes),
            "params": self.params.as_dict(),
            "start": self.start.as_dict(),
            "n": self.n,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)

    def to_dataset(self) -> xr.Dataset:
        """Data, best fit at the data's y, residuals and the model profiles."""
        ds = self.data.copy()
        s = self.sensitivity
        for v in self.vars:
            ds[f"{v}_fit"] = (
                "y",
                self._model[v],
                dimensionless(f"best-fit {v} at the data"),
            )
            ds[f"{v}_residual"] = (
                "y",
                self.residuals[v],
                dimensionless(f"({v}_fit - {v}) / {v}_sigma (weighted residual)"),
            )
            ds[v].attrs.setdefault("long_name", f"measured {v}")
            if f"{v}_sigma" in ds:
                ds[f"{v}_sigma"].attrs.setdefault(
                    "long_name", f"standard deviation of the measured {v}"
                )
                ds[f"{v}_sigma"].attrs.setdefault("units", "1")
        n = s.n
        ds = ds.assign_coords(
            y_model=(
                "y_model",
                cell_centres(n),
                dimensionless("cell centres of the model grid"),
            ),
            y_face=(
                "y_face",
                faces(n),
                dimensionless("cell faces of the model grid"),
            ),
        )
        ds["U_model"] = ("y_face", s.U, dimensionless("best-fit velocity profile"))
        ds["phi_model"] = ("y_model", s.phi, dimensionless("best-fit volume fraction"))
        ds["covariance"] = self.covariance
        ds["correlation"] = self.correlation
        ds = ds.assign_coords(
            param=("param", list(self.free), {"long_name": "fitted parameter"}),
            param2=("param2", list(self.free), {"long_name": "fitted parameter"}),
        )
        ds["stderr"] = (
            "param",
            [self.stderr[q] for q in self.free],
            dimensionless("standard error (NaN: not determined by the data)"),
        )
        ds.attrs.update(param_attrs(self.params))
        for key in ("chi2", "dof", "reduced_chi2", "n"):
            ds.attrs[key] = getattr(self, key)
        ds.attrs.update(
            success=int(self.success),
            absolute_sigma=int(self.absolute_sigma),
            free=",".join(self.free),
            unidentifiable=",".join(self.unidentifiable),
            at_bound=",".join(self.at_bound),
            message=self.message,
        )
        return ds

    def __str__(self) -> str:
        lines = [
            f"fit of {', '.join(self.free)} "
            f"({'converged' if self.success else 'FAILED'}: {self.message})",
            f"  chi2 = {self.chi2:.6g}, dof = {self.dof}, reduced chi2 = "
            f"{self.reduced_chi2:.4g}"
            + ("" if self.absolute_sigma else " (unit weights: covariance scaled)"),
        ]
        for q in self.free:
            err = self.stderr[q]
            tag = "not determined by the data" if q in self.unidentifiable else ""
            tag = tag or ("at a bound" if q in self.at_bound else "")
            text = f"+- {err:.3g}" if math.isfinite(err) else "+- ?"
            value = getattr(self.params, q)
            lines.append(f"  {q:10s} = {value:<12.6g} {text:12s} {tag}".rstrip())
        if {"M1", "M2"} <= set(self.free):
            v, e = self.combination({"M1": 2.0, "M2": 1.0})
            lines.append(f"  {'2M1+M2':10s} = {v:<12.6g} +- {e:.3g}")
        corr = self.correlation.values
        for i, q in enumerate(self.free):
            for j in range(i + 1, len(self.free)):
                if abs(corr[i, j]) > 0.9:
                    lines.append(
                        f"  strong correlation {q}-{self.free[j]}: {corr[i, j]:+.4f}"
                    )
        lines += [f"  note: {t}" for t in self.notes]
        return "\n".join(lines)

    __repr__ = __str__


# -- fit -------------------------------------------------------------------------
def fit(
    data: xr.Dataset | str | Path,
    free: Sequence[str] | str,
    params: Params | None = None,
    *,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    n: int = 256,
    starts: int = 1,
    seed: int = 0,
    rcond: float = 1e-7,
    absolute_sigma: bool | None = None,
    mobility: float = 1.0,
    max_nfev: int = 200,
    tol: float = 1e-10,
) -> FitResult:
    """Fit parameters to measured steady profiles by weighted least squares.

    Args:
        data: Dataset or .nc/.csv path with ``y`` in [-1, 1], ``U`` and/or
            ``phi``, optional ``U_sigma``/``phi_sigma`` (standard deviations;
            default 1, unit weights); see :func:`load_profile_data`.
        free: names of the parameters to fit (sequence or "B31,Br").
        params: the start, and the values of the fixed parameters (default
            ``Params()``).
        bounds: extra bounds ``{name: (lo, hi)}`` (None: open), intersected with
            :data:`PHYSICAL_BOUNDS`.
        n: cells of the discrete model (the fit is second-order accurate in 1/n).
        starts: number of starts; the extra ones are scattered around the start
            (seeded by ``seed``) and the best is kept; disagreeing minima are
            reported.
        rcond: relative singular-value threshold of the identifiability test.
        absolute_sigma: use the sigmas as absolute errors (default: when sigmas
            are given for every fitted variable); otherwise the covariance is
            scaled by the reduced chi-square.
        mobility: relaxation mobility (does not change the steady state).
        max_nfev: model evaluations per start.
        tol: ``ftol`` and ``xtol`` of ``least_squares`` (``gtol`` is 1e-15).

    Returns:
        :class:`FitResult`. Warns :class:`IdentifiabilityWarning` if the data
        cannot determine some parameters, :class:`FitWarning` for a fit at a
        bound, starts that disagree or a chi-square inconsistent with sigma.

    Raises:
        ValueError: bad data, names or bounds.
        NumericalError: the model has no steady state at the start.
    """
    start = Params() if params is None else params
    if not isinstance(start, Params):
        msg = f"params must be a granpde.Params, got {type(start).__name__}"
        raise TypeError(msg)
    free = Params.parse_names(free, option="free")
    ds = load_profile_data(data)
    lo, hi, x0 = _bounds(free, start, bounds)
    if int(starts) < 1:
        msg = f"starts={starts!r} must be at least 1"
        raise ValueError(msg)
    problem = _Problem(ds, free, start, int(n), mobility)
    if problem.obs.size < len(free):
        msg = f"data: {problem.obs.size} values cannot determine {len(free)} parameters"
        raise ValueError(msg)
    if problem.evaluate(x0) is None:
        msg = f"the model has no steady state at the start {start!r}"
        raise NumericalError(msg)
    extra = _extra_starts(
        x0, lo, hi, free, int(starts) - 1, np.random.default_rng(seed)
    )
    runs = [_least_squares(problem, x, x0, lo, hi, max_nfev, tol) for x in [x0, *extra]]
    good = [r for r in runs if r.success and np.isfinite(r.cost)]
    best = min(good or runs, key=lambda r: r.cost if np.isfinite(r.cost) else np.inf)
    if absolute_sigma is None:
        absolute_sigma = problem.absolute_sigma
    _undrift(problem, best, x0, lo, hi, rcond)
    return _result(problem, ds, best, runs, lo, hi, rcond, bool(absolute_sigma))


def _least_squares(problem, x, x0, lo, hi, max_nfev, tol):
    """One bounded trust-region fit from ``x`` with the exact Jacobian."""
    problem.z = None if x is not x0 else problem.z  # warm state only from x0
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


def _result(problem, ds, best, runs, lo, hi, rcond, absolute_sigma) -> FitResult:
    free = problem.free
    out = problem.evaluate(best.x)
    if out is None:
        msg = "the model failed at the optimiser's final point"
        raise NumericalError(msg)
    r, Jw, s = out
    info = identifiability(Jw, free, rcond)
    chi2 = float(r @ r)
    dof = problem.obs.size - info["rank"]
    red = chi2 / dof if dof > 0 else math.nan
    cov = info["pinv"] * (1.0 if absolute_sigma else red)
    masked = cov.copy()
    masked[info["mask"], :] = np.nan
    masked[:, info["mask"]] = np.nan
    err = np.sqrt(np.clip(np.diag(masked), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = masked / np.outer(err, err)
    x = best.x
    at_bound = tuple(
        q
        for j, q in enumerate(free)
        if best.active_mask[j] != 0 or x[j] in (lo[j], hi[j])
    )
    poor = tuple(
        q for j, q in enumerate(free) if math.isfinite(err[j]) and err[j] > abs(x[j])
    )
    directions = tuple(_direction_text(d, free) for d in info["null_directions"])
    model, res, k = {}, {}, 0
    for v in problem.vars:
        m = ds[v].size
        model[v] = problem.W[v] @ getattr(s, v)
        res[v] = r[k : k + m]
        k += m
    notes = _diagnose(info, directions, at_bound, runs, best, lo, hi, free)
    notes += _poor_notes(poor, x, problem.start, err, corr, free)
    notes += _chi2_note(chi2, dof, absolute_sigma)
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
        reduced_chi2=float(red),
        absolute_sigma=absolute_sigma,
        unidentifiable=info["unidentifiable"],
        null_directions=directions,
        singular_values=info["singular_values"],
        at_bound=at_bound,
        poorly_determined=poor,
        starts=[(float(q.cost) * 2, bool(q.success)) for q in runs],
        notes=notes,
        data=ds,
        residuals=res,
        sensitivity=s,
        n=problem.n,
        vars=problem.vars,
        nfev=problem.evaluations,
        _model=model,
        _cov_full=cov,
        _null=info["null_directions"],
    )


def _diagnose(info, directions, at_bound, runs, best, lo, hi, free) -> list[str]:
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
            f"{best.x[j]:g}): the best fit may lie outside the allowed range or "
            "the optimiser ran into a local minimum; try other starts or fix it"
        )
        _note(notes, msg)
    costs = [2 * r.cost for r in runs if r.success and np.isfinite(r.cost)]
    best_cost = 2 * best.cost
    other = [c for c in costs if c > best_cost * (1 + 1e-6) + 1e-12]
    if other:
        msg = (
            f"{len(other)} of {len(runs)} starts ended at worse minima (chi2 "
            f"{', '.join(f'{c:.4g}' for c in other)} vs best {best_cost:.4g}): "
            "the problem has local minima"
        )
        _note(notes, msg)
    failed = sum(1 for r in runs if not (r.success and np.isfinite(r.cost)))
    if failed:
        msg = f"{failed} of {len(runs)} starts did not converge"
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


def _chi2_note(chi2: float, dof: int, absolute_sigma: bool) -> list[str]:
    if not absolute_sigma or dof <= 0:
        return []
    p = float(stats.chi2.sf(chi2, dof))
    if p >= 1e-3:
        return []
    msg = (
        f"chi2 = {chi2:.4g} for {dof} degrees of freedom (p = {p:.2g}) is "
        "inconsistent with the given sigma: the fit is at a local minimum, the "
        "model misses the data, or the sigmas are too small"
    )
    warnings.warn(msg, FitWarning, stacklevel=caller_stacklevel())
    return [msg]
