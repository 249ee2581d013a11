"""Calibration: parameters fitted to measured steady profiles, with error bars.

Weighted least squares (:func:`scipy.optimize.least_squares`, trust-region
reflective, within the physical bounds of :class:`~granpde.core.params.Params`) on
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
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from scipy import optimize, sparse, stats

from ..core.checks import check_request, integer, real
from ..core.errors import NumericalError
from ..core.params import ParameterWarning, Params, caller_stacklevel
from ..io.netcdf import dimensionless, param_attrs
from ..relaxation.grid import cell_centres, faces
from ..settings.specs import RelaxSettings
from .sensitivity import relax_settings, steady_sensitivities

__all__ = [
    "fit",
    "FitResult",
    "FitWarning",
    "IdentifiabilityWarning",
    "PHYSICAL_BOUNDS",
    "MAX_DATA_ROWS",
    "MAX_STARTS",
    "load_profile_data",
]

VARIABLES = ("U", "phi")

#: column names read as the standard deviation of variable v, in this order
SIGMA_NAMES = ("{v}_sigma", "{v}_err", "{v}_std", "sigma_{v}")

#: most data rows (points across the gap) a fit reads: a profile needs no more
#: points than the model has cells; bin raw (per-particle) data first
MAX_DATA_ROWS = 1_000_000

#: most starts of one fit (each costs about as much as the fit itself)
MAX_STARTS = 100
#: the smallest sigma, relative to the largest |value| of its variable: data
#: given to 16 digits carry errors of 1e-16 of their size, and a sigma far
#: below that makes weights beyond what double precision resolves
MIN_RELATIVE_SIGMA = 1e-12

#: a parameter is at a bound if it is closer to it than this, relative to its
#: scale (the larger of |start| and |Params() value|); the trust-region
#: iterates stay strictly inside, so exact equality never happens
AT_BOUND_RTOL = 1e-6

#: most fits of the per-variable reweighting; it stops when the scales change
#: by less than REWEIGHT_RTOL (it usually takes two or three)
MAX_REWEIGHTS = 10
REWEIGHT_RTOL = 1e-4

#: two-sided probability below which a chi-square is flagged
CHI2_ALPHA = 1e-3

# names that suggest an uncertainty column the reader would otherwise skip
_LOOKS_LIKE_ERROR = re.compile(r"sigma|err|std|unc|dev", re.IGNORECASE)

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
    """A fit that converged but looks suspicious (at a bound, starts that
    disagree, a chi-square too large or too small for the given sigma), or
    data columns that are not read."""


#: how each weighting mode forms a variable's sigma (FitResult.weighting)
_WEIGHTING_TEXT = {
    "absolute": "{v}_sigma (absolute: the error bars follow it)",
    "scaled": "{v}_sigma times a scale from the residuals",
    "estimated": "noise of {v} estimated from the residuals",
}


# -- checks of the options --------------------------------------------------------
def _integer(name: str, value, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi] (:func:`granpde.core.checks.integer`)."""
    return integer(name, value, lo, hi, "fit")


def _real_in_unit_interval(name: str, value) -> float:
    """``value`` as a float in the open interval (0, 1)."""
    return real(name, value, 0.0, 1.0, "()", "fit")


def _check_options(
    settings, n, mobility, starts, seed, rcond, tol, absolute_sigma, max_nfev
):
    """The fit's options, checked before any work; returns them converted."""
    # n and mobility mean what they mean to the relaxation: the same checks,
    # and a SettingsError naming the field
    relax = relax_settings(settings, "fit", n=n, mobility=mobility)
    starts = _integer("starts", starts, 1, MAX_STARTS)
    if seed is not None:  # None: fresh entropy, as numpy's default_rng
        seed = _integer("seed", seed, 0, 2**63 - 1)
    max_nfev = _integer("max_nfev", max_nfev, 1, 1_000_000)
    rcond = _real_in_unit_interval("rcond", rcond)
    tol = _real_in_unit_interval("tol", tol)
    if absolute_sigma is not None and not isinstance(absolute_sigma, (bool, np.bool_)):
        msg = f"absolute_sigma={absolute_sigma!r} must be True, False or None"
        raise TypeError(msg)
    absolute = True if absolute_sigma is None else bool(absolute_sigma)
    return relax, starts, seed, rcond, tol, absolute, max_nfev


