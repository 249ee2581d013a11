"""Parameter studies on Dask: ``granpde.sweep`` and ``granpde sweep``.

A sweep covers the Cartesian product of its ``grid`` (zipped tuples form one
dimension), runs the steady solver, the relaxation or both on every case, and
returns one Dataset with a dimension per swept parameter. Execution is on
``dask.distributed``: a ``LocalCluster`` by default, or any scheduler
(``"tcp://host:port"`` or a ``Client``); ``scheduler="synchronous"`` runs the
same batches in this process, without Dask.

* Cases are batched (a few per worker by default) so that task overhead stays
  small; each worker process compiles granpde's kernels once (numba caches them
  on disk) and reuses them for every task.
* Nothing is lost: every finished batch is written to ``out/batches/`` as it
  arrives; ``resume=True`` computes only the cases missing there; tasks of a
  worker that dies are rerun by the scheduler on another worker; a case that
  fails is recorded with its reason and the sweep goes on.
"""

from __future__ import annotations

import itertools
import math
import time
import uuid
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from .params import PARAM_INFO, Params
from .plotting import plot_sweep_maps  # re-exported: figures live in plotting

__all__ = ["sweep", "SweepError", "expand_grid", "run_batch", "plot_sweep_maps"]

SOLVER_CHOICES = ("steady", "relax", "both")


class SweepError(ValueError):
    """The sweep's grid or options are invalid."""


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
            rows.append(tuple(float(x) for x in t))
        dims.append((",".join(names), names, rows))
    cases = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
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


def run_batch(batch: list[tuple[int, dict]], settings: dict) -> list[dict]:
    """Compute a batch of cases (runs on a worker). Never raises for a case."""
    from .compare import compare
    from .pde import RelaxationError
    from .relax import relax
    from .steady import SteadyStateError, resample_steady, solve_steady
    from .stress import classify_steady

    y = np.linspace(-1.0, 1.0, settings["points"])
    out = []
    for case_id, values in batch:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = Params(**values)
        row: dict = {"case": case_id}
        st = rx = None
        if settings["solver"] in ("steady", "both"):
            t = time.perf_counter()
            try:
                st = solve_steady(
                    p, tol=settings["steady_tol"], max_nodes=settings["max_nodes"]
                )
                row["steady_status"] = classify_steady(st)
                fine = resample_steady(st, y)
                row["U"], row["phi"] = fine.U.values, fine.phi.values
                row["steady_residual"] = float(st.attrs["max_residual"])
            except SteadyStateError as err:
                row["steady_status"] = classify_steady(err)
                row["steady_reason"] = err.reason
            except Exception as err:  # a bug: record it, keep the sweep going
                row["steady_status"] = "error"
                row["steady_reason"] = repr(err)
            row["steady_time"] = time.perf_counter() - t
        if settings["solver"] in ("relax", "both"):
            t = time.perf_counter()
            try:
                rx = relax(
                    p,
                    n=settings["n"],
                    tol=settings["relax_tol"],
                    keep_trajectory=False,
                    progress=False,
                )
                last = rx.isel(t=-1)
                row["relax_status"] = (
                    "phi leaves [0, 1]" if float(last.phi.max()) > 1 else "converged"
                )
                row["U_relax"], row["phi_relax"] = last.U.values, last.phi.values
                row["relax_residual"] = float(rx.attrs["final_residual"])
            except RelaxationError as err:
                row["relax_status"] = (
                    "blow-up" if err.reason in ("blow-up", "NaN") else "residual stall"
                )
                row["relax_reason"] = str(err)
            except Exception as err:  # a bug: record it, keep the sweep going
                row["relax_status"] = "error"
                row["relax_reason"] = repr(err)
            row["relax_time"] = time.perf_counter() - t
        if st is not None and rx is not None:
            c = compare(rx, st)
            row["diff_U"], row["diff_phi"] = float(c.max_rel_dU), float(c.max_abs_dphi)
        out.append(row)
    return out


def _warm_up(settings: dict) -> bool:
    """Compile (or load) the kernels once per worker process."""
    run_batch([(-1, Params().as_dict())], dict(settings, solver="both"))
    return True


