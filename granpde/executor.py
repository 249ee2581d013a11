"""One way to run many cases: batches of cases on Dask, or in this process.

Both :func:`granpde.sweep` and the stress harness map a batch function over
batches of cases with an :class:`Executor`. ``scheduler=None`` starts a
``LocalCluster`` of single-threaded worker processes; an address
(``"tcp://host:port"``) or a ``distributed.Client`` uses a running cluster;
``"synchronous"`` runs the same batches in this process, without Dask.

Each worker process compiles granpde's kernels once (numba caches them on
disk) and reuses them for every task; tasks of a worker that dies are rerun
by the scheduler on another worker.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["Executor", "ExecutorError", "MAX_BATCH"]

#: largest batch: results are stored per batch, so this bounds the work lost
#: to an interruption
MAX_BATCH = 64
#: default largest study; more needs an explicit ``max_cases``
MAX_CASES = 20_000
#: share of the available memory the results of a study may take
MEMORY_SHARE = 0.5


class ExecutorError(RuntimeError):
    """The scheduler could not be reached or the cluster not started."""


class Executor:
    """Maps a batch function over batches of cases, on Dask or in-process.

    Args:
        scheduler: None (a new LocalCluster), ``"synchronous"`` (this process),
            an address ``"tcp://host:port"`` or a ``distributed.Client``.
        workers: processes of the LocalCluster (default: CPU count); only
            with ``scheduler=None``.
        batch_size: cases per task (default: about four tasks per worker, at
            most :data:`MAX_BATCH`).
        retries: reruns of a task whose worker failed.
        progress: tqdm bar over cases (default: when stderr is a terminal).
        timeout: seconds to wait for a scheduler given by its address.
        max_cases: refuse studies of more cases (:data:`MAX_CASES`); raise it
            on purpose for a larger study.

    Raises:
        ValueError: a bad option (named in the message).
    """

    def __init__(
        self,
        scheduler: Any = None,
        workers: int | None = None,
        *,
        batch_size: int | None = None,
        retries: int = 2,
        progress: bool | None = None,
        timeout: float = 10.0,
        max_cases: int = MAX_CASES,
    ):
        if workers is not None and (not isinstance(workers, int) or workers < 1):
            msg = f"workers={workers!r} must be an integer >= 1"
            raise ValueError(msg)
        if workers is not None and scheduler is not None:
            msg = "workers= applies only to a new LocalCluster (scheduler=None)"
            raise ValueError(msg)
        if batch_size is not None and (
            not isinstance(batch_size, int) or batch_size < 1
        ):
            msg = f"batch_size={batch_size!r} must be an integer >= 1"
            raise ValueError(msg)
        if not _scheduler_ok(scheduler):
            msg = (
                f"scheduler={scheduler!r}: expected None, 'synchronous', an address "
                "'tcp://host:port' or a distributed.Client"
            )
            raise ValueError(msg)
        self.scheduler, self.workers = scheduler, workers
        self.batch_size, self.retries = batch_size, int(retries)
        self.progress = sys.stderr.isatty() if progress is None else bool(progress)
        self.timeout = float(timeout)
        if not isinstance(max_cases, int) or max_cases < 1:
            msg = f"max_cases={max_cases!r} must be an integer >= 1"
            raise ValueError(msg)
        self.max_cases = max_cases
        self.n_workers = 1

    def check_size(self, cases: int, bytes_per_case: int) -> None:
        """Refuse up front a study that is too large to finish or to fit.

        Raises:
            ValueError: more cases than ``max_cases``, or results estimated to
                need more than half of the available memory; the message gives
                the numbers.
        """
        need = cases * bytes_per_case
        if cases > self.max_cases:
            msg = (
                f"{cases} cases (about {need / 2**20:.0f} MiB of results) is more "
                f"than max_cases={self.max_cases}; split the study, or raise "
                "max_cases (--max_cases) on purpose"
            )
            raise ValueError(msg)
        available = _available_memory()
        if available is not None and need > MEMORY_SHARE * available:
            msg = (
                f"{cases} cases need about {need / 2**30:.1f} GiB of results, more "
                f"than half of the {available / 2**30:.1f} GiB available; split "
                "the study or lower n"
            )
            raise ValueError(msg)

    def batches(self, items: Sequence, n_workers: int) -> list[list]:
        """``items`` split into batches (about four per worker)."""
        size = self.batch_size
        if size is None:
            size = max(1, min(MAX_BATCH, math.ceil(len(items) / (4 * n_workers))))
        return [list(items[i : i + size]) for i in range(0, len(items), size)]

    def map(
        self,
        func: Callable[..., list],
        items: Sequence,
        *,
        kwargs: dict | None = None,
        on_result: Callable[[list], None],
        warm_up: Callable[[], Any] | None = None,
        total: int | None = None,
        done: int = 0,
    ) -> None:
        """Call ``func(batch, **kwargs)`` for every batch of ``items`` and hand
        each result (a list, one entry per case) to ``on_result`` as it arrives.

        Args:
            func: the batch function (picklable, for Dask).
            items: the cases.
            kwargs: further keyword arguments of ``func``.
            on_result: called in this process with each batch's result.
            warm_up: run once on every worker first (compiles the kernels).
            total, done: the progress bar's total and initial count.

        Raises:
            ExecutorError: the scheduler is unreachable or the cluster fails.
        """
        from tqdm.auto import tqdm

        kwargs = kwargs or {}
        bar = tqdm(
            total=len(items) + done if total is None else total,
            initial=done,
            unit="case",
            disable=not self.progress,
            file=sys.stderr,
        )
        try:
            if self.scheduler == "synchronous":
                for batch in self.batches(items, 1):
                    result = func(batch, **kwargs)
                    on_result(result)
                    bar.update(len(result))
                return
            self._map_dask(func, items, kwargs, on_result, warm_up, bar)
        finally:
            bar.close()

    def _map_dask(self, func, items, kwargs, on_result, warm_up, bar) -> None:
        from distributed import as_completed

        client, close = self._client()
        try:
            self.n_workers = max(1, len(client.scheduler_info()["workers"]))
            if warm_up is not None:
                client.run(warm_up)
            futures = client.map(
                func,
                self.batches(items, self.n_workers),
                **kwargs,
                retries=self.retries,
                pure=False,
            )
            for future in as_completed(futures):
                result = future.result()
                on_result(result)
                bar.update(len(result))
        finally:
            close()

    def _client(self):
        """(client, close) for the scheduler: close() frees what was started."""
        from distributed import Client, LocalCluster

        if isinstance(self.scheduler, Client):
            return self.scheduler, lambda: None
        try:
            if self.scheduler is None:
                cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                )
                client = Client(cluster)

                def close():
                    client.close()
                    cluster.close()

                return client, close
            client = Client(self.scheduler, timeout=self.timeout)
        except OSError as err:
            where = self.scheduler or "a new LocalCluster"
            msg = f"scheduler {where}: cannot connect or start ({err})"
            raise ExecutorError(msg) from err
        return client, client.close


def _scheduler_ok(scheduler: Any) -> bool:
    if scheduler is None or scheduler == "synchronous":
        return True
    if isinstance(scheduler, str):
        return "://" in scheduler or ":" in scheduler
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - distributed is a dependency
        return False
    return isinstance(scheduler, Client)


def _available_memory() -> int | None:
    try:
        import psutil
    except ImportError:  # pragma: no cover - a dependency of distributed
        return None
    return int(psutil.virtual_memory().available)