# -- data ----------------------------------------------------------------------
def sigma_names(variable: str) -> tuple[str, ...]:
    """The column names read as the standard deviation of ``variable``."""
    return tuple(s.format(v=variable) for s in SIGMA_NAMES)


def load_profile_data(data: xr.Dataset | str | Path) -> xr.Dataset:
    """Read and check measured profiles: a Dataset, or a NetCDF or CSV file.

    The data need a coordinate (or CSV column) ``y`` in [-1, 1] and ``U`` and/or
    ``phi``, one value per y. The standard deviation (> 0) of a variable is
    optional and read from a column named ``U_sigma``, ``U_err``, ``U_std`` or
    ``sigma_U`` (likewise for phi; one of them). NetCDF files are recognised by
    the suffix .nc/.nc4/.netcdf, CSV by .csv (with a header line naming the
    columns). At most :data:`MAX_DATA_ROWS` points. U must not be 0 at every
    point, and a sigma must be at least :data:`MIN_RELATIVE_SIGMA` times the
    largest |value| of its variable.

    Returns:
        Dataset on ``y`` with ``U`` and/or ``phi`` and their ``*_sigma``
        (renamed from the name found).

    Raises:
        ValueError: a missing, duplicated or bad variable or column; the
            message names the file, the variable and the value.
        FileNotFoundError: no such file.
        IsADirectoryError: the path is a folder.

    Warns:
        FitWarning: a CSV column, or a variable whose name suggests an error,
            that is not read; phi outside [0, 1] (naming the first point).
    """
    label = "data"
    csv = False
    if isinstance(data, (str, Path)):
        label = f"data file {str(data)!r}"
        csv = Path(data).suffix.lower() == ".csv"
        data = _read_file(Path(data))
    if not isinstance(data, xr.Dataset):
        kind = type(data).__name__
        msg = f"data must be an xarray.Dataset or a file path, got {kind}"
        raise TypeError(msg)
    y = _positions(data, label)
    names = _variable_names(data, label)
    out = {key: _profile(data, key, name, y, label) for key, name in names.items()}
    _check_range(y, label)
    _check_values(out, names, y, label)
    _warn_unread(data, {"y", *names.values()}, csv, label)
    return xr.Dataset(
        {k: ("y", v, {"units": "1"}) for k, v in out.items()},
        coords={"y": ("y", y, dimensionless("position across the gap"))},
    )


def _positions(data: xr.Dataset, label: str) -> np.ndarray:
    """The data's y: present, 1-D, not empty, within MAX_DATA_ROWS."""
    if "y" not in data.variables:
        msg = f"{label}: no coordinate 'y' (has {sorted(map(str, data.variables))})"
        raise ValueError(msg)
    y = _values(data, "y", label)
    if y.ndim != 1 or y.size == 0:
        msg = f"{label}: y must be a non-empty 1D array, got shape {y.shape}"
        raise ValueError(msg)
    if y.size > MAX_DATA_ROWS:
        msg = (
            f"{label}: {y.size} points exceed the limit of {MAX_DATA_ROWS} "
            "(MAX_DATA_ROWS); bin or average the data first (a profile needs "
            "no more points than the model has cells)"
        )
        raise ValueError(msg)
    return y


def _variable_names(data: xr.Dataset, label: str) -> dict[str, str]:
    """{key: name in the data} of U, phi and their sigmas (one name each)."""
    names = {v: v for v in VARIABLES if v in data.variables}
    if not names:
        found = sorted(map(str, data.variables))
        msg = (
            f"{label}: has neither 'U' nor 'phi' (found {found}); at least one of "
            "them is needed (names are case-sensitive)"
        )
        raise ValueError(msg)
    for v in VARIABLES:
        given = [s for s in sigma_names(v) if s in data.variables]
        if len(given) > 1:
            msg = f"{label}: {' and '.join(given)} both give the sigma of {v}; keep one"
            raise ValueError(msg)
        if given and v not in names:
            msg = f"{label}: {given[0]} given without {v}"
            raise ValueError(msg)
        if given:
            names[f"{v}_sigma"] = given[0]
    return names


