"""Parameter studies on Dask: ``granpde.sweep`` and ``granpde sweep``.

A sweep covers the Cartesian product of its ``grid`` (zipped tuples form one
dimension), runs :func:`granpde.studies.case.run_case` on every point, and returns one
Dataset with a dimension per swept parameter. Execution is an
:class:`~granpde.studies.executor.Executor`: a ``LocalCluster`` by default, any Dask
scheduler, or ``"synchronous"`` in this process.

Nothing is lost: every finished batch is written to ``out/batches/`` as it
arrives, with the parameters of each of its cases; ``resume=True`` computes only
the cases missing there, after checking that the stored cases are the cases of
this grid; a case that fails is recorded with its outcome and the sweep goes on.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import shutil
import time
import uuid
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from ..core.deprecation import renamed_keyword
from ..core.errors import SweepError
from ..core.params import PARAM_INFO, ParameterWarning, Params, PhysicalRangeWarning
from ..io.atomic import remove_dead_temporaries, write_atomic
from ..io.lock import FolderLock
from ..io.netcdf import param_attrs, var_attrs, write_netcdf
from ..io.rows import NUMBERS, TEXTS, row_attrs
from ..relaxation import grid as staggered
from ..settings.relax import RelaxSettings
from ..settings.steady import SteadySettings
from ..steady.solve import SteadyInterpolant
from .case import run_case
from .executor import Executor, ExecutorError

__all__ = ["sweep", "expand_grid", "run_batch"]


#: the file of a sweep's folder that says which sweep it holds (grid, settings)
STAMP = "sweep-settings.json"


def expand_grid(
    grid: Mapping, base: Params
) -> tuple[list[tuple[str, tuple[str, ...], list[tuple[float, ...]]]], list[Params]]:
    """Dimensions of the grid and the parameters of every case (C order).

    ``grid`` maps a parameter name to a list of values, or a tuple of names to a
    list of tuples (zipped: one dimension named ``"B31,B32"``).

    Returns:
        dims: (dimension name, parameter names, list of value tuples) per dimension;
        cases: the Params of every point of the product, last dimension fastest.
    """
    if not isinstance(grid, Mapping) or not grid:
        msg = "grid must be a non-empty mapping of parameter -> list of values"
        raise SweepError(msg)
    dims = []
    seen = set()
    for key, values in grid.items():
        names = (key,) if isinstance(key, str) else tuple(key)
        for name in names:
            if name not in PARAM_INFO:
                msg = (
                    f"grid: unknown parameter {name!r}; known: {', '.join(PARAM_INFO)}"
                )
                raise SweepError(msg)
            if name in seen:
                msg = f"grid: parameter {name!r} appears twice"
                raise SweepError(msg)
            seen.add(name)
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
            msg = f"grid[{key!r}] must be a list of values, got {values!r}"
            raise SweepError(msg)
        if len(values) == 0:
            msg = f"grid[{key!r}] is empty"
            raise SweepError(msg)
        rows = []
        for v in values:
            t = (v,) if len(names) == 1 else tuple(v)
            if len(t) != len(names):
                msg = f"grid[{key!r}]: value {v!r} does not match {len(names)} names"
                raise SweepError(msg)
            row = tuple(float(x) for x in t)
            if row in rows:
                msg = f"grid[{key!r}] lists {v!r} twice; grid values must differ"
                raise SweepError(msg)
            rows.append(row)
        dims.append((",".join(names), names, rows))
    cases = []
    with warnings.catch_warnings():
        # out-of-range cases are warned about once per case by run_case's caller
        warnings.simplefilter("ignore", ParameterWarning)
        for point in itertools.product(*(d[2] for d in dims)):
            changes = {}
            for (_, names, _), values in zip(dims, point, strict=True):
                changes.update(zip(names, values, strict=True))
            try:
                cases.append(base.replace(**changes))
            except (ValueError, TypeError) as err:
                msg = f"grid point {changes}: {err}"
                raise SweepError(msg) from err
    return dims, cases


def _profiles(case, points: int) -> dict[str, np.ndarray]:
    """Profile arrays of a case: the steady solution on the relaxation's grid
    (U at the faces, phi at the cells) when both ran, else on ``points``
    uniform points; the relaxation's final state."""
    out = {}
    if case.relaxed is not None:
        last = case.relaxed.isel(t=-1)
        out["U_relax"], out["phi_relax"] = last["U"].values, last["phi"].values
    if case.steady is not None:
        spline = SteadyInterpolant(case.steady)
        if "U_relax" in out:
            n = out["phi_relax"].size
            y_U, y_phi = staggered.faces(n), staggered.cell_centres(n)
        else:
            y_U = y_phi = np.linspace(-1.0, 1.0, points)
        out["U"], out["phi"] = spline.U(y_U), spline.phi(y_phi)
    return out


