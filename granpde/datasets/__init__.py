"""Data sets shipped with granpde: profiles of granular flows it did not compute.

``dem-*``: discrete-element (DEM) simulations of grains between two rough
inclined plates, the model's geometry, made with LAMMPS by the pipeline in
``validation/dem/`` (docs/dem.md). Each case is one CF-1.11 NetCDF file with
the coarse-grained profiles across the gap (volume fraction, velocity, the
stresses, normal stress differences, granular temperature; each with its
standard error) and the case's parameters, input, seed, LAMMPS version and run
time in its attributes.

    >>> import granpde.datasets as gd
    >>> names = gd.names()                     # ['dem-a24_N45_H16', ...]
    >>> ds = gd.load(names[0])                 # an xarray.Dataset
    >>> table = gd.summary()                   # a pandas DataFrame, one row a case
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..core.errors import DatasetError

__all__ = ["names", "load", "summary", "path"]

_FOLDER = "dem"


def _root() -> Path:
    return Path(str(resources.files(__name__).joinpath(_FOLDER)))


def names() -> list[str]:
    """The names of the shipped data sets, sorted (``dem-<case>``)."""
    return sorted(p.stem for p in _root().glob("dem-*.nc"))


def path(name: str) -> Path:
    """The file of data set ``name`` (with or without the ``dem-`` prefix).

    Raises:
        DatasetError: no data set of that name; the message lists the known ones.
    """
    if not isinstance(name, str):
        msg = f"data set name must be a string, got {type(name).__name__}"
        raise TypeError(msg)
    stem = name if name.startswith("dem-") else f"dem-{name}"
    p = _root() / f"{stem}.nc"
    if not p.is_file():
        msg = f"no data set {name!r}; shipped: {', '.join(names()) or '(none)'}"
        raise DatasetError(msg)
    return p


def load(name: str):
    """Data set ``name`` as an :class:`xarray.Dataset`, loaded into memory.

    Its ``y`` runs from -1 (bottom plate) to 1 (top plate); ``U``, ``phi`` and
    their ``*_sigma`` are what :func:`granpde.fit` reads; the attributes hold
    the case parameters (``alpha_deg``, ``N``, ``G``, ``gap_H``) and the run's
    record.
    """
    import xarray as xr

    with xr.open_dataset(path(name)) as ds:
        return ds.load()


def summary():
    """The summary table of the DEM cases (pandas DataFrame, one row a case)."""
    import pandas as pd

    return pd.read_csv(_root() / "summary.csv")
