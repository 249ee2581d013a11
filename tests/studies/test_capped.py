"""``granpde.studies.capped.run_capped``: a run in a forked child, its result, its cap,
its death without a result (seen at once, with the exit code or signal)."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import time

import numpy as np
import pytest

from granpde.studies.capped import run_capped

#: seconds a test waits at most for something that must come at once; the caps
#: of the crash tests are far above it, so a crash reported at the cap fails
PROMPT = 10.0


@contextlib.contextmanager
def _deadline(seconds: int):
    """Fail (not hang) if the block runs longer than ``seconds``: a cap of None
    on a dead child blocked for ever before the fix."""

    def expire(signum, frame):
        msg = f"still waiting after {seconds} s"
        raise TimeoutError(msg)

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _exits(queue, code) -> None:
    os._exit(code)  # dies without putting a result


def _killed(queue) -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _raises(queue) -> None:
    msg = "not caught by the target"
    raise RuntimeError(msg)


def _returns(queue) -> None:
    """Ends normally, exit code 0, but puts nothing."""


def _answers(queue, value) -> None:
    queue.put(("ok", 1.5, 7, value))


def _answers_big(queue, n) -> None:
    # far more than a pipe's buffer: the child cannot exit before it is read
    queue.put(("ok", 0.0, 1, np.arange(n, dtype=float)))


def _answers_late(queue, delay) -> None:
    time.sleep(delay)
    queue.put(("ok", delay, 1, None))


def _timed(target, args, cap):
    start = time.perf_counter()
    with _deadline(int(PROMPT) * 3):
        result = run_capped(target, args, cap)
    return result, time.perf_counter() - start


@pytest.mark.parametrize(
    ("target", "args", "words"),
    [
        (_exits, (3,), "exited with code 3"),
        (_exits, (0,), "exited with code 0"),
        (_returns, (), "exited with code 0"),
        (_raises, (), "exited with code 1"),
        (_killed, (), "killed by signal 9 (SIGKILL)"),
    ],
)
def test_a_child_dead_without_a_result_is_a_crash_at_once(target, args, words, capfd):
    (status, seconds, steps, message), elapsed = _timed(target, args, cap=120.0)
    assert status == "crashed" and steps == 0
    assert words in message and "without a result" in message
    assert seconds <= elapsed < PROMPT  # not the 120 s cap
    capfd.readouterr()  # the traceback of _raises, printed by the child


def test_no_cap_returns_the_result_or_the_crash():
    (result, elapsed) = _timed(_answers, ("done",), cap=None)
    assert result == ("ok", 1.5, 7, "done")
    (status, _, _, message), elapsed = _timed(_exits, (5,), cap=None)
    assert status == "crashed" and "code 5" in message and elapsed < PROMPT
    (status, *_), _ = _timed(_exits, (5,), cap=math.inf)
    assert status == "crashed"


def test_a_result_after_several_polls_and_a_large_result_arrive_whole():
    (result, elapsed) = _timed(_answers_late, (0.3,), cap=60.0)
    assert result == ("ok", 0.3, 1, None) and elapsed >= 0.3
    n = 4_000_000  # 32 MB
    (status, _, _, payload), _ = _timed(_answers_big, (n,), cap=60.0)
    assert status == "ok" and payload.shape == (n,) and payload[-1] == n - 1


def test_the_timeout_kills_a_live_child():
    start = time.perf_counter()
    status, seconds, steps, payload = run_capped(_answers_late, (30.0,), cap=0.3)
    assert (status, steps, payload) == ("timeout", 0, None)
    assert 0.3 <= seconds < time.perf_counter() - start < PROMPT


@pytest.mark.parametrize("cap", [0, 0.0, -1.0, math.nan, "5", True])
def test_a_cap_that_is_not_a_positive_number_is_refused(cap):
    with pytest.raises(ValueError, match=r"cap must be a positive number .*got"):
        run_capped(_answers, ("done",), cap)