def _profile(data: xr.Dataset, key: str, name: str, y, label: str) -> np.ndarray:
    """Variable ``name`` (read as ``key``): one finite value per y, a sigma > 0
    (a scalar sigma stands for every point)."""
    v = _values(data, name, label)
    dims_ok = data[name].dims == data["y"].dims
    if v.ndim == 0 and key.endswith("_sigma"):
        v, dims_ok = np.full(y.shape, float(v)), True  # one sigma for all
    if v.shape != y.shape or not dims_ok:
        msg = (
            f"{label}: {name} has dimensions {dict(data[name].sizes)}, expected "
            f"one value per y ({dict(data['y'].sizes)}); profile data are 1-D "
            "along y (a relaxation trajectory or a sensitivity file is not data)"
        )
        raise ValueError(msg)
    bad = np.flatnonzero(~np.isfinite(v))
    if bad.size:
        i = int(bad[0])
        msg = (
            f"{label}: {name} is not finite at index {i} (value {v[i]}); "
            "all values must be finite numbers"
        )
        raise ValueError(msg)
    if key.endswith("_sigma") and np.any(v <= 0):
        i = int(np.argmin(v))
        msg = f"{label}: {name}={v[i]:g} at index {i}; sigma must be > 0"
        raise ValueError(msg)
    return v


def _check_values(out: dict, names: dict, y: np.ndarray, label: str) -> None:
    """The profiles' values as data: U not 0 everywhere, phi in [0, 1] (a
    warning naming the rows, as noise may cross an end), and every sigma at
    least :data:`MIN_RELATIVE_SIGMA` of the largest value of its variable.

    Raises:
        ValueError: U = 0 at every point, or a sigma below round-off.

    Warns:
        FitWarning: phi outside [0, 1].
    """
    if "U" in out and not np.any(out["U"]):
        # was "overflow in divide" and scipy's "Residuals are not finite"
        msg = (
            f"{label}: {names['U']} is 0 at every point: the flow has no velocity "
            "to fit (U > 0 inside the gap); drop the column to fit phi alone"
        )
        raise ValueError(msg)
    if "phi" in out:
        phi = out["phi"]
        bad = np.flatnonzero((phi < 0.0) | (phi > 1.0))
        if bad.size:
            i = int(bad[0])
            msg = (
                f"{label}: {names['phi']} is outside [0, 1] at {bad.size} of "
                f"{phi.size} points, first at index {i} (y={y[i]:g}, "
                f"{names['phi']}={phi[i]:g}): a volume fraction lies in [0, 1], "
                "so the model cannot follow these points"
            )
            warnings.warn(msg, FitWarning, stacklevel=caller_stacklevel())
    for v in VARIABLES:
        key = f"{v}_sigma"
        if key not in out:
            continue
        scale = float(np.max(np.abs(out[v])))
        small = np.flatnonzero(out[key] < MIN_RELATIVE_SIGMA * scale)
        if small.size:
            # one U_sigma of 1e-300 gave six numpy overflow warnings
            i = int(small[0])
            msg = (
                f"{label}: {names[key]}={out[key][i]:g} at index {i} (y={y[i]:g}) "
                f"is below {MIN_RELATIVE_SIGMA:g} times max |{v}| = {scale:g}: no "
                "measurement is that precise (weights beyond round-off); sigma "
                f"must be >= {MIN_RELATIVE_SIGMA * scale:g} here"
            )
            raise ValueError(msg)


def _check_range(y: np.ndarray, label: str) -> None:
    if np.any(np.abs(y) > 1):
        i = int(np.argmax(np.abs(y)))
        msg = (
            f"{label}: y={y[i]:g} (index {i}) is outside [-1, 1]; y must lie in [-1, 1]"
        )
        raise ValueError(msg)
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        msg = f"{label}: y is not finite at index {int(bad[0])}"
        raise ValueError(msg)


def _warn_unread(data: xr.Dataset, used: set, csv: bool, label: str) -> None:
    """Warn of CSV columns, or variables named like errors, that are not read."""
    skipped = [
        str(c)
        for c in data.data_vars
        if str(c) not in used and (csv or _LOOKS_LIKE_ERROR.search(str(c)))
    ]
    if skipped:
        msg = (
            f"{label}: {', '.join(skipped)} not read; only y, U, phi and their "
            f"sigmas ({', '.join(sigma_names('U'))}; likewise for phi) are"
        )
        warnings.warn(msg, FitWarning, stacklevel=caller_stacklevel())


