"""The least-squares problem of a fit: the bounds of the free parameters
(:data:`PHYSICAL_BOUNDS` and the user's), the scattered and retry starts, and
:class:`_Problem`, the weighted residuals of the model at the data's
positions with their exact Jacobian: the collocation solution and its
sensitivities evaluated there (the default), or the finite-volume ones
interpolated there (:func:`interpolation_matrix`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence

import numpy as np
import xarray as xr
from scipy import sparse

from ...core.errors import NumericalError
from ...core.params import ParameterWarning, Params
from ...relaxation.grid import cell_centres, faces
from ...settings.relax import RelaxSettings
from ...settings.steady import SteadySettings
from ..sensitivity.collocation import collocation_sensitivities
from ..sensitivity.finite_volume import steady_sensitivities
from .data import VARIABLES

__all__ = [
    "PHYSICAL_BOUNDS",
    "AT_BOUND_RTOL",
    "interpolation_matrix",
]

#: a parameter is at a bound if it is closer to it than this, relative to its
#: scale (the larger of |start| and |Params() value|); the trust-region
#: iterates stay strictly inside, so exact equality never happens
AT_BOUND_RTOL = 1e-6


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


def interpolation_matrix(y: np.ndarray, nodes: np.ndarray) -> sparse.csr_array:
    """Sparse matrix of piecewise-linear interpolation on uniform ``nodes``.

    Two entries per row (one data point), so the memory and cost grow with the
    number of points, not with points times nodes. Points outside the nodes
    are extrapolated linearly from the two end nodes.
    """
    y = np.asarray(y, dtype=float)
    dx = nodes[1] - nodes[0]
    i = np.clip(np.floor((y - nodes[0]) / dx).astype(int), 0, nodes.size - 2)
    t = (y - nodes[i]) / dx
    rows = np.repeat(np.arange(y.size), 2)
    cols = np.stack([i, i + 1], axis=1).reshape(-1)
    vals = np.stack([1.0 - t, t], axis=1).reshape(-1)
    return sparse.csr_array((vals, (rows, cols)), shape=(y.size, nodes.size))


# -- bounds and starts -----------------------------------------------------------
def _bound_value(q: str, which: str, value, default: float) -> float:
    if value is None:
        return default
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.number)
    ):
        msg = f"bounds: {q} {which}={value!r} must be a number or None (open)"
        raise TypeError(msg)
    value = float(value)
    if math.isnan(value):
        msg = f"bounds: {q} {which} is NaN; give a number, or None for an open bound"
        raise ValueError(msg)
    return value


def _bounds(free, start: Params, bounds: Mapping | None):
    lo = np.array([PHYSICAL_BOUNDS[q][0] for q in free])
    hi = np.array([PHYSICAL_BOUNDS[q][1] for q in free])
    if bounds is not None and not isinstance(bounds, Mapping):
        msg = f"bounds must be a mapping {{name: (low, high)}}, got {bounds!r}"
        raise TypeError(msg)
    for q, pair in (bounds or {}).items():
        if q not in free:
            msg = f"bounds: {q!r} is not a free parameter (free: {list(free)})"
            raise ValueError(msg)
        if isinstance(pair, (str, bytes)) or not isinstance(
            pair, (Sequence, np.ndarray)
        ):
            msg = f"bounds: {q}={pair!r} must be a pair (low, high); None: open"
            raise TypeError(msg)
        if len(pair) != 2:
            msg = (
                f"bounds: {q}={tuple(pair)!r} has {len(pair)} value(s); expected "
                "a pair (low, high), None for an open end"
            )
            raise ValueError(msg)
        a = _bound_value(q, "low", pair[0], -math.inf)
        b = _bound_value(q, "high", pair[1], math.inf)
        if a >= b:
            msg = f"bounds: {q} low {a:g} is not below high {b:g}"
            raise ValueError(msg)
        j = free.index(q)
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


def _scales(x0: np.ndarray, free) -> np.ndarray:
    """Each parameter's scale: the larger of |start| and |Params() value|."""
    base = Params().as_dict()
    return np.array([max(abs(x), abs(base[q])) for x, q in zip(x0, free, strict=True)])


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


def _near_bound(x, lo, hi, scale) -> np.ndarray:
    """-1 (low), +1 (high) or 0 for each parameter: closeness relative to scale."""
    side = np.zeros(x.size, dtype=int)
    side[np.abs(x - lo) <= AT_BOUND_RTOL * scale] = -1
    side[np.abs(hi - x) <= AT_BOUND_RTOL * scale] = 1
    return side


