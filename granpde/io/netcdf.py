"""Variables, attributes and NetCDF files: how results are stored.

Every file granpde writes goes through :func:`write_netcdf` and follows the CF
conventions 1.11 (see docs/netcdf.md): each variable has a ``long_name`` and,
if it is a number, ``units`` (the model is dimensionless, unit "1"; the
inclination ``alpha_deg`` is in "degree" and wall times in "s"); coordinates
carry no ``_FillValue``; the global attributes name the conventions, a title,
the history, the source and the paper, and hold the parameters and solver
settings. NetCDF attributes cannot be booleans, so flags such as ``converged``
are stored as 0/1 integers.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

from .._version import __version__
from ..core import model
from ..core.params import C_NORMAL, C_NORMAL_NAME, PARAM_INFO, Params
from .atomic import check_output_path, write_atomic
from .command import running_command

__all__ = [
    "CONVENTIONS",
    "FILE_ATTRS",
    "REFERENCES",
    "VARIABLES",
    "UNITS",
    "var_attrs",
    "param_attrs",
    "derived_fields",
    "last_frame",
    "dimensionless",
    "cf_name",
    "default_title",
    "write_netcdf",
    "netcdf_bytes",
    "PYTHON_HISTORY",
]

#: the value of the global attribute ``Conventions``
CONVENTIONS = "CF-1.11"
#: the value of the global attribute ``references``: the model's paper
REFERENCES = (
    "W.-T. Wu, N. Aubry, J. F. Antaki and M. Massoudi, "
    '"Normal stress effects in the gravity driven flow of granular materials"'
)

#: the global attributes :func:`write_netcdf` adds to a file (about the file,
#: not the data: strip them to compare a read-back Dataset with the original)
FILE_ATTRS = ("Conventions", "title", "history", "source", "references", "comment")

#: long names of every profile variable granpde writes (parameters: see
#: ``PARAM_INFO``; a case's per-case numbers and outcomes, in sweep files, carry
#: their own attributes from :data:`granpde.io.rows.ROW`)
VARIABLES: dict[str, str] = {
    "y": "position across the gap (bottom plate y = -1, top plate y = 1)",
    "y_face": "position of the cell faces across the gap (U grid of the relaxation)",
    "t": "time (physical for U, pseudo-time for phi)",
    "case": "case number in the scene or sweep",
    "U": "velocity along the plates",
    "phi": "volume fraction",
    "dU_dy": "shear rate dU/dy",
    "dphi_dy": "volume-fraction gradient dphi/dy",
    "viscosity": "apparent viscosity tau / (dU/dy) = 2 (phi + phi^2)(B31 + B32 Pi)",
    "tau": "shear stress T_xy",
    "Tyy": "normal stress T_yy",
    "N1": "first normal-stress difference T_xx - T_yy",
    "N2": "second normal-stress difference T_yy - T_zz",
    "h": "compaction step h(phi)",
    "residual": "relative residual of the two balances",
    "U_relax": "velocity along the plates at the cell faces, relaxation",
    "phi_relax": "volume fraction at the cell centres, relaxation",
    **PARAM_INFO,
    C_NORMAL_NAME: f"{C_NORMAL}: the combination 2 M1 + M2 of the y-balance",
}

#: units of the variables that are not dimensionless numbers (None: no units,
#: e.g. an index or a string); every other known variable has units "1"
UNITS: dict[str, str | None] = {
    "alpha_deg": "degree",
    "case": None,
}

_TITLES = {
    "sweep": "granpde parameter sweep",
    "batch": "granpde parameter sweep, one batch of cases",
    "trajectory": "granpde relaxation trajectory",
    "relaxed": "granpde relaxed (steady) states",
    "steady": "granpde steady profiles",
    "other": "granpde results",
}
_C_NORMAL_COMMENT = (
    f"{C_NORMAL_NAME} is 2 M1 + M2, written {C_NORMAL} in the paper (the only "
    "combination of M1 and M2 that enters the y-balance)"
)
_CF_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


def var_attrs(name: str) -> dict[str, str]:
    """CF attributes ``units`` (if any) and ``long_name`` of a granpde variable.

    Raises:
        KeyError: ``name`` is not in :data:`VARIABLES`.
    """
    if name not in VARIABLES:
        msg = f"variable name {name!r} unknown; known: {', '.join(VARIABLES)}"
        raise KeyError(msg)
    units = UNITS.get(name, "1")
    attrs = {"long_name": VARIABLES[name]}
    return attrs if units is None else {"units": units, **attrs}


def dimensionless(long_name: str) -> dict[str, str]:
    """CF attributes of a dimensionless quantity that is not in :data:`VARIABLES`."""
    return {"units": "1", "long_name": long_name}


def last_frame(ds: xr.Dataset, name: str) -> xr.DataArray:
    """Variable ``name`` at its last stored time (as is if it has no ``t``)."""
    da = ds[name]
    return da.isel(t=-1) if "t" in da.dims else da


def param_attrs(p: Params) -> dict[str, float]:
    """Every parameter by name, plus 2 M1 + M2 (the paper's "2M1+M2") as
    ``c_normal``, for convenience."""
    attrs: dict = dict(p.as_dict())
    attrs[C_NORMAL_NAME] = p.c_normal
    return attrs


def derived_fields(
    p: Params, dU_dy: np.ndarray, phi: np.ndarray
) -> dict[str, np.ndarray]:
    """Stresses and material functions at points where U' and phi are known."""
    w, c = np.asarray(dU_dy), p.c_normal
    return {
        "viscosity": model.viscosity(w, phi, p.B31, p.B32, p.k),
        "tau": model.tau(w, phi, p.B31, p.B32, p.k),
        "Tyy": model.Tyy(w, phi, p.Bp, p.Br, c, p.S, p.phi_c),
        "N1": model.N1(w, phi, p.M1),
        "N2": model.N2(w, phi, c),
        "h": model.h(phi, p.S, p.phi_c),
    }


def cf_name(name: str) -> str:
    """``name`` made a valid CF name: a letter, then letters, digits and ``_``
    (every other character becomes ``_``; ``"B31,B32"`` -> ``"B31_B32"``)."""
    name = str(name)
    if _CF_NAME.match(name):
        return name
    fixed = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return fixed if fixed[:1].isalpha() else f"v_{fixed}"


def _kind(ds: xr.Dataset) -> str:
    if any(str(v).endswith("_status") for v in ds.data_vars):
        return "batch" if "case" in ds.dims else "sweep"
    if "t" in ds.dims:
        return "trajectory"
    if "y_face" in ds.dims:
        return "relaxed"
    if "U" in ds.data_vars and "y" in ds.dims:
        return "steady"
    return "other"


def default_title(ds: xr.Dataset) -> str:
    """The title :func:`write_netcdf` gives a Dataset that has none: what kind
    of result it is (sweep, batch, trajectory, relaxed states, steady profiles)
    and the scene it belongs to."""
    title = _TITLES[_kind(ds)]
    if "case" in ds.dims and _kind(ds) in ("relaxed", "steady"):
        title += " along the cases"
    scene = ds.attrs.get("scene")
    return f"{title}, scene {scene}" if scene else title


def _is_default(text, defaults) -> bool:
    return not text or any(str(text).startswith(d) for d in defaults)


#: the history entry of a file written from Python with no ``history`` given
PYTHON_HISTORY = "(python)"


def _history_entry(history: str | None) -> str:
    if history is not None:
        return history
    command = running_command()
    return PYTHON_HISTORY if command is None else command


def _source(attrs: dict, version: str) -> str:
    if "solver" in attrs:
        return f"granpde {version}: {attrs['solver']}"
    solvers = [s for s in ("steady", "relax") if f"{s}_settings" in attrs]
    if solvers:
        return f"granpde {version}: parameter sweep ({' and '.join(solvers)})"
    return f"granpde {version}"


def _global_attrs(ds: xr.Dataset, title: str | None, history: str | None) -> dict:
    """``ds.attrs`` with the CF global attributes filled in (a copy)."""
    attrs = _netcdf_values(ds.attrs)
    attrs["Conventions"] = CONVENTIONS
    if title is not None:
        attrs["title"] = title
    elif _is_default(attrs.get("title"), _TITLES.values()):
        attrs["title"] = default_title(ds)  # missing, or inherited from a read file
    if _is_default(attrs.get("source"), ["granpde "]):
        attrs["source"] = _source(attrs, __version__)
    attrs.setdefault("references", REFERENCES)
    if C_NORMAL_NAME in attrs or C_NORMAL_NAME in ds.variables:
        attrs.setdefault("comment", _C_NORMAL_COMMENT)
    stamp = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    line = f"{stamp} granpde {__version__} {_history_entry(history)}"
    attrs["history"] = f"{attrs['history']}\n{line}" if attrs.get("history") else line
    return attrs


def _netcdf_values(attrs: dict) -> dict:
    """A copy of ``attrs`` with booleans as 0/1 (NetCDF has no boolean type)."""
    return {
        k: int(v) if isinstance(v, bool | np.bool_) else v for k, v in attrs.items()
    }


def _check_attr_names(where: str, attrs: dict) -> None:
    for key in attrs:
        if not _CF_NAME.match(str(key).removeprefix("_")):  # _X: NetCDF's own
            msg = (
                f"attribute {key!r} of {where}: not a valid CF name (a letter, "
                f"then letters, digits and '_'); see storage.cf_name"
            )
            raise ValueError(msg)


def _cf_layout(ds: xr.Dataset) -> xr.Dataset:
    """Valid names, and no string-valued coordinate variables (CF coordinate
    variables are numeric): such a coordinate becomes an auxiliary one named
    ``<dim>_label``."""
    for dim in list(ds.dims):
        if dim in ds.coords and ds[dim].dtype.kind in "OSU":
            label = cf_name(f"{dim}_label")
            ds = ds.drop_indexes(dim).rename_vars({dim: label})
            ds[label].attrs.setdefault("long_name", f"{dim}: the case's values")
    names = {n: cf_name(n) for n in [*ds.dims, *ds.variables] if cf_name(n) != n}
    clash = set(names.values()) & (set(ds.dims) | set(ds.variables))
    if clash:
        msg = f"cannot give {sorted(names)} valid CF names: {sorted(clash)} taken"
        raise ValueError(msg)
    return ds.rename(names) if names else ds


def _cf_dataset(ds: xr.Dataset, title: str | None, history: str | None) -> xr.Dataset:
    """A shallow copy of ``ds`` laid out and annotated as CF wants."""
    attrs = _global_attrs(ds, title, history)
    _check_attr_names("the Dataset", attrs)
    out = _cf_layout(ds.copy(deep=False))
    out.attrs = attrs
    for name, var in out.variables.items():
        new = _netcdf_values(var.attrs)
        _check_attr_names(f"variable {name!r}", new)
        if name in VARIABLES:
            new.setdefault("long_name", VARIABLES[name])
            units = UNITS.get(name, "1")
            if units is not None and var.dtype.kind in "iuf":
                new["units"] = units  # known names have their canonical units
        var.attrs = new
    return out


def _encoding(ds: xr.Dataset) -> dict:
    """Compression of float data; ``_FillValue`` only where there is missing
    data (NaN in a float data variable), never on a coordinate."""
    enc: dict = {}
    for name, var in ds.variables.items():
        e: dict = {}
        if var.dtype.kind == "O":
            e["dtype"] = str  # variable-length strings (NC_STRING)
        if var.dtype.kind == "f" and var.ndim > 0 and name in ds.data_vars:
            e.update(zlib=True, complevel=4)
        if name in ds.coords or var.dtype.kind != "f" or not np.isnan(var.values).any():
            e["_FillValue"] = None
        enc[name] = e
    return enc


def netcdf_bytes(
    ds: xr.Dataset, *, title: str | None = None, history: str | None = None
) -> memoryview:
    """The CF-1.11 NetCDF file of ``ds`` (see :func:`write_netcdf`), in memory.

    HDF5 writes into memory only, so it never meets a failing device: after a
    write error on a file (a full disk), HDF5 keeps the half-closed file open
    and h5py's clean-up of it segfaults the interpreter. Writing the finished
    bytes with plain file I/O costs the same time (docs/netcdf.md).

    Raises:
        ValueError: an attribute name is not a valid CF name.
    """
    cf = _cf_dataset(ds, title, history)
    with _local_lock():
        return cf.to_netcdf(engine="h5netcdf", encoding=_encoding(cf))


@contextlib.contextmanager
def _local_lock() -> Iterator[None]:
    """A context in which xarray locks its writes with a threading lock.

    With a ``distributed.Client`` alive (a sweep stores its batches as they
    arrive), xarray asks the scheduler for a lock named after the target,
    which fails for a file in memory; our data are numpy arrays, in this
    process, so dask's synchronous scheduler (hence a local lock) is right.

    The scheduler is given as the function (``dask.local.get_sync``, what
    the name ``"synchronous"`` stands for), so that dask does not import
    distributed to look for a client; xarray then looks for one with ``from
    dask.distributed import Client``, which imports distributed (0.25-0.33 s
    of CPU, a quarter of a ``granpde steady --out`` command's imports;
    measured 2026-12-22). A client exists only once distributed is
    imported: until then the context makes that one import fail (``None``
    in ``sys.modules``, Python's documented way), as without distributed,
    and removes the entry on exit.
    """
    try:
        import dask
        import dask.local
    except ImportError:  # pragma: no cover - dask comes with distributed
        yield
        return
    blocked = "distributed" not in sys.modules and _CLIENT_MODULE not in sys.modules
    if blocked:
        sys.modules[_CLIENT_MODULE] = None  # type: ignore[assignment]
    try:
        with dask.config.set(scheduler=dask.local.get_sync):
            yield
    finally:
        if blocked and sys.modules.get(_CLIENT_MODULE, 0) is None:
            del sys.modules[_CLIENT_MODULE]


#: the module xarray imports to look for a distributed client
_CLIENT_MODULE = "dask.distributed"


def write_netcdf(
    ds: xr.Dataset,
    path: str | os.PathLike,
    overwrite: bool = False,
    *,
    title: str | None = None,
    history: str | None = None,
) -> Path:
    """Write ``ds`` as a CF-1.11 NetCDF file, compressed, atomically.

    The file gets what CF asks for and ``ds`` may lack (``ds`` itself is not
    changed): ``Conventions``, ``title`` (``title``, else the Dataset's own,
    else :func:`default_title`), ``history`` (a line with the UTC time, the
    granpde version and ``history`` is appended), ``source``, ``references``,
    ``long_name`` and ``units`` of every known variable (:data:`VARIABLES`,
    :data:`UNITS`), no ``_FillValue`` on coordinates or where nothing is
    missing, valid names (:func:`cf_name`) and no string coordinate variables.

    The file is built in memory (:func:`netcdf_bytes`) and written by
    :func:`write_atomic`: the free space is checked first, and a temporary
    file in the same folder takes the name ``path`` only once complete, so a
    process killed while writing, or a full disk, leaves the previous version
    (or nothing) in place; without ``overwrite`` that last step fails if the
    name exists by then, so of several writers racing for one new file
    exactly one succeeds.

    Args:
        ds: the Dataset to write.
        path: the file.
        overwrite: replace an existing file.
        title: the file's ``title``.
        history: what made the file, for its ``history`` line, e.g. a
            script's command line. Default: the command line of the running
            ``granpde`` command (:func:`granpde.io.command.recording_command`), else
            ``"(python)"``; never the interpreter's ``sys.argv``.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false (checked
            first, and again by the last step).
        ValueError: an attribute name is not a valid CF name.
        DiskFullError: no room for the file (an ``OSError``, errno ENOSPC).
    """
    path = check_output_path(path, overwrite)  # before the work of building it
    data = netcdf_bytes(ds, title=title, history=history)
    # checked again by the last step itself: another writer may have made
    # the file while this one built it
    return write_atomic(path, data, overwrite=overwrite)