def run_batch(
    batch: list[tuple[int, dict]],
    steady: SteadySettings | None,
    relax: RelaxSettings | None,
    points: int,
) -> list[dict]:
    """Compute a batch of cases (runs on a worker). Never raises for a case."""
    rows = []
    for case_id, values in batch:
        with warnings.catch_warnings():
            # the caller was warned about out-of-range parameters already
            warnings.simplefilter("ignore", ParameterWarning)
            p = Params(**values)
        with warnings.catch_warnings():
            # recorded as the outcome "phi leaves [0, 1]"
            warnings.simplefilter("ignore", PhysicalRangeWarning)
            case = run_case(p, steady, relax, points=points, progress=False)
        row = {"case": case_id, "params": values, **case.row}
        row.update(_profiles(case, points))
        rows.append(row)
    return rows


def _warm_up(steady, relax, points) -> bool:
    """Compile (or load) the kernels once per worker process."""
    run_batch([(-1, Params().as_dict())], steady=steady, relax=relax, points=points)
    return True


def _batch_to_dataset(rows: list[dict]) -> xr.Dataset:
    """One batch as a Dataset along ``case``, with every case's parameters."""
    data: dict = {}
    relaxed = any("U_relax" in r for r in rows)
    for name, dim in (
        ("U", "y_face" if relaxed else "y"),
        ("phi", "y"),
        ("U_relax", "y_face"),
        ("phi_relax", "y"),
    ):
        if any(name in r for r in rows):
            data[name] = (("case", dim), np.array([r[name] for r in rows]))
    for name in TEXTS:
        if any(name in r for r in rows):
            data[name] = (
                "case",
                np.array([r.get(name, "") for r in rows], dtype=object),
                row_attrs(name),
            )
    for name in NUMBERS:
        if any(name in r for r in rows):
            values = [r.get(name, np.nan) for r in rows]
            data[name] = ("case", np.array(values, dtype=float), row_attrs(name))
    for name in Params.names():
        values = np.array([r["params"][name] for r in rows])
        attrs = var_attrs(name)
        attrs["long_name"] = (
            f"{name} of each case (checked on resume): " + (attrs["long_name"])
        )
        data[f"case_{name}"] = ("case", values, attrs)
    return xr.Dataset(data, coords={"case": [r["case"] for r in rows]})


def _stored(batch_dir: Path, cases: list[Params]) -> tuple[set[int], list[xr.Dataset]]:
    """Cases already finished in ``batch_dir``, checked against ``cases``.

    Raises:
        SweepError: a stored case is not the case of this grid at its index, or
            a case is stored twice (e.g. by two sweeps into one folder).
    """
    done: set[int] = set()
    parts = []
    for path in sorted(batch_dir.glob("batch-*.nc")):
        try:
            ds = xr.load_dataset(path)
        except (OSError, ValueError):
            continue  # a half-written file cannot exist (atomic writes); skip junk
        for k, case_id in enumerate(int(c) for c in ds["case"].values):
            stored = {n: float(ds[f"case_{n}"].values[k]) for n in Params.names()}
            if case_id >= len(cases) or stored != cases[case_id].as_dict():
                msg = (
                    f"resume: {path} holds case {case_id} with parameters that "
                    "are not this sweep's case at that index; use a new out folder"
                )
                raise SweepError(msg)
            if case_id in done:
                msg = f"resume: case {case_id} is stored twice ({path}); use a new out"
                raise SweepError(msg)
            done.add(case_id)
        parts.append(ds)
    return done, parts


class _FolderLock(FolderLock):
    """An exclusive claim on a sweep folder (:class:`granpde.io.lock.FolderLock`).

    Raises:
        SweepError: another running sweep holds the folder.
    """

    error = SweepError

    def __init__(self, out: Path):
        super().__init__(out, "sweep")


def _prepare_out(out: Path, key: str, resume: bool, cases) -> tuple[set, list]:
    batch_dir = out / "batches"
    stamp = out / STAMP
    batch_dir.mkdir(parents=True, exist_ok=True)
    # a batch being written when the sweep was killed left its temporary, and
    # no later write has its (random) name: remove those of dead processes
    remove_dead_temporaries(batch_dir)
    done: set[int] = set()
    parts: list = []
    if resume:
        if stamp.exists() and stamp.read_text() != key:
            msg = f"resume: {out} holds a different sweep (grid or settings differ)"
            raise SweepError(msg)
        done, parts = _stored(batch_dir, cases)
    elif any(batch_dir.iterdir()):
        msg = f"{out} already holds a sweep; pass resume=True or a new out"
        raise FileExistsError(msg)
    write_atomic(stamp, key.encode(), overwrite=True)
    return done, parts