def _batch_to_dataset(rows: list[dict], settings: dict) -> xr.Dataset:
    n, m = settings["n"], settings["points"]
    data: dict = {"case": ("case", np.array([r["case"] for r in rows]))}
    for name, dims, size in (
        ("U", ("case", "y"), m),
        ("phi", ("case", "y"), m),
        ("U_relax", ("case", "y_face"), n + 1),
        ("phi_relax", ("case", "y_cell"), n),
    ):
        if any(name in r for r in rows):
            data[name] = (
                dims,
                np.array([r.get(name, np.full(size, np.nan)) for r in rows]),
            )
    for name in ("steady_status", "relax_status", "steady_reason", "relax_reason"):
        if any(name in r for r in rows):
            data[name] = (
                "case",
                np.array([r.get(name, "") for r in rows], dtype=object),
            )
    for name in (
        "steady_time",
        "relax_time",
        "steady_residual",
        "relax_residual",
        "diff_U",
        "diff_phi",
    ):
        if any(name in r for r in rows):
            data[name] = ("case", np.array([r.get(name, np.nan) for r in rows], float))
    ds = xr.Dataset(
        {k: v for k, v in data.items() if k != "case"}, coords={"case": data["case"]}
    )
    return ds


def _finished(batch_dir: Path) -> tuple[set[int], list[xr.Dataset]]:
    done, parts = set(), []
    for path in sorted(batch_dir.glob("batch-*.nc")):
        try:
            ds = xr.load_dataset(path)
        except (OSError, ValueError):
            continue  # a half-written file cannot exist (atomic writes); skip junk
        parts.append(ds)
        done.update(int(c) for c in ds["case"].values)
    return done, parts


def sweep(
    params: Params | None = None,
    grid: Mapping | None = None,
    *,
    solver: str = "steady",
    scheduler=None,
    workers: int | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    batch_size: int | None = None,
    n: int = 256,
    steady_tol: float = 1e-7,
    relax_tol: float = 1e-8,
    points: int = 201,
    max_nodes: int = 200_000,
    progress: bool | None = None,
    retries: int = 2,
) -> xr.Dataset:
    """Run a parameter study on Dask.

    Args:
        params: the base parameters (default: the figures' base case).
        grid: parameter -> list of values (Cartesian product); a tuple of names
            -> list of tuples is one zipped dimension.
        solver: ``"steady"``, ``"relax"`` or ``"both"`` (with the difference).
        scheduler: None (a new ``LocalCluster``), ``"synchronous"`` (in this
            process, no Dask), an address ``"tcp://host:port"`` or a
            ``distributed.Client``.
        workers: processes of the LocalCluster (default: CPU count).
        out: folder for the batch files and ``sweep.nc``; required for resume.
        resume: skip cases already finished in ``out``.
        batch_size: cases per task (default: about four tasks per worker).
        n, steady_tol, relax_tol, points, max_nodes: solver settings; steady
            profiles are reported on ``points`` uniform points.
        progress: tqdm bar over cases (default: when stderr is a terminal).
        retries: reruns of a task whose worker failed.

    Returns:
        Dataset with one dimension per swept parameter (zipped ones named like
        ``"B31,B32"``, with a coordinate per parameter), ``y`` (and for
        relaxations ``y_face``, ``y_cell``); ``U``, ``phi`` (steady),
        ``U_relax``, ``phi_relax``, per case ``steady_status``/``relax_status``
        ("converged" or the failure's class), residuals, wall times and, for
        "both", ``diff_U`` and ``diff_phi``.
    """
    import sys

    base = Params() if params is None else params
    if solver not in SOLVER_CHOICES:
        msg = f"solver={solver!r} is not one of {SOLVER_CHOICES}"
        raise SweepError(msg)
    if resume and out is None:
        msg = "resume=True needs out= (the folder of the interrupted sweep)"
        raise SweepError(msg)
    dims, cases = expand_grid(grid or {}, base)
    settings = {
        "solver": solver,
        "n": int(n),
        "steady_tol": steady_tol,
        "relax_tol": relax_tol,
        "points": int(points),
        "max_nodes": int(max_nodes),
    }
    batch_dir = None
    done: set[int] = set()
    parts: list[xr.Dataset] = []
    if out is not None:
        out = Path(out)
        batch_dir = out / "batches"
        batch_dir.mkdir(parents=True, exist_ok=True)
        stamp = out / "sweep-settings.json"
        import json

        key = json.dumps(
            {
                "settings": settings,
                "base": base.as_dict(),
                "cases": [c.as_dict() for c in cases],
            },
            sort_keys=True,
        )
        if resume:
            if stamp.exists() and stamp.read_text() != key:
                msg = f"resume: {out} holds a different sweep (grid or settings differ)"
                raise SweepError(msg)
            done, parts = _finished(batch_dir)
        elif any(batch_dir.iterdir()):
            msg = (
                f"{out} already holds a sweep; pass resume=True (--resume) or a new out"
            )
            raise FileExistsError(msg)
        stamp.write_text(key)
    todo = [(i, c.as_dict()) for i, c in enumerate(cases) if i not in done]

    client, cluster, own = _client(scheduler, workers)
    n_workers = 1 if client is None else max(1, len(client.scheduler_info()["workers"]))
    if batch_size is None:
        batch_size = max(1, math.ceil(len(todo) / (4 * n_workers)))
    batches = [todo[i : i + batch_size] for i in range(0, len(todo), batch_size)]
    if progress is None:
        progress = sys.stderr.isatty()
    from tqdm.auto import tqdm

    bar = tqdm(
        total=len(cases),
        initial=len(done),
        unit="case",
        desc="sweep",
        disable=not progress,
        file=sys.stderr,
    )
    start = time.perf_counter()

    def store(rows):
        ds = _batch_to_dataset(rows, settings)
        parts.append(ds)
        if batch_dir is not None:
            from .storage import write_netcdf

            write_netcdf(ds, batch_dir / f"batch-{uuid.uuid4().hex[:12]}.nc")
        bar.update(len(rows))

    try:
        if client is None:
            for b in batches:
                store(run_batch(b, settings))
        else:
            from distributed import as_completed

            client.run(_warm_up, settings)
            futures = client.map(
                run_batch, batches, settings=settings, retries=retries, pure=False
            )
            for future in as_completed(futures):
                store(future.result())
    finally:
        bar.close()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    ds = _assemble(parts, dims, cases, base, settings)
    ds.attrs["wall_time"] = time.perf_counter() - start
    ds.attrs["cases_computed"] = len(todo)
    ds.attrs["workers"] = n_workers
    if out is not None:
        from .storage import write_netcdf

        write_netcdf(ds, out / "sweep.nc", overwrite=True)
    return ds


