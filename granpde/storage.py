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

import errno
import os
import re
import shlex
import shutil
import sys
import tempfile
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

from . import model
from .params import C_NORMAL, C_NORMAL_NAME, PARAM_INFO, Params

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
    "write_atomic",
    "check_output_path",
    "check_free_space",
    "free_space",
    "DiskFullError",
    "FolderLock",
    "FolderBusyError",
    "OutputSet",
    "remove_dead_temporaries",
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

#: long names of every variable granpde writes (parameters: see ``PARAM_INFO``)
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
    "steady_status": "outcome of the steady solver: converged or the failure's class",
    "relax_status": "outcome of the relaxation: converged or the failure's class",
    "steady_reason": "why the steady solver failed (empty if it did not)",
    "relax_reason": "why the relaxation failed (empty if it did not)",
    "steady_wall_time": "wall time of the steady solver",
    "relax_wall_time": "wall time of the relaxation",
    "steady_nodes": "mesh nodes of the steady solution",
    "steady_continuation_steps": "continuation solves of the steady solver",
    "steady_residual": "largest rms collocation residual of solve_bvp (max_residual)",
    "relax_residual": "relative residual of the two balances at the end (final)",
    "relax_steps": "accepted steps of the relaxation",
    "relax_rejected_steps": "rejected steps of the relaxation",
    "diff_max_rel_U": "max |U_relax - U_steady| / max |U_steady|",
    "diff_max_phi": "max |phi_relax - phi_steady|",
    "diff_rms_phi": "rms of phi_relax - phi_steady",
    "peak_U": "peak velocity",
    "y_peak_U": "position of the peak velocity",
    "relax_peak_U": "peak velocity of the relaxation (a face value)",
    "relax_y_peak_U": "position of the relaxation's peak velocity",
    "phi_bottom": "volume fraction at the bottom plate (first point)",
    "phi_top": "volume fraction at the top plate (last point)",
    "phi_max": "largest volume fraction",
    "sediment_thickness": "thickness of the packed layer (phi > phi_c - 0.05)",
    "phi_rms": "rms of phi - N",
    **PARAM_INFO,
    C_NORMAL_NAME: f"{C_NORMAL}: the combination 2 M1 + M2 of the y-balance",
}