def _retry_starts(best_x, side, x0, lo, hi, free) -> list[np.ndarray]:
    """Starts away from the bounds that a fit ran into.

    For every parameter at a bound: its ``Params()`` value and points at 0.1
    and 1 times its scale inside the bound; the others stay at the best fit.
    Candidates next to the start or the stuck point are dropped.
    """
    base = Params().as_dict()
    scale = _scales(x0, free)
    stuck = np.flatnonzero(side)
    out: list[np.ndarray] = []
    for k in range(3):
        x = best_x.copy()
        for j in stuck:
            edge = lo[j] if side[j] < 0 else hi[j]
            inward = 1.0 if side[j] < 0 else -1.0
            if k == 0:
                trial = base[free[j]]
            else:
                trial = edge + inward * scale[j] * (0.1 if k == 1 else 1.0)
            width = hi[j] - lo[j]
            if not lo[j] < trial < hi[j]:
                trial = edge + inward * 0.5 * width if math.isfinite(width) else x[j]
            x[j] = trial
        fresh = all(
            np.any(np.abs(x - o) > 1e-3 * np.maximum(np.abs(x), np.abs(o)))
            for o in [x0, best_x, *out]
        )
        if fresh:
            out.append(x)
    return out


# -- the least-squares problem -------------------------------------------------------
class _Problem:
    """Weighted residuals and their exact Jacobian at parameter vector x.

    Each variable's residuals are divided by its sigma (given, or 1) times its
    scale (1 where the given sigma is absolute; estimated by
    :meth:`estimate_scales` otherwise).

    The model is the collocation solution (``settings`` a
    :class:`SteadySettings`): profiles and derivatives evaluated at the
    data's positions from its piecewise polynomials, ``n`` only the grid of
    the best-fit profiles; or the finite-volume steady state (``settings`` a
    :class:`RelaxSettings`, ``n`` = its cells) interpolated linearly.
    """

    def __init__(
        self,
        data: xr.Dataset,
        free,
        start: Params,
        settings: RelaxSettings | SteadySettings,
        n: int | None = None,
    ):
        self.free, self.start, self.settings = free, start, settings
        self.method = (
            "finite-volume" if isinstance(settings, RelaxSettings) else "collocation"
        )
        if self.method == "finite-volume":
            n = settings.n
        self.n = n = RelaxSettings().n if n is None else n
        y = data["y"].values
        self.vars = [v for v in VARIABLES if v in data]
        self.y = y
        # the finite-volume grid's interpolation to the data (the collocation
        # is evaluated there directly)
        grids = {"U": faces(n), "phi": cell_centres(n)}
        self.W = (
            {v: interpolation_matrix(y, grids[v]) for v in self.vars}
            if self.method == "finite-volume"
            else {}
        )
        self.obs = np.concatenate([data[v].values for v in self.vars])
        self.given = {v: f"{v}_sigma" in data for v in self.vars}
        self.base_sigma = np.concatenate(
            [
                data[f"{v}_sigma"].values if self.given[v] else np.ones(y.size)
                for v in self.vars
            ]
        )
        self.blocks = {
            v: slice(k * y.size, (k + 1) * y.size) for k, v in enumerate(self.vars)
        }
        self.scale = dict.fromkeys(self.vars, 1.0)
        self.sigma = self.base_sigma.copy()
        self._key = None
        self._last = None
        self._raw: dict = {}
        self._version = 0
        self.z = None
        self.evaluations = 0

    def set_scales(self, scale: Mapping[str, float]) -> None:
        self.scale = dict(scale)
        self.sigma = self.base_sigma.copy()
        for v, block in self.blocks.items():
            self.sigma[block] *= self.scale[v]
        self._version += 1  # the cached residuals used the old weights

    def params(self, x: np.ndarray) -> Params:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=ParameterWarning)
            values = dict(zip(self.free, map(float, x), strict=True))
            return self.start.replace(**values)

    def evaluate(self, x: np.ndarray):
        """(residuals, weighted Jacobian, sensitivities) or None if unsolvable."""
        key = (np.asarray(x, dtype=float).tobytes(), self._version)
        if key == self._key:
            return self._last
        raw = self._model(x)
        out = None
        if raw is not None:
            diff, jac, s = raw
            out = (diff / self.sigma, jac / self.sigma[:, None], s)
        self._key, self._last = key, out
        return out

    def _model(self, x: np.ndarray):
        """(model - data, Jacobian, sensitivities) at x, unweighted, or None.

        The last few are kept: the weights change between the fits of the
        reweighting and the starts come back to shared points, but the steady
        state does not depend on the weights.
        """
        key = np.asarray(x, dtype=float).tobytes()
        if key in self._raw:
            return self._raw[key]
        self.evaluations += 1
        try:
            p = self.params(x)
        except ValueError:
            raw = None  # outside Params' range (an open physical bound reached)
        else:
            # only numerical failures mean "no steady state here": a bad setting
            # (a SettingsError is a ValueError too) must reach the caller
            try:
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", category=ParameterWarning)
                    s = self._sensitivities(p)
            except (NumericalError, FloatingPointError):
                raw = None
            else:
                model, jac = self.at_data(s)
                raw = (model - self.obs, jac, s)
                self.z = s.initial
        if len(self._raw) >= 4:
            self._raw.pop(next(iter(self._raw)))
        self._raw[key] = raw
        return raw

    def _sensitivities(self, p: Params):
        """The model's steady state and its derivatives by the free
        parameters at p, warm-started from ``self.z`` (None: cold)."""
        if self.method == "collocation":
            return collocation_sensitivities(
                p, self.free, self.settings, n=self.n, initial=self.z, estimate=False
            )
        return steady_sensitivities(p, self.free, self.settings, initial=self.z)

    def at_data(self, s) -> tuple[np.ndarray, np.ndarray]:
        """(model, Jacobian) of the sensitivities s at the data's positions,
        the variables stacked: the collocation's piecewise polynomials
        evaluated there, or the finite-volume grid interpolated."""
        if self.method == "collocation":
            at = s.at(self.y)
            return (
                np.concatenate([at[v][0] for v in self.vars]),
                np.concatenate([at[v][1] for v in self.vars], axis=0),
            )
        model = np.concatenate([self.W[v] @ getattr(s, v) for v in self.vars])
        jac = np.concatenate(
            [self.W[v] @ getattr(s, "d" + v).T for v in self.vars], axis=0
        )
        return model, jac

    def fitted(self, s) -> dict[str, np.ndarray]:
        """Each variable of the model s at the data's positions."""
        model = self.at_data(s)[0]
        return {v: model[b] for v, b in self.blocks.items()}

    def fun(self, x: np.ndarray) -> np.ndarray:
        out = self.evaluate(x)
        return np.full(self.obs.size, np.nan) if out is None else out[0]

    def jac(self, x: np.ndarray) -> np.ndarray:
        out = self.evaluate(x)
        if out is None:
            return np.zeros((self.obs.size, len(self.free)))
        return out[1]

    def block_statistics(self, x: np.ndarray, rcond: float):
        """chi2 and degrees of freedom of every variable at ``x``.

        The degrees of freedom are split by leverage: variable v keeps
        ``m_v - trace(H_vv)``, with ``H = J (J^T J)^+ J^T`` the hat matrix of
        the weighted Jacobian, so that the shares add up to ``m - rank`` and
        ``E[chi2_v] = dof_v`` for correct sigmas (exactly for a linear model).
        """
        r, Jw, _ = self.evaluate(x)
        norms = np.linalg.norm(Jw, axis=0)
        Q, s, _ = np.linalg.svd(
            Jw / np.where(norms > 0, norms, 1.0), full_matrices=False
        )
        rank = int(np.sum(s > rcond * s[0])) if s.size and s[0] > 0 else 0
        leverage = np.sum(Q[:, :rank] ** 2, axis=1)
        chi2 = {v: float(r[b] @ r[b]) for v, b in self.blocks.items()}
        dof = {
            v: float(b.stop - b.start - leverage[b].sum())
            for v, b in self.blocks.items()
        }
        return chi2, dof

    def initial_scales(self, estimated) -> dict:
        """First guesses of the estimated scales, from the data alone.

        The noise of a smooth profile sampled densely shows in its second
        differences: ``var(z[i+1] - 2 z[i] + z[i-1]) = 6 s^2`` for white noise
        of standard deviation s (the profile's own curvature adds little).
        Unit weights instead would let a variable with small values (U) count
        for nothing next to one with large noise, or the other way round, and
        the first fit could run away before the reweighting starts.
        """
        y = self.y
        order = np.argsort(y, kind="stable")
        new = dict(self.scale)
        for v in estimated:
            z = (self.obs[self.blocks[v]] / self.base_sigma[self.blocks[v]])[order]
            d2 = z[2:] - 2.0 * z[1:-1] + z[:-2]
            s = math.sqrt(float(np.mean(d2**2)) / 6.0) if d2.size else 0.0
            floor = 1e-14 * max(float(np.max(np.abs(z))), 1e-300)
            new[v] = max(s, floor)
        return new

    def estimate_scales(self, x: np.ndarray, estimated, rcond: float) -> dict:
        """New scales: each estimated variable's ``sqrt(chi2_v / dof_v)``."""
        chi2, dof = self.block_statistics(x, rcond)
        new = dict(self.scale)
        for v in estimated:
            rms = (
                self.scale[v] * math.sqrt(chi2[v] / dof[v]) if dof[v] > 0 else math.nan
            )
            # noise-free data: the scale is the round-off of the fit, never 0
            floor = 1e-14 * max(float(np.max(np.abs(self.obs[self.blocks[v]]))), 1e-300)
            new[v] = max(rms, floor) if math.isfinite(rms) else math.nan
        return new
