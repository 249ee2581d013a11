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

import contextlib
import logging
import math
import pickle
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

from ..core.checks import check_request
from ..core.errors import ExecutorError

__all__ = ["Executor", "MAX_BATCH", "MAX_CASES"]

#: largest batch: results are stored per batch, so this bounds the work lost
#: to an interruption
MAX_BATCH = 64
#: largest study (the one bound: the executor's default ``max_cases``, and the
#: most cases a scene may have); more needs an explicit ``max_cases``
MAX_CASES = 20_000
#: seconds the workers of a LocalCluster may take to start
STARTUP_TIMEOUT = 120.0
#: seconds a busy worker may take to stop after Ctrl-C before it is killed
KILL_AFTER = 0.5
#: longest time Ctrl-C is ignored while the worker processes are created
SPAWN_WAIT = 10.0


def _killed(err: BaseException) -> str:
    """The one line of a ``distributed.KilledWorker``: the task, how many
    workers died running it and the last one."""
    task, worker, allowed = (tuple(err.args) + (None, None, None))[:3]
    address = getattr(worker, "address", worker)
    tries = f"{allowed + 1} workers" if isinstance(allowed, int) else "its workers"
    return (
        f"the Dask workers died running task {task!r} ({tries} in turn, the last "
        f"{address}): out of memory or killed from outside; the cases computed "
        "so far are kept (resume the sweep to go on)"
    )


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
                need more than half of the available memory (a
                :class:`~granpde.core.checks.SettingsError`); the message gives the
                numbers.
        """
        need = cases * bytes_per_case
        if cases > self.max_cases:
            msg = (
                f"{cases} cases (about {need / 2**20:.0f} MiB of results) is more "
                f"than max_cases={self.max_cases}; split the study, or raise "
                "max_cases (--max_cases) on purpose"
            )
            raise ValueError(msg)
        # the one memory check of granpde (core.checks.check_request), at
        # core.checks.STUDY_FRACTION of the memory available
        check_request(
            "study",
            f"{cases} cases (results: split the study or lower n)",
            cases=cases,
            case_bytes=bytes_per_case,
        )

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
            warm_up: run once on every worker first (compiles the kernels;
                synchronous: in this process). A worker that Dask starts
                again after a failure does not run it.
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
                if warm_up is not None:
                    warm_up()  # this process is the one worker
                for batch in self.batches(items, 1):
                    result = func(batch, **kwargs)
                    on_result(result)
                    bar.update(len(result))
                return
            self._map_dask(func, items, kwargs, on_result, warm_up, bar)
        finally:
            bar.close()

    def _map_dask(self, func, items, kwargs, on_result, warm_up, bar) -> None:
        from distributed import KilledWorker, as_completed

        opened = []  # (client, close), once the cluster is up
        interrupted = False
        try:
            opened.append(self._client())
            client = opened[0][0]
            if self.scheduler is None:
                self._start_workers(client.cluster)
            self.n_workers = max(1, len(client.scheduler_info()["workers"]))
            if warm_up is not None:
                client.run(warm_up)
            futures = client.map(
                partial(_recording_warnings, func),
                self.batches(items, self.n_workers),
                **kwargs,
                retries=self.retries,
                pure=False,
            )
            registries: dict = {}  # where no module of this process has one
            for future in as_completed(futures):
                try:
                    result, caught = future.result()
                except KilledWorker as err:
                    # the environment failing (workers out of memory or killed
                    # from outside), not a bug: one line, not Dask's paragraph
                    raise ExecutorError(_killed(err)) from None
                # stored first: a caller's "error" filter cannot lose the batch
                on_result(result)
                bar.update(len(result))
                _warn_again(caught, registries)  # here, not on a worker's stderr
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            if opened:
                opened[0][1](interrupted)

    def _client(self):
        """(client, close) for the scheduler: ``close(interrupted)`` frees what
        was started (after Ctrl-C: at once, and without Dask's log lines)."""
        from distributed import Client, LocalCluster

        if isinstance(self.scheduler, Client):
            return self.scheduler, lambda interrupted: None
        try:
            if self.scheduler is None:
                # workers come in _start_workers, so that they ignore Ctrl-C;
                # their own log lines are silenced (CRITICAL only): after a
                # Ctrl-C each worker logs a WARNING per cancelled task and, if
                # the scheduler closes first, an ERROR traceback of its failed
                # heartbeat, which _quiet cannot silence in another process; a
                # failing case still raises through its future
                cluster = LocalCluster(
                    n_workers=0,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    # no dashboard, and its HTTP server (health, metrics) on a
                    # free port: with None it takes 8787, and while another
                    # cluster holds that port every command printed Dask's
                    # "Port 8787 is already in use" and "unclosed socket"
                    scheduler_kwargs={"dashboard_address": ":0"},
                    silence_logs=logging.CRITICAL,
                )
                client = Client(cluster)

                def close(interrupted: bool) -> None:
                    with _quiet(interrupted):
                        if interrupted:  # no need to let the cases finish
                            _stop_workers(cluster, KILL_AFTER)
                        client.close()
                        cluster.close()

                return client, close
            client = Client(self.scheduler, timeout=self.timeout)
        except OSError as err:
            where = self.scheduler or "a new LocalCluster"
            msg = f"scheduler {where}: cannot connect or start ({err})"
            raise ExecutorError(msg) from err

        def disconnect(interrupted: bool) -> None:
            with _quiet(interrupted):
                client.close()

        return client, disconnect

    def _start_workers(self, cluster) -> None:
        """Start the LocalCluster's worker processes, deaf to Ctrl-C.

        A Ctrl-C at the terminal goes to every process of the foreground
        group, the workers included, which then print their own
        KeyboardInterrupt tracebacks and die at random points. A process keeps
        an ignored signal across ``exec`` (and Python leaves an ignored SIGINT
        alone), so workers forked while SIGINT is ignored never see it; this
        process stops them when it is interrupted. SIGINT is ignored here only
        until the worker processes exist (milliseconds), not while they start.

        Raises:
            ExecutorError: the workers did not start in time.
        """
        import dask
        from dask.system import CPU_COUNT

        n = self.workers or max(1, CPU_COUNT)
        # only spawned workers are our children, named by their command line
        spawn = dask.config.get("distributed.worker.multiprocessing-method")
        with _ctrl_c_ignored():
            before = _worker_processes()
            cluster.scale(n)
            deadline = time.monotonic() + SPAWN_WAIT
            while spawn == "spawn" and len(_worker_processes() - before) < n:
                if time.monotonic() > deadline:
                    break  # Ctrl-C works again; wait_for_workers goes on
                time.sleep(0.005)
        try:
            cluster.wait_for_workers(n, timeout=STARTUP_TIMEOUT)
        except TimeoutError as err:
            msg = f"LocalCluster: {n} workers did not start in {STARTUP_TIMEOUT:g} s"
            raise ExecutorError(msg) from err


def _recording_warnings(func: Callable[..., list], batch: list, **kwargs) -> tuple:
    """``func(batch, **kwargs)`` on a worker, and the warnings it gave: the
    caller warns them again in its own process (:func:`_warn_again`), where
    its filters and the command line's one-line format apply (a worker would
    print them to its stderr, two lines with a dask path)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # the caller's filters decide
        result = func(batch, **kwargs)
    # one of each (category, text, place): a kernel's warning in a loop would
    # otherwise be pickled and warned again thousands of times
    unique = {(w.category, str(w.message), w.filename, w.lineno): w for w in caught}
    return result, [_sendable(w) for w in unique.values()]


def _sendable(w: warnings.WarningMessage) -> tuple:
    """A caught warning as (message, category, filename, lineno, module), to
    be pickled to the caller: its own location, so that a filter by module
    or a shown location is the one of the synchronous executor. A warning
    instance that does not come back from pickle (a class defined in a
    function, a constructor with other arguments) goes as a UserWarning
    whose message names its category."""
    message, category = w.message, w.category
    try:
        pickle.loads(pickle.dumps(message))
    except Exception:  # noqa: BLE001 - any failure of pickle: the fallback
        name = f"{category.__module__}.{category.__qualname__}"
        message, category = f"{name}: {message}", UserWarning
    module = next(
        (
            m.__name__
            for m in list(sys.modules.values())
            if getattr(m, "__file__", None) == w.filename
        ),
        # not imported there: named by its file, as warn_explicit would (which,
        # given module=None, gives no warning at all)
        w.filename.removesuffix(".py") or "<unknown>",
    )
    return message, category, w.filename, w.lineno, module


def _warn_again(caught: list[tuple], registries: dict) -> None:
    """Warn in this process what :func:`_recording_warnings` caught on a
    worker, at the worker's location; the "once per location" state is that
    module's here (as for a warning given here), else one of ``registries``."""
    for message, category, filename, lineno, module in caught:
        mod = sys.modules.get(module)
        registry = (
            mod.__dict__.setdefault("__warningregistry__", {})
            if mod is not None
            else registries.setdefault(filename, {})
        )
        warnings.warn_explicit(
            message, category, filename, lineno, module=module, registry=registry
        )


def _worker_processes() -> set[int]:
    """Pids of this process's children that are multiprocessing workers."""
    import psutil

    pids = set()
    for child in psutil.Process().children():
        try:
            if "--multiprocessing-fork" in child.cmdline():
                pids.add(child.pid)
        except psutil.Error:
            continue  # gone, or not ours to read
    return pids


def _stop_workers(cluster, timeout: float) -> None:
    """Stop the LocalCluster's workers, killing those still busy after
    ``timeout`` seconds (Dask waits 4 s by default)."""
    import asyncio

    async def stop(nannies):
        await asyncio.gather(
            *(nanny.close(timeout=timeout) for nanny in nannies),
            return_exceptions=True,
        )

    try:
        cluster.sync(stop, list(cluster.workers.values()))
    except Exception:  # noqa: BLE001 - cluster.close() follows and cleans up
        pass


@contextlib.contextmanager
def _ctrl_c_ignored():
    """Ignore SIGINT meanwhile (only in the main thread, where handlers can
    be set; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def _quiet(interrupted: bool):
    """Silence Dask's loggers in this process while the cluster shuts down
    after an interruption (its warnings about killed workers and cancelled
    tasks are expected then, and would bury the one line that matters)."""
    if not interrupted:
        yield
        return
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        logger.setLevel(level)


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