def _values(data: xr.Dataset, name: str, label: str) -> np.ndarray:
    """A variable as floats; a cell that is not a number is named."""
    raw = np.asarray(data[name].values)
    try:
        return raw.astype(float)
    except (TypeError, ValueError):
        flat = raw.reshape(-1)
        for i, cell in enumerate(flat):
            try:
                float(cell)
            except (TypeError, ValueError):
                msg = (
                    f"{label}: {name} at index {i} is {cell!r}, not a number; "
                    "every value must be a number"
                )
                raise ValueError(msg) from None
        raise


def _read_file(path: Path) -> xr.Dataset:
    if path.is_dir():  # was "does not exist" for `granpde fit .`
        msg = (
            f"data file {str(path)!r} is a folder, not a file: give the .nc or "
            ".csv file of the profiles"
        )
        raise IsADirectoryError(msg)
    if not path.is_file():
        msg = f"data file {str(path)!r} does not exist"
        raise FileNotFoundError(msg)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return _read_csv(path)
    if suffix in (".nc", ".nc4", ".netcdf"):
        try:
            return xr.load_dataset(path)
        except Exception as err:
            # xarray's message runs over several lines with links: keep the first
            text = str(err).strip()
            first = text.splitlines()[0].split(". ")[0] if text else ""
            msg = (
                f"data file {str(path)!r} is not a readable NetCDF file "
                f"({type(err).__name__}: {first.rstrip('.')})"
            )
            raise ValueError(msg) from err
    msg = f"data file {str(path)!r}: expected a .nc or .csv file"
    raise ValueError(msg)


def _read_csv(path: Path) -> xr.Dataset:
    """A CSV file as a Dataset on y; duplicated column names are refused."""
    import pandas as pd

    try:
        frame = pd.read_csv(path, comment="#", skipinitialspace=True)
        header = pd.read_csv(path, comment="#", header=None, nrows=1, dtype=str)
    except Exception as err:
        msg = f"data file {str(path)!r} is not a readable CSV file: {err}"
        raise ValueError(msg) from err
    columns = [str(c).strip().lstrip("\ufeff") for c in header.iloc[0].tolist()]
    twice = sorted({c for c in columns if columns.count(c) > 1})
    if twice:
        msg = (
            f"data file {str(path)!r}: column(s) {twice} appear more than once in "
            f"the header {columns}; every column needs its own name"
        )
        raise ValueError(msg)
    frame.columns = columns
    if "y" not in frame.columns:
        msg = f"data file {str(path)!r}: no column 'y' (has {columns})"
        raise ValueError(msg)
    for name in columns:
        if not pd.api.types.is_numeric_dtype(frame[name]):
            # a cell pandas could not read as a number: say which one
            cells = frame[name].to_numpy(dtype=object)
            row = next((i for i, c in enumerate(cells) if not _is_number(c)), None)
            if row is not None:
                msg = (
                    f"data file {str(path)!r}: column {name!r}, data row {row + 1}: "
                    f"{cells[row]!r} is not a number"
                )
                raise ValueError(msg)
    return xr.Dataset(
        {c: ("y", frame[c].to_numpy(dtype=float)) for c in columns if c != "y"},
        coords={"y": ("y", frame["y"].to_numpy(dtype=float))},
    )