def _client(scheduler, workers):
    """(client, cluster, owned) for the scheduler argument; (None, None, False)
    for synchronous execution."""
    if scheduler == "synchronous":
        return None, None, False
    from distributed import Client, LocalCluster

    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        )
        return Client(cluster), cluster, True
    if isinstance(scheduler, Client):
        return scheduler, None, False
    if isinstance(scheduler, str):
        return Client(scheduler), None, True
    msg = (
        f"scheduler={scheduler!r}: expected None, 'synchronous', an address or a Client"
    )
    raise SweepError(msg)


def _assemble(parts, dims, cases, base, settings) -> xr.Dataset:
    allcases = xr.concat(parts, dim="case").sortby("case") if parts else None
    missing = set(range(len(cases))) - set(int(c) for c in allcases["case"].values)
    if missing:
        msg = f"sweep incomplete: {len(missing)} cases have no result"
        raise RuntimeError(msg)
    shape = [len(d[2]) for d in dims]
    names = [d[0] for d in dims]
    out = {}
    for var in allcases.data_vars:
        v = allcases[var]
        other = [d for d in v.dims if d != "case"]
        arr = v.values.reshape(shape + [v.sizes[d] for d in other])
        out[var] = (names + other, arr)
    coords: dict = {}
    for name, pnames, rows in dims:
        if len(pnames) == 1:
            coords[name] = (
                name,
                [r[0] for r in rows],
                {"long_name": PARAM_INFO[name], "units": "1"},
            )
        else:
            coords[name] = (name, [",".join(f"{x:g}" for x in r) for r in rows])
            for k, pn in enumerate(pnames):
                coords[pn] = (
                    name,
                    [r[k] for r in rows],
                    {"long_name": PARAM_INFO[pn], "units": "1"},
                )
    m, n = settings["points"], settings["n"]
    coords["y"] = ("y", np.linspace(-1, 1, m), {"units": "1", "long_name": "position"})
    if "U_relax" in out:
        coords["y_face"] = ("y_face", np.linspace(-1, 1, n + 1), {"units": "1"})
        coords["y_cell"] = ("y_cell", -1 + (np.arange(n) + 0.5) * 2 / n, {"units": "1"})
    ds = xr.Dataset(out, coords=coords)
    swept = {pn for _, pnames, _ in dims for pn in pnames}
    ds.attrs.update({k: v for k, v in base.as_dict().items() if k not in swept})
    ds.attrs.update({f"setting_{k}": v for k, v in settings.items()})
    return ds
