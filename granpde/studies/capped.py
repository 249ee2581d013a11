"""A run in a forked child, stopped after a time cap (:func:`run_capped`).

``granpde bench`` runs py-pde's own solvers this way: some take minutes where
granpde's take milliseconds, and a thread cannot be stopped. A child that
dies without a result (a segfault, the OOM killer, ``os._exit``, an exception
its target does not catch) is reported as a crash as soon as it is dead, with
its exit code or signal, not after the cap.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import queue as queue_module
import signal
import time
from collections.abc import Callable

__all__ = ["run_capped"]


#: seconds between checks that the child of :func:`run_capped` is still alive
_POLL = 0.05


def _check_cap(cap: float | None) -> float:
    """``cap`` as seconds (``math.inf`` for no cap); ValueError if not positive."""
    if cap is None:
        return math.inf
    if isinstance(cap, bool) or not isinstance(cap, int | float) or not cap > 0:
        msg = f"cap must be a positive number of seconds or None (no cap), got {cap!r}"
        raise ValueError(msg)
    return float(cap)


def _death(exitcode: int | None) -> str:
    """How a child that put no result ended, for the payload of a crash."""
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "unknown signal"
        return f"child killed by signal {-exitcode} ({name}) without a result"
    return f"child exited with code {exitcode} without a result"


def run_capped(target: Callable, args: tuple, cap: float | None) -> tuple:
    """``target(queue, *args)`` in a forked child, stopped after ``cap`` seconds.

    ``granpde bench`` runs py-pde's solvers this way: some take minutes where
    granpde's take milliseconds, and a thread cannot be stopped. A child that
    dies without a result (a segfault, the OOM killer, ``os._exit``, an
    exception that ``target`` does not catch) is reported as soon as it is
    dead, not after the cap.

    Args:
        target: a function of a queue and ``args`` that puts one (status,
            seconds, steps, payload) tuple on the queue.
        args: the further arguments of ``target`` (inherited by the fork).
        cap: seconds to wait for the tuple, a positive number; ``None`` (or
            ``math.inf``) waits as long as the child lives.

    Returns:
        The child's tuple; or ("timeout", seconds waited, 0, None) if none came
        within ``cap`` seconds (the child is then killed); or ("crashed",
        seconds, 0, message) if the child ended without one, the message giving
        its exit code or signal.

    Raises:
        ValueError: ``cap`` is not a positive number or None.
    """
    limit = _check_cap(cap)
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(queue, *args))
    start = time.perf_counter()
    proc.start()
    try:
        result = _await_result(queue, proc, start, limit)
    finally:
        # a timed-out or crashed child: nothing of it left behind
        if proc.is_alive():
            proc.kill()
        proc.join()
    return result


def _await_result(queue, proc, start: float, limit: float) -> tuple:
    """The child's tuple, or the timeout or crash tuple of :func:`run_capped`.

    The queue is read while the child runs (a child blocks at exit until its
    tuple, a whole Dataset, has gone through the pipe), in short waits so that
    a dead child is seen within :data:`_POLL` seconds.
    """
    while True:
        waited = time.perf_counter() - start
        if waited >= limit:
            return "timeout", waited, 0, None
        alive = proc.is_alive()
        try:
            # a dead child's tuple, if it put one, is already in the pipe
            return queue.get(timeout=min(_POLL, limit - waited) if alive else _POLL)
        except queue_module.Empty:
            if not alive:
                return "crashed", time.perf_counter() - start, 0, _death(proc.exitcode)