def _is_number(cell) -> bool:
    try:
        float(cell)
    except (TypeError, ValueError):
        return False
    return True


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
    """

    def __init__(self, data: xr.Dataset, free, start: Params, settings: RelaxSettings):
        self.free, self.start, self.settings = free, start, settings
        self.n = n = settings.n
        y = data["y"].values
        self.vars = [v for v in VARIABLES if v in data]
        grids = {"U": faces(n), "phi": cell_centres(n)}
        self.y = y
        self.W = {v: interpolation_matrix(y, grids[v]) for v in self.vars}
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
                    s = steady_sensitivities(
                        p, self.free, self.settings, initial=self.z
                    )
            except (NumericalError, FloatingPointError):
                raw = None
            else:
                model = np.concatenate([self.W[v] @ getattr(s, v) for v in self.vars])
                jac = np.concatenate(
                    [self.W[v] @ getattr(s, "d" + v).T for v in self.vars], axis=0
                )
                raw = (model - self.obs, jac, s)
                self.z = s.z
        if len(self._raw) >= 4:
            self._raw.pop(next(iter(self._raw)))
        self._raw[key] = raw
        return raw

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
        n: cells of the model grid.
        vars: the fitted variables (``"U"``, ``"phi"``).
        nfev: model evaluations of the whole fit.
        fitted: variable -> the best-fit model at the data's points.
        full_covariance: the covariance of the free parameters with the
            undetermined directions kept (what :meth:`combination` uses).
        null_space: the undetermined directions as unit vectors.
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
        }

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text (NaN written as null), as in ``fit.json``."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)

    def to_dataset(self) -> xr.Dataset:
        """Data, best fit at the data's y, residuals and the model profiles."""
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
        for v in self.vars:
            ds.attrs[f"{v}_weighting"] = self.weighting[v]
            ds.attrs[f"{v}_scale"] = self.scale[v]
        return ds

    def __str__(self) -> str:
        state = "converged" if self.success else "FAILED"
        if self.success and self.at_bound:
            state = "converged at a bound"
        lines = [
            f"fit of {', '.join(self.free)} ({state}: {self.message})",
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
def fit(
    data: xr.Dataset | str | Path,
    free: Sequence[str] | str,
    params: Params | None = None,
    *,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    settings: RelaxSettings | None = None,
    n: int | None = None,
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
        settings: the relaxation settings of the discrete model (default
            :class:`~granpde.settings.specs.RelaxSettings`): its ``n`` and
            ``mobility``; its steady states are found with ``method="ptc"``.
        n: cells of the discrete model (the fit is second-order accurate in
            1/n), overriding ``settings.n``; checked like
            :class:`~granpde.settings.specs.RelaxSettings` ``n``.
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
        mobility: relaxation mobility (does not change the steady state),
            overriding ``settings.mobility``; checked like
            :class:`~granpde.settings.specs.RelaxSettings` ``mobility``.
        max_nfev: model evaluations per start.
        tol: ``ftol`` and ``xtol`` of ``least_squares`` (``gtol`` is 1e-15), in
            (0, 1).

    Returns:
        :class:`FitResult`. Warns :class:`IdentifiabilityWarning` if the data
        cannot determine some parameters, :class:`FitWarning` for a fit at a
        bound, starts that disagree, or a chi-square too large or too small for
        the given sigmas.

    Raises:
        ValueError: bad data, names, bounds or options (a
            :class:`~granpde.settings.specs.SettingsError` for ``n`` and ``mobility``).
        TypeError: an option of the wrong type.
        NumericalError: the model has no steady state at the start.
    """
    start = Params.or_default(params)
    free = Params.parse_names(free, option="free")
    relax, starts, seed, rcond, tol, absolute, max_nfev = _check_options(
        settings, n, mobility, starts, seed, rcond, tol, absolute_sigma, max_nfev
    )
    ds = load_profile_data(data)
    rows = ds.sizes["y"]
    what = f"n={relax.n}, {rows} data rows, {len(free)} free"
    check_request("fit", what, n=relax.n, rows=rows, free=len(free))
    lo, hi, x0 = _bounds(free, start, bounds)
    problem = _Problem(ds, free, start, relax)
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
        fitted={v: problem.W[v] @ getattr(s, v) for v in problem.vars},
        full_covariance=info["pinv"],
        null_space=info["null_directions"],
    )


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
    from the fitted model by that mismatch, and the error bars measure it."""
    notes = []
    n = problem.n
    for v, w in weighting.items():
        if w != "estimated":
            continue
        top = float(np.max(np.abs(problem.obs[problem.blocks[v]])))
        noise = problem.scale[v] * float(np.max(problem.base_sigma[problem.blocks[v]]))
        # above round-off (data made by the model itself at the same n)
        if 1e-9 * top < noise < MISMATCH_CONSTANT * top / n**2:
            msg = (
                f"the estimated noise of {v} ({noise:.2g}, {noise / top:.1e} of "
                f"max |{v}|) is as small as the model's discretisation error at "
                f"n = {n} (second order, up to {MISMATCH_CONSTANT:g}/n^2 = "
                f"{MISMATCH_CONSTANT / n**2:.1e}): on data without noise (made by "
                "solve_steady, or by the model at another n) it is the mismatch "
                "of the discretisations, and the error bars measure that mismatch, "
                "not a measurement noise; a larger n shrinks it"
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