def _solver_settings(value, kind):
    if value is True:
        return kind()
    if value is False or value is None:
        return None
    if isinstance(value, kind):
        return value
    msg = f"expected True, False or a {kind.__name__}, got {value!r}"
    raise SweepError(msg)


def sweep(
    params: Params | None = None,
    grid: Mapping | None = None,
    *,
    steady: SteadySettings | bool = True,
    relax: RelaxSettings | bool = False,
    points: int = 201,
    executor: Executor | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    out: str | Path | None = None,
    then: Callable[[xr.Dataset], Any] | None = None,
) -> xr.Dataset:
    """Run a parameter study: :func:`granpde.studies.case.run_case` on every grid point.

    Args:
        params: the base parameters (default: the figures' base case).
        grid: parameter -> list of values (Cartesian product); a tuple of names
            -> list of tuples is one zipped dimension.
        steady: settings of the steady solver, True (defaults) or False (not run).
        relax: settings of the relaxation, True (defaults) or False (not run).
            Only the final state is kept (``keep_trajectory`` is set False).
        points: uniform points of the steady profiles when the relaxation is
            not run (with it, the steady profiles are given on its grid).
        executor: where to run (default: ``Executor()``, a new LocalCluster).
        out_dir: folder for the batch files and ``sweep.nc``; required for
            resume.
        resume: skip cases already finished in ``out_dir``.
        out: deprecated name of ``out_dir``.
        then: called with the finished sweep while ``out_dir`` is still
            locked, after ``sweep.nc`` is written (the command line draws its
            map there: released in between, another sweep could take the
            folder and the map would be refused).

    Returns:
        Dataset with one dimension per swept parameter (zipped ones named like
        ``"B31,B32"``, with a coordinate per parameter); steady ``U``, ``phi``
        and relaxed ``U_relax``, ``phi_relax`` profiles (phi on ``y``, relaxed
        U on ``y_face``); per case the outcomes ``steady_status`` /
        ``relax_status`` and reasons, and the numbers of :data:`NUMBERS`.

    Raises:
        SweepError: a bad grid or option, or a resume that does not match
            (``out_dir`` missing or holding no sweep, or another sweep).
        FileExistsError: ``out_dir`` holds another sweep (without ``resume``).
    """
    out = renamed_keyword("sweep", "out", out, "out_dir", out_dir)
    base = Params() if params is None else params
    steady = _solver_settings(steady, SteadySettings)
    relax = _solver_settings(relax, RelaxSettings)
    if steady is None and relax is None:
        msg = "sweep: steady and relax are both off; run at least one solver"
        raise SweepError(msg)
    if relax is not None and relax.keep_trajectory:
        relax = relax.replace(keep_trajectory=False)
    if resume and out is None:
        msg = "resume=True needs out_dir= (the folder of the interrupted sweep)"
        raise SweepError(msg)
    executor = Executor() if executor is None else executor
    # counted before the cases are built: a million Params take many seconds
    executor.check_size(_grid_size(grid), _case_bytes(steady, relax, points))
    dims, cases = expand_grid(grid or {}, base)
    options = {"steady": steady, "relax": relax, "points": int(points)}
    if then is not None and not callable(then):
        msg = f"then must be a function of the sweep, got {type(then).__name__}"
        raise TypeError(msg)
    if out is None:
        return _run(base, dims, cases, options, executor, then)
    out = Path(out)
    if out.exists() and not out.is_dir():
        msg = f"out_dir={str(out)!r} exists and is not a folder"
        raise SweepError(msg)
    if resume and not _holds_sweep(out):
        # was a new sweep, in silence, in a folder that did not exist
        why = (
            "does not exist"
            if not out.exists()
            else f"holds no sweep (no {STAMP}, no batches)"
        )
        msg = (
            f"resume: out_dir={str(out)!r} {why}: nothing to resume; leave out "
            "resume (--resume) to start a sweep there"
        )
        raise SweepError(msg)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        with _FolderLock(out):
            done, parts = _prepare_out(out, _stamp(options, cases), resume, cases)
            # then runs in _run: under the lock still
            return _run(base, dims, cases, options, executor, then, out, done, parts)
    except ExecutorError:
        if created and not any((out / "batches").glob("*.nc")):
            shutil.rmtree(out, ignore_errors=True)  # nothing was computed
        raise


def _holds_sweep(out: Path) -> bool:
    """Whether ``out`` holds a sweep to resume: its stamp, or stored batches
    (whose cases are checked one by one)."""
    return (out / STAMP).is_file() or any((out / "batches").glob("batch-*.nc"))


