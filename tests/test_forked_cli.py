"""The fork server of tests/conftest.py's run_cli (tests/forked_cli.py)."""

from __future__ import annotations

import select
import signal
import threading
import time

import forked_cli
import psutil
from conftest import run_cli

#: a valid command that runs for hours
SLOW = ["relax", "--method", "ros2", "--n", "64", "--dt_max", "1e-7"]
SLOW += ["--max_steps", "100000000", "--t_max", "1e3", "--quiet"]


def test_fast_command_is_not_taken_for_a_hang(monkeypatch):
    # the test process descheduled between select() and the read, so the
    # child's pid and its exit status arrive together: the status must be
    # read, not waited for until the timeout (was: 20 s, then a kill of the
    # pid that had been reaped, ProcessLookupError)
    real = select.select

    def late_select(*args):
        ready = real(*args)
        time.sleep(0.3)
        return ready

    monkeypatch.setattr(forked_cli.select, "select", late_select)
    start = time.monotonic()
    code, _, err = run_cli("relax", "--n", "2", timeout=20.0)
    assert time.monotonic() - start < 10.0
    assert code == 2
    assert err.startswith("granpde relax: error: ")


def test_path_arguments_are_taken_like_subprocess(tmp_path):
    out = tmp_path / "steady.nc"
    code, stdout, err = run_cli("steady", "--out", out)
    assert (code, err) == (0, "")
    assert f"wrote {out}" in stdout
    assert out.stat().st_size > 0


def test_hang_is_killed_and_the_next_command_answers():
    try:
        # 1e10 steps of at most 1e-7: hours (a bad flag would end at once)
        run_cli(*SLOW, timeout=0.5)
    except TimeoutError as err:
        assert "within 0.5 s" in str(err)
    else:  # pragma: no cover - the command cannot end in 0.5 s
        raise AssertionError("no TimeoutError")
    code, _, err = run_cli("relax", "--n", "2")
    assert code == 2, err  # this command's status, not the killed one's


def test_a_child_killed_by_a_signal_has_its_negative_status():
    run_cli("relax", "--n", "2")  # the server is up
    server = psutil.Process(forked_cli._SERVER.proc.pid)
    result = {}
    thread = threading.Thread(
        target=lambda: result.update(out=run_cli(*SLOW, timeout=60.0))
    )
    thread.start()
    deadline = time.monotonic() + 30.0
    while not server.children() and time.monotonic() < deadline:
        time.sleep(0.01)
    (child,) = server.children()
    child.send_signal(signal.SIGKILL)
    thread.join(60.0)
    assert result["out"][0] == -signal.SIGKILL  # as subprocess reports it