#: units of the variables that are not dimensionless numbers (None: no units,
#: e.g. an index or a string); every other known variable has units "1"
UNITS: dict[str, str | None] = {
    "alpha_deg": "degree",
    "steady_wall_time": "s",
    "relax_wall_time": "s",
    "steady_nodes": None,
    "steady_continuation_steps": None,
    "relax_steps": None,
    "relax_rejected_steps": None,
    "case": None,
    "steady_status": None,
    "relax_status": None,
    "steady_reason": None,
    "relax_reason": None,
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


def _command() -> str:
    argv = sys.argv or [""]
    prog = Path(argv[0])
    name = prog.parent.name if prog.name == "__main__.py" else prog.name  # -m
    if name == "granpde":
        return shlex.join(argv[1:])  # the command line
    return f"(python: {shlex.join([name, *argv[1:]])})"


def _source(attrs: dict, version: str) -> str:
    if "solver" in attrs:
        return f"granpde {version}: {attrs['solver']}"
    solvers = [s for s in ("steady", "relax") if f"{s}_settings" in attrs]
    if solvers:
        return f"granpde {version}: parameter sweep ({' and '.join(solvers)})"
    return f"granpde {version}"


def _global_attrs(ds: xr.Dataset, title: str | None) -> dict:
    """``ds.attrs`` with the CF global attributes filled in (a copy)."""
    from . import __version__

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
    line = f"{stamp} granpde {__version__} {_command()}"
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


def _cf_dataset(ds: xr.Dataset, title: str | None) -> xr.Dataset:
    """A shallow copy of ``ds`` laid out and annotated as CF wants."""
    attrs = _global_attrs(ds, title)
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


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's live process
    return True


class DiskFullError(OSError):
    """No room on the device for an output (``errno`` ENOSPC).

    ``filename`` is the output, ``strerror`` says how much room it needs (when
    known) and how much is free, so the command line's one line names both.

    Args:
        path: the output that did not fit.
        need: its size in bytes (None: not known).
        free: free bytes in its folder (default: measured now).
        more_than: ``need`` is a lower bound (a file whose size is known only
            once written, such as a figure, did not fit in ``need`` bytes).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        need: int | None,
        free: int | None = None,
        more_than: bool = False,
    ):
        if free is None:
            free = free_space(Path(path).parent)
        room = "?" if free is None else _size(free)
        if need is None:
            text = f"no space left on device ({room} free)"
        elif more_than:
            text = f"no space left on device: it needs more than the {_size(need)} left"
        else:
            text = f"no space left on device: it needs {_size(need)}, {room} free"
        super().__init__(errno.ENOSPC, text, str(path))
        self.need, self.free, self.more_than = need, free, more_than

    def __reduce__(self):  # OSError pickles its args, not these
        return (type(self), (self.filename, self.need, self.free, self.more_than))


def _size(nbytes: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6)):
        if nbytes >= scale:
            return f"{nbytes / scale:.1f} {unit}"
    return f"{nbytes / 1e3:.1f} kB"


def free_space(folder: str | os.PathLike) -> int | None:
    """Bytes free for this user in ``folder`` (None if it cannot be measured)."""
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def check_free_space(path: str | os.PathLike, need: int) -> None:
    """Refuse, before writing, an output of ``need`` bytes that cannot fit.

    The device must hold the file rounded up to whole blocks, plus one block
    (the file's metadata, and the temporary living beside an old version).

    Raises:
        DiskFullError: less room in the folder of ``path`` than that.
    """
    folder = Path(path).parent
    try:
        st = os.statvfs(folder)
    except OSError:
        return  # cannot measure: the write itself is guarded
    block = st.f_frsize or 4096
    free = st.f_bavail * block
    if (-(-need // block) + 1) * block > free:
        raise DiskFullError(path, need, free)


def _temporary_pid(name: str) -> int | None:
    """The pid in a temporary's name ``.<name>.<pid>.<random>.tmp``, else None."""
    if not (name.startswith(".") and name.endswith(".tmp")):
        return None
    parts = name[: -len(".tmp")].rsplit(".", 2)
    if len(parts) == 3 and parts[1].isdigit():
        return int(parts[1])
    return None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Delete the temporary files a killed writer left beside ``path``.

    Temporaries are named ``.<name>.<pid>.<random>.tmp``; those of a process
    that no longer runs are left-overs of a kill during a flush.
    """
    import glob

    removed = []
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid = _temporary_pid(tmp.name)
        if pid is not None and tmp.name[1:].startswith(f"{path.name}.{pid}."):
            if not pid_alive(pid):
                _remove(tmp)
                removed.append(tmp)
    return removed


def remove_dead_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete every temporary (file or staging folder) in ``folder`` whose
    writer no longer runs: ``.<name>.<pid>.<random>.tmp`` of a dead pid.

    A sweep's batches get new names when it resumes, so the temporary of a
    batch being written when the sweep was killed has no later write of the
    same name to clean it up (:func:`remove_stale_temporaries`); this does.
    """
    removed = []
    for tmp in Path(folder).glob(".*.tmp"):
        pid = _temporary_pid(tmp.name)
        if pid is not None and not pid_alive(pid):
            _remove(tmp)
            removed.append(tmp)
    return removed


def _temporary(path: Path, *, folder: bool = False) -> Path:
    """A new temporary beside ``path``, named ``.<name>.<pid>.<random>.tmp``."""
    prefix = f".{path.name}.{os.getpid()}."
    if folder:
        return Path(tempfile.mkdtemp(prefix=prefix, suffix=".tmp", dir=path.parent))
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; results are shared files
    return Path(tmp)


def _write_file(path: Path, data) -> None:
    """``data`` (bytes) into ``path``; a full device raises :class:`DiskFullError`."""
    try:
        with open(path, "wb") as fh:
            fh.write(data)
    except OSError as err:
        if err.errno in (errno.ENOSPC, errno.EDQUOT):
            raise DiskFullError(path, len(data)) from err
        raise


def write_atomic(path: str | os.PathLike, data, overwrite: bool = False) -> Path:
    """Write the bytes ``data`` to ``path`` through a temporary in its folder.

    The free space is checked first; the temporary replaces ``path`` only once
    complete, so a full disk or a kill leaves the previous version (or
    nothing) and no temporary.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false.
        DiskFullError: the device has no room for ``data``.
    """
    path = check_output_path(path, overwrite)
    remove_stale_temporaries(path)
    check_free_space(path, len(data))
    tmp = _temporary(path)
    try:
        try:
            _write_file(tmp, data)
        except DiskFullError as err:
            raise DiskFullError(path, err.need) from err  # name the output
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def netcdf_bytes(ds: xr.Dataset, *, title: str | None = None) -> memoryview:
    """The CF-1.11 NetCDF file of ``ds`` (see :func:`write_netcdf`), in memory.

    HDF5 writes into memory only, so it never meets a failing device: after a
    write error on a file (a full disk), HDF5 keeps the half-closed file open
    and h5py's clean-up of it segfaults the interpreter. Writing the finished
    bytes with plain file I/O costs the same time (docs/netcdf.md).

    Raises:
        ValueError: an attribute name is not a valid CF name.
    """
    cf = _cf_dataset(ds, title)
    with _local_lock():
        return cf.to_netcdf(engine="h5netcdf", encoding=_encoding(cf))


def _local_lock():
    """A context in which xarray locks its writes with a threading lock.

    With a ``distributed.Client`` alive (a sweep stores its batches as they
    arrive), xarray asks the scheduler for a lock named after the target,
    which fails for a file in memory; our data are numpy arrays, in this
    process, so dask's synchronous scheduler (hence a local lock) is right.
    """
    try:
        import dask
    except ImportError:  # pragma: no cover - dask comes with distributed
        import contextlib

        return contextlib.nullcontext()
    return dask.config.set(scheduler="synchronous")


def write_netcdf(
    ds: xr.Dataset,
    path: str | os.PathLike,
    overwrite: bool = False,
    *,
    title: str | None = None,
) -> Path:
    """Write ``ds`` as a CF-1.11 NetCDF file, compressed, atomically.

    The file gets what CF asks for and ``ds`` may lack (``ds`` itself is not
    changed): ``Conventions``, ``title`` (``title``, else the Dataset's own,
    else :func:`default_title`), ``history`` (a line with the UTC time, the
    granpde version and the command is appended), ``source``, ``references``,
    ``long_name`` and ``units`` of every known variable (:data:`VARIABLES`,
    :data:`UNITS`), no ``_FillValue`` on coordinates or where nothing is
    missing, valid names (:func:`cf_name`) and no string coordinate variables.

    The file is built in memory (:func:`netcdf_bytes`) and written by
    :func:`write_atomic`: the free space is checked first, and a temporary
    file in the same folder replaces ``path`` only once complete, so a
    process killed while writing, or a full disk, leaves the previous version
    (or nothing) in place.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false.
        ValueError: an attribute name is not a valid CF name.
        DiskFullError: no room for the file (an ``OSError``, errno ENOSPC).
    """
    path = check_output_path(path, overwrite)  # before the work of building it
    return write_atomic(path, netcdf_bytes(ds, title=title), overwrite=True)


class FolderBusyError(ValueError):
    """Another running granpde process writes into the output folder."""


class FolderLock:
    """An exclusive claim on an output folder: ``folder/.lock`` holds the
    owner's pid. A lock whose process is gone (a killed run) is taken over.

    Args:
        folder: the output folder (it must exist).
        owner: what takes it, for the message (``"sweep"``, ``"fit"``).

    Raises:
        FolderBusyError: (on entering) another running process holds the
            folder (:attr:`error`, which subclasses may change).
        DiskFullError: no room for the lock file.
    """

    error: type[Exception] = FolderBusyError

    def __init__(self, folder: str | os.PathLike, owner: str = "granpde"):
        self.path, self.owner = Path(folder) / ".lock", owner

    def __enter__(self):
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and pid_alive(pid):
                    msg = (
                        f"out={str(self.path.parent)!r} is busy: {self.owner} "
                        f"process {pid} is writing into it; wait for it or use "
                        "another out"
                    )
                    raise self.error(msg) from None
                self.path.unlink(missing_ok=True)  # left by a killed run
                continue
            try:
                with os.fdopen(fd, "w") as fh:
                    fh.write(str(os.getpid()))
            except OSError as err:
                self.path.unlink(missing_ok=True)  # an empty lock locks nothing
                if err.errno in (errno.ENOSPC, errno.EDQUOT):
                    raise DiskFullError(self.path, len(str(os.getpid()))) from err
                raise
            return self
        msg = f"out={str(self.path.parent)!r}: cannot take the lock {self.path}"
        raise self.error(msg)

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


class OutputSet:
    """The outputs of one command in one folder, written all together or not
    at all (``granpde fit``: ``fit.json``, ``fit.nc``, ``fit.png``).

    Entering, before any work: the folder is created, locked
    (:class:`FolderLock`), cleared of dead writers' temporaries, each output
    is refused if it exists (without ``overwrite``), and a staging folder
    ``.<owner>.<pid>.<random>.tmp`` is made in it (which proves the folder
    writable). Outputs are written into the staging folder
    (:meth:`write_bytes` checks the free space first; :meth:`write_with`
    lets a writer such as a plotting function write there) and
    :meth:`commit` renames them all into place. Leaving without a commit (an
    error, Ctrl-C) removes the staging folder, the lock, and the folder if
    this created it, so nothing of a failed run is left.

    Args:
        folder: the output folder.
        names: the file names of the outputs.
        overwrite: replace existing outputs.
        owner: what writes the set (for the lock's message and the staging
            folder's name).

    Raises:
        ValueError: ``folder`` is a file, or a name is not one of ``names``.
        FileExistsError: an output exists and ``overwrite`` is false.
        FolderBusyError: another running process writes into ``folder``.
        PermissionError: ``folder`` cannot be created or written.
        DiskFullError: no room for an output (or for the lock).
    """

    def __init__(
        self,
        folder: str | os.PathLike,
        names: list[str],
        overwrite: bool = False,
        *,
        owner: str = "granpde",
    ):
        self.folder, self.names = Path(folder), list(names)
        self.overwrite, self.owner = overwrite, owner
        self.staging: Path | None = None
        self._lock = FolderLock(self.folder, owner)
        self._created = False

    @property
    def paths(self) -> list[Path]:
        """Where the outputs end up."""
        return [self.folder / name for name in self.names]

    def __enter__(self) -> OutputSet:
        if self.folder.exists() and not self.folder.is_dir():
            msg = f"--out {str(self.folder)!r} is a file, expected a folder"
            raise ValueError(msg)
        self._created = not self.folder.exists()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            msg = f"--out {str(self.folder)!r} cannot be created: {err.strerror or err}"
            raise PermissionError(msg) from err
        self._lock.__enter__()
        try:
            remove_dead_temporaries(self.folder)
            for path in self.paths:
                check_output_path(path, self.overwrite)
            try:
                self.staging = _temporary(self.folder / self.owner, folder=True)
            except OSError as err:
                msg = f"--out {str(self.folder)!r} is not writable: {err.strerror}"
                raise PermissionError(msg) from err
        except BaseException:
            self._release()
            raise
        return self

    def _staged(self, name: str) -> Path:
        if name not in self.names:
            msg = f"{name!r} is not one of the outputs {self.names}"
            raise ValueError(msg)
        if self.staging is None:
            msg = "OutputSet: use it in a with statement"
            raise ValueError(msg)
        return self.staging / name

    def write_bytes(self, name: str, data) -> None:
        """Stage output ``name`` with the bytes ``data`` (space checked first).

        Raises:
            DiskFullError: no room for ``data``; names the output.
        """
        staged = self._staged(name)
        try:
            check_free_space(staged, len(data))
            _write_file(staged, data)
        except DiskFullError as err:
            raise DiskFullError(self.folder / name, err.need, err.free) from err

    def write_with(self, name: str, writer) -> None:
        """Stage output ``name`` by calling ``writer(path)`` (e.g. a plotting
        function), whose size is not known before.

        Raises:
            DiskFullError: the device filled up while ``writer`` wrote.
        """
        staged = self._staged(name)
        room = free_space(self.folder)
        try:
            writer(staged)
        except OSError as err:
            if err.errno in (errno.ENOSPC, errno.EDQUOT):
                staged.unlink(missing_ok=True)
                path = self.folder / name
                raise DiskFullError(path, room, more_than=room is not None) from err
            raise

    def commit(self) -> list[Path]:
        """Move every staged output into place (renames: no space needed).

        Raises:
            ValueError: an output was not staged.
        """
        missing = [n for n in self.names if not self._staged(n).exists()]
        if missing:
            msg = f"outputs {missing} were not written"
            raise ValueError(msg)
        for name in self.names:
            os.replace(self._staged(name), self.folder / name)
        self._created = False  # the folder now holds results
        return self.paths

    def __exit__(self, *exc) -> None:
        self._release()

    def _release(self) -> None:
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        self._lock.__exit__()
        if self._created:
            try:
                self.folder.rmdir()  # only if empty: nothing of this run stays
            except OSError:
                pass
