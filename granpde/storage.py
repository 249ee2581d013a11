"""Variables, attributes and NetCDF files: how results are stored.

Every Dataset granpde writes follows CF conventions: each variable has ``units``
(all quantities are dimensionless, unit "1") and ``long_name``; the parameters
and solver settings are in the global attributes. NetCDF attributes cannot be
booleans, so flags such as ``converged`` are stored as 0/1 integers.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from . import model
from .params import Params

__all__ = [
    "VARIABLES",
    "var_attrs",
    "param_attrs",
    "derived_fields",
    "write_netcdf",
    "check_output_path",
]

#: long names of every variable granpde writes
VARIABLES: dict[str, str] = {
    "y": "position across the gap (bottom plate y = -1, top plate y = 1)",
    "y_face": "position of the cell faces across the gap (U grid of the relaxation)",
    "t": "time (physical for U, pseudo-time for phi)",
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
}


def var_attrs(name: str) -> dict[str, str]:
    """CF attributes of a granpde variable (all quantities are dimensionless)."""
    return {"units": "1", "long_name": VARIABLES[name]}


def param_attrs(p: Params) -> dict[str, float]:
    """Every parameter by name, plus 2 M1 + M2 for convenience."""
    attrs: dict = dict(p.as_dict())
    attrs["2M1+M2"] = p.c_normal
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


def check_output_path(
    path: str | os.PathLike, overwrite: bool = False, *, probe: bool = False
) -> Path:
    """Refuse to clobber an existing result; make sure the folder exists.

    Args:
        path: the output file.
        overwrite: replace an existing file.
        probe: also check, before any work, that the folder is writable.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false.
        IsADirectoryError: ``path`` is a folder.
        PermissionError: the folder cannot be created or written (``probe``).
    """
    path = Path(path)
    if path.exists() and path.is_dir():
        msg = f"output path {str(path)!r} is a directory, expected a file name"
        raise IsADirectoryError(msg)
    if path.exists() and not overwrite:
        msg = f"output file {str(path)!r} exists; pass overwrite=True (--overwrite)"
        raise FileExistsError(msg)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if probe:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
            os.close(fd)
            os.unlink(tmp)
    except OSError as err:
        msg = f"output path {str(path)!r} is not writable: {err.strerror or err}"
        raise PermissionError(msg) from err
    return path


def _encoding(ds: xr.Dataset) -> dict:
    return {
        name: {"zlib": True, "complevel": 4}
        for name, var in ds.data_vars.items()
        if var.ndim > 0 and var.dtype.kind == "f"
    }


def write_netcdf(
    ds: xr.Dataset, path: str | os.PathLike, overwrite: bool = False
) -> Path:
    """Write ``ds`` compressed, atomically: a reader never sees a half file.

    The data go to a temporary file in the same folder that replaces ``path``
    only once complete, so a process killed while writing leaves the previous
    version (or nothing) in place.
    """
    path = check_output_path(path, overwrite)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; results are shared files
    try:
        ds.to_netcdf(tmp, engine="h5netcdf", encoding=_encoding(ds))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
