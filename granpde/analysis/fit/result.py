"""The outcome of a fit: :class:`FitResult`, a frozen record with its
tables, files and figures.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from ...core.params import Params
from ...io.netcdf import dimensionless, param_attrs
from ...relaxation.grid import cell_centres, faces

__all__ = [
    "FitResult",
]

#: how each weighting mode forms a variable's sigma (FitResult.weighting)
_WEIGHTING_TEXT = {
    "absolute": "{v}_sigma (absolute: the error bars follow it)",
    "scaled": "{v}_sigma times a scale from the residuals",
    "estimated": "noise of {v} estimated from the residuals",
}


def _matrix(values: np.ndarray, free, long_name: str) -> xr.DataArray:
    return xr.DataArray(
        values,
        dims=("param", "param2"),
        coords={"param": list(free), "param2": list(free)},
        name=long_name.split()[0],
        attrs=dimensionless(long_name),
    )


@dataclass(frozen=True, eq=False)
class FitResult:
    """Outcome of :func:`fit`: a frozen record with every field declared.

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
        chi2, dof, reduced_chi2: weighted sum of squares (with the weights
            of ``weighting`` and ``scale``), degrees of freedom (data values
            minus Jacobian rank), and their ratio.
        weighting: variable -> ``"absolute"`` (its given sigma, as absolute
            errors), ``"scaled"`` (its given sigma as relative weights, times
            a scale estimated from the residuals; ``absolute_sigma=False``) or
            ``"estimated"`` (no sigma given: one noise level for all its
            points, estimated from the residuals).
        scale: variable -> the factor on its sigma: 1 for ``"absolute"``, the
            estimated noise level (in the variable's units) for
            ``"estimated"``.
        chi2_by_variable, dof_by_variable: every variable's share of chi2 and
            of the degrees of freedom (split by leverage, so they add up to
            ``dof``); the chi-square test is made per absolute variable.
        absolute_sigma: True if every variable's error bars follow given
            sigmas (all ``weighting`` are ``"absolute"``).
        reweights: refits of the per-variable scales (0 if none estimated).
        unidentifiable: names the data cannot determine;
            ``null_directions`` the undetermined parameter directions (text).
        at_bound: names that stopped at a bound (closer than
            :data:`AT_BOUND_RTOL` times their scale), after up to three retries
            away from it.
        poorly_determined: names with stderr > |estimate|.
        starts: (chi2, success) of every start and retry, at the weights in
            use when it ran.
        notes: the warnings issued, as text.
        data, residuals: the data and (model - data) / sigma per variable.
        sensitivity: the steady state and its derivatives at the best fit.
        singular_values: of the weighted Jacobian, relative to the largest.
        n: cells of the model grid (collocation: of the best-fit profiles
            of :meth:`to_dataset`; finite-volume: of the discrete model).
        vars: the fitted variables (``"U"``, ``"phi"``).
        nfev: model evaluations of the whole fit.
        fitted: variable -> the best-fit model at the data's points.
        full_covariance: the covariance of the free parameters with the
            undetermined directions kept (what :meth:`combination` uses).
        null_space: the undetermined directions as unit vectors.
        method: the model, ``"collocation"`` or ``"finite-volume"`` (see
            :func:`granpde.fit`).
    """

    params: Params
    free: tuple[str, ...] | list[str]
    start: Params
    stderr: dict[str, float]
    covariance: xr.DataArray
    correlation: xr.DataArray
    success: bool
    message: str
    chi2: float
    dof: int
    reduced_chi2: float
    absolute_sigma: bool
    weighting: dict[str, str]
    scale: dict[str, float]
    chi2_by_variable: dict[str, float]
    dof_by_variable: dict[str, float]
    reweights: int
    unidentifiable: list[str]
    null_directions: list[str]
    singular_values: np.ndarray
    at_bound: list[str]
    poorly_determined: list[str]
    starts: list[tuple[float, bool]]
    notes: list[str]
    data: xr.Dataset
    residuals: dict[str, np.ndarray]
    sensitivity: Any
    n: int
    vars: list[str]
    nfev: int
    fitted: dict[str, np.ndarray] = field(repr=False)
    full_covariance: np.ndarray = field(repr=False)
    null_space: list[np.ndarray] = field(repr=False)
    method: str = "collocation"

    def combination(self, weights: Mapping[str, float]) -> tuple[float, float]:
        """Estimate and standard error of sum(w_q q): e.g. ``{"M1": 2, "M2": 1}``.

        A combination along an undetermined direction has stderr NaN.

        Raises:
            ValueError: a name that is not a free parameter, no weights, or a
                weight that is not a finite number.
        """
        if not isinstance(weights, Mapping):
            msg = f"combination: weights={weights!r} must be a mapping {{name: weight}}"
            raise TypeError(msg)
        if not weights:
            msg = "combination: no weights given; e.g. {'M1': 2, 'M2': 1}"
            raise ValueError(msg)
        unknown = [q for q in weights if q not in self.free]
        if unknown:
            msg = (
                f"combination: {unknown} not among the free parameters "
                f"{list(self.free)}; only fitted parameters have error bars"
            )
            raise ValueError(msg)
        for q, w in weights.items():
            if (
                isinstance(w, (bool, np.bool_))
                or not isinstance(w, (int, float, np.number))
                or not math.isfinite(w)
            ):
                msg = f"combination: weight {q}={w!r} must be a finite number"
                raise ValueError(msg)
        a = np.array([float(weights.get(q, 0.0)) for q in self.free])
        x = np.array([getattr(self.params, q) for q in self.free])
        along = [abs(a @ d) for d in self.null_space]
        if any(v > 1e-6 * np.linalg.norm(a) for v in along):
            return float(a @ x), math.nan
        return float(a @ x), float(math.sqrt(max(a @ self.full_covariance @ a, 0.0)))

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
            "weighting": dict(self.weighting),
            "scale": {v: clean(s) for v, s in self.scale.items()},
            "chi2_by_variable": {v: clean(c) for v, c in self.chi2_by_variable.items()},
            "dof_by_variable": {v: clean(d) for v, d in self.dof_by_variable.items()},
            "reweights": self.reweights,
            "unidentifiable": list(self.unidentifiable),
            "null_directions": list(self.null_directions),
            "at_bound": list(self.at_bound),
            "poorly_determined": list(self.poorly_determined),
            "starts": [{"cost": clean(c), "success": s} for c, s in self.starts],
            "notes": list(self.notes),
            "params": self.params.as_dict(),
            "start": self.start.as_dict(),
            "n": self.n,
            "method": self.method,
        }

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text (NaN written as null), as in ``fit.json``."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)

    def to_dataset(self) -> xr.Dataset:
        """Data, best fit at the data's y, residuals and the model profiles;
        the attributes hold the estimates, the fit's statistics, ``n``, ``method``
        and a ``title`` naming the fit and its model."""
        ds = self.data.copy()
        s = self.sensitivity
        for v in self.vars:
            ds[f"{v}_fit"] = (
                "y",
                self.fitted[v],
                dimensionless(f"best-fit {v} at the data"),
            )
            ds[f"{v}_residual"] = (
                "y",
                self.residuals[v],
                dimensionless(
                    f"({v}_fit - {v}) / sigma (weighted residual; sigma: "
                    f"{_WEIGHTING_TEXT[self.weighting[v]].format(v=v)})"
                ),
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
        for key in ("chi2", "dof", "reduced_chi2", "n", "method"):
            ds.attrs[key] = getattr(self, key)
        ds.attrs.update(
            success=int(self.success),
            absolute_sigma=int(self.absolute_sigma),
            free=",".join(self.free),
            unidentifiable=",".join(self.unidentifiable),
            at_bound=",".join(self.at_bound),
            message=self.message,
        )
        for v in self.vars:
            ds.attrs[f"{v}_weighting"] = self.weighting[v]
            ds.attrs[f"{v}_scale"] = self.scale[v]
        # what the file is (a Dataset along y_face is otherwise titled
        # "relaxed (steady) states"; the data's attributes are not kept)
        ds.attrs["title"] = (
            f"granpde fit of {', '.join(self.free)} to measured steady profiles "
            f"({self.method} model)"
        )
        return ds

    def __str__(self) -> str:
        state = "converged" if self.success else "FAILED"
        if self.success and self.at_bound:
            state = "converged at a bound"
        lines = [
            f"fit of {', '.join(self.free)}, {self.method} model ({state}: "
            f"{self.message})",
            f"  chi2 = {self.chi2:.6g}, dof = {self.dof}, reduced chi2 = "
            f"{self.reduced_chi2:.4g}",
        ]
        for v in self.vars:
            how = _WEIGHTING_TEXT[self.weighting[v]].format(v=v)
            if self.weighting[v] == "estimated":
                how += f" = {self.scale[v]:.3g}"
            elif self.weighting[v] == "scaled":
                how += f" (scale {self.scale[v]:.3g})"
            if self.weighting[v] == "estimated":
                # sigma estimated from the residuals: chi2 = dof by construction
                fit_of_v = (
                    f"chi2 = dof = {self.dof_by_variable[v]:.4g} by that estimate"
                )
            else:
                fit_of_v = (
                    f"chi2 = {self.chi2_by_variable[v]:.4g} "
                    f"for {self.dof_by_variable[v]:.4g} dof"
                )
            lines.append(f"  {v}: sigma = {how}; {fit_of_v}")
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
