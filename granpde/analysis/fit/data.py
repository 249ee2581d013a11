"""The data a fit reads: measured steady profiles from a Dataset, NetCDF or
CSV file (:func:`load_profile_data`), with their sigma columns
(:data:`SIGMA_NAMES`), checked before any work.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

from ...core.errors import FitWarning
from ...core.params import (
    caller_stacklevel,
    outside_unit_interval,
    warn_outside_unit_interval,
)
from ...io.netcdf import dimensionless

__all__ = [
    "VARIABLES",
    "SIGMA_NAMES",
    "MAX_DATA_ROWS",
    "MIN_RELATIVE_SIGMA",
    "sigma_names",
    "load_profile_data",
]

VARIABLES = ("U", "phi")

#: column names read as the standard deviation of variable v, in this order
SIGMA_NAMES = ("{v}_sigma", "{v}_err", "{v}_std", "sigma_{v}")

#: most data rows (points across the gap) a fit reads: a profile needs no more
#: points than the model has cells; bin raw (per-particle) data first
MAX_DATA_ROWS = 1_000_000


#: the smallest sigma, relative to the largest |value| of its variable: data
#: given to 16 digits carry errors of 1e-16 of their size, and a sigma far
#: below that makes weights beyond what double precision resolves
MIN_RELATIVE_SIGMA = 1e-12


# names that suggest an uncertainty column the reader would otherwise skip
_LOOKS_LIKE_ERROR = re.compile(r"sigma|err|std|unc|dev", re.IGNORECASE)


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
        bad = np.flatnonzero(outside_unit_interval(phi))
        if bad.size:
            i = int(bad[0])
            warn_outside_unit_interval(
                f"{label}: {names['phi']} is outside",
                bad,
                phi.size,
                f", first at index {i} (y={y[i]:g}, {names['phi']}={phi[i]:g})",
                "a volume fraction lies in [0, 1], so the model cannot follow "
                "these points",
                FitWarning,
            )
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