def _grid_size(grid) -> int:
    """Cases of ``grid`` (0 if it is malformed: :func:`expand_grid` says why)."""
    try:
        return math.prod(len(values) for values in grid.values())
    except (AttributeError, TypeError):
        return 0


def _settings(options: dict) -> dict:
    """The solver options as plain values (for the stamp and the attrs)."""
    return {
        k: v.as_dict() if isinstance(v, SteadySettings | RelaxSettings) else v
        for k, v in options.items()
    }


def _stamp(options: dict, cases: list[Params]) -> str:
    """What identifies a sweep: its settings and a hash of every case."""
    digest = hashlib.sha256()
    for c in cases:
        digest.update(json.dumps(c.as_dict(), sort_keys=True).encode())
    body = {
        **_settings(options),
        "cases": len(cases),
        "cases_sha256": digest.hexdigest(),
    }
    return json.dumps(body, sort_keys=True, indent=1)


def _case_bytes(steady, relax, points: int) -> int:
    """Memory of one case's stored results (profiles and numbers), in bytes."""
    size = 8 * (len(NUMBERS) + len(Params.names())) + 200  # numbers, texts
    if relax is not None:
        size += 8 * 2 * (2 * relax.n + 1)  # U and phi, steady and relaxed
    elif steady is not None:
        size += 8 * 2 * points
    return size


def _run(base, dims, cases, options, executor, then, out=None, done=(), parts=None):
    """Compute the cases not ``done`` (stored in ``out``, if given), assemble
    the sweep from them and the stored ``parts``, write it to ``out`` and call
    ``then`` (if not None) with it."""
    parts = [] if parts is None else parts
    todo = [(i, c.as_dict()) for i, c in enumerate(cases) if i not in done]
    start = time.perf_counter()

    def store(rows):
        ds = _batch_to_dataset(rows)
        if out is not None:
            write_netcdf(ds, out / "batches" / f"batch-{uuid.uuid4().hex[:12]}.nc")
        parts.append(ds)

    executor.map(
        run_batch,
        todo,
        kwargs=options,
        on_result=store,
        warm_up=lambda: _warm_up(**options),
        total=len(cases),
        done=len(done),
    )
    ds = _assemble(parts, dims, cases, base, _settings(options))
    ds.attrs.update(
        wall_time=time.perf_counter() - start,
        cases_computed=len(todo),
        workers=executor.n_workers,
    )
    if out is not None:
        write_netcdf(ds, out / "sweep.nc", overwrite=True)
    if then is not None:
        then(ds)
    return ds


def _coords(dims) -> dict:
    """A coordinate per swept parameter (zipped ones along their shared
    dimension, which gets a text label per point)."""
    coords: dict = {}
    for name, pnames, rows in dims:
        if len(pnames) > 1:
            coords[name] = (name, [",".join(f"{x:g}" for x in r) for r in rows])
        for k, pn in enumerate(pnames):
            coords[pn] = (name, [r[k] for r in rows], var_attrs(pn))
    return coords


def _assemble(parts, dims, cases, base, settings) -> xr.Dataset:
    allcases = xr.concat(parts, dim="case").sortby("case") if parts else None
    stored = set() if allcases is None else {int(c) for c in allcases["case"].values}
    missing = set(range(len(cases))) - stored
    if missing:
        msg = f"sweep incomplete: {len(missing)} cases have no result"
        raise SweepError(msg)
    shape = [len(d[2]) for d in dims]
    names = [d[0] for d in dims]
    out = {}
    for var in allcases.data_vars:
        if var.startswith("case_"):
            continue  # the parameters per case: the coordinates say it now
        v = allcases[var]
        other = [d for d in v.dims if d != "case"]
        arr = v.values.reshape(shape + [v.sizes[d] for d in other])
        out[var] = (names + other, arr, v.attrs)
    coords = _coords(dims)
    if "y" in allcases.dims:
        n_y = allcases.sizes["y"]
        y = (
            staggered.cell_centres(n_y)
            if "y_face" in allcases.dims
            else np.linspace(-1.0, 1.0, n_y)
        )
        coords["y"] = ("y", y, var_attrs("y"))
    if "y_face" in allcases.dims:
        coords["y_face"] = (
            "y_face",
            staggered.faces(allcases.sizes["y_face"] - 1),
            var_attrs("y_face"),
        )
    ds = xr.Dataset(out, coords=coords)
    swept = {pn for _, pnames, _ in dims for pn in pnames}
    ds.attrs.update({k: v for k, v in param_attrs(base).items() if k not in swept})
    ds.attrs["swept"] = ",".join(names)
    for solver in ("steady", "relax"):
        if settings[solver] is not None:
            ds.attrs[f"{solver}_settings"] = json.dumps(settings[solver])
    ds.attrs["points"] = settings["points"]
    return ds
