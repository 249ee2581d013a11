"""A terminal's Ctrl-C on a command and its Dask workers: the command as the
leader of a process group of its own, the group signalled once its workers
compute, and the rule checked on what it printed (exit 130, one line, no
traceback of any process).
"""

from __future__ import annotations

import subprocess
import time

import psutil
from conftest import interrupt_when, one_line, start_cli

#: what must not appear on stderr after a Ctrl-C
NOISE = (
    "Traceback",
    "CancelledError",
    "still alive",
    "Exception ignored",
    "distributed.",
)


def start_group(*args: str, cwd=None) -> subprocess.Popen:
    """``granpde ARGS`` as the leader of a new process group (its workers join it)."""
    # a process group: a terminal's Ctrl-C reaches the workers too
    return start_cli(*args, cwd=cwd, start_new_session=True)


def workers_running(proc: subprocess.Popen, n: int) -> bool:
    """Whether ``proc`` has ``n`` worker processes (Dask's spawned children)."""
    try:
        children = psutil.Process(proc.pid).children()
    except psutil.NoSuchProcess:
        return False
    count = 0
    for child in children:
        try:
            count += "--multiprocessing-fork" in child.cmdline()
        except psutil.Error:
            continue
    return count >= n


def ctrl_c_while_computing(
    proc: subprocess.Popen, settle: float, workers: int = 2
) -> tuple:
    """Wait until ``settle`` seconds after the ``workers`` exist, then Ctrl-C
    the process group; (code, out, err)."""
    started = []

    def computing() -> bool:
        # the workers run (warm-up, then cases) a moment after they exist
        if not started and workers_running(proc, workers):
            started.append(time.monotonic())
        return bool(started) and time.monotonic() > started[0] + settle

    return interrupt_when(proc, computing, f"{workers} workers", group=True)


def assert_quiet_interrupt(code: int, err: str) -> None:
    assert code == 130, err
    for word in NOISE:
        assert word not in err, err
    one_line(err, "interrupted")
