"""Ctrl-C as a terminal sends it (issue 18, items 9 and 18).

A Ctrl-C at a terminal is a SIGINT to every process of the foreground group:
the command and the Dask workers it started. Each test runs the command in a
session of its own and signals the whole group, then checks the rule: exit
130, one line on stderr saying it was interrupted, no traceback of any
process, and the standard output complete up to its last byte.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import (
    GUARD,
    one_line,
    run_cli,
    start_cli,
    wait_for,
    write_scene,
)
from helpers.scenes import SWEEP_SCENE
from helpers.signals import (
    NOISE,
)


# -- issue 24, item 4: SIGTERM and SIGHUP stop like Ctrl-C ---------------------------
def stop_when_ready(args, ready, what: str, sig=signal.SIGTERM, settle=0.3, cwd=None):
    """``granpde ARGS`` as a process (a real signal), sent ``sig`` ``settle``
    seconds after ``ready()`` holds: (code, out, err)."""
    proc = start_cli(*args, cwd=cwd)
    try:
        wait_for(proc, ready, what)
        time.sleep(settle)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=GUARD)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


def assert_stopped(code: int, err: str, sig=signal.SIGTERM) -> str:
    assert code == 128 + sig, err  # 143 for SIGTERM, 129 for SIGHUP
    for word in NOISE:
        assert word not in err, err
    return one_line(err, f"interrupted ({signal.Signals(sig).name})")


def left_behind(folder) -> list[str]:
    """Locks, temporaries and staging folders, and files saying "running"."""
    import xarray as xr

    bad = []
    for path in folder.rglob("*"):
        if path.name == ".lock" or path.name.endswith(".tmp"):
            bad.append(str(path.relative_to(folder)))
        elif path.suffix == ".nc" and path.is_file():
            with xr.open_dataset(path) as ds:
                if ds.attrs.get("status") == "running":
                    bad.append(f"{path.relative_to(folder)} (running)")
    return bad


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_sigterm_relax_keeps_its_frames_marked_interrupted(tmp_path, sig):
    """The issue's run: ``relax --n 2048 --rtol 1e-7`` stopped once its file
    exists: exit 143 (129), one line, the file marked "interrupted"."""
    import xarray as xr

    out = tmp_path / "rt.nc"
    args = ["relax", "--n", "2048", "--rtol", "1e-7", "--quiet", "--out", str(out)]
    code, _, err = stop_when_ready(args, out.exists, "the first flush", sig)
    line = assert_stopped(code, err, sig)
    assert str(out) in line  # where the frames are
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "interrupted" and ds.attrs["converged"] == 0
    assert left_behind(tmp_path) == []


def test_sigterm_relax_overwrite_keeps_the_old_file(tmp_path):
    """With --overwrite over a good file: the stopped run leaves it as it was,
    and its frames beside it, marked "interrupted"."""
    import xarray as xr

    out = tmp_path / "rt.nc"
    code, _, err = run_cli("relax", "--n", "32", "--quiet", "--out", str(out))
    assert code == 0, err
    old = out.read_bytes()
    args = ["relax", "--n", "2048", "--rtol", "1e-7", "--quiet", "--overwrite"]

    def staged() -> bool:
        return any(tmp_path.glob(".rt.nc.*.tmp"))

    code, _, err = stop_when_ready([*args, "--out", str(out)], staged, "its stage")
    assert "rt.partial.nc" in assert_stopped(code, err)
    assert out.read_bytes() == old
    with xr.open_dataset(tmp_path / "rt.partial.nc") as ds:
        assert ds.attrs["status"] == "interrupted"
    assert left_behind(tmp_path) == []


def _locked(folder):
    return lambda: (folder / ".lock").exists()


def _fit_args(tmp_path) -> list[str]:
    from helpers.fit_data import csv_data

    data = csv_data(tmp_path)
    return ["fit", str(data), "--free", "B31,Br", "--n", "128", "--starts", "3"]


RUN_SCENE = """
name = "long"
solvers = ["steady", "relax"]
[sweep]
N = [0.35, 0.4, 0.45]
[relax]
n = 2048
"""

#: commands that lock their --out folder, and a run of each that lasts seconds
LOCKED = {
    "fit": _fit_args,
    "stability": lambda tmp: ["stability", "--n", "1500", "--modes", "4"],
    "branch": lambda tmp: ["branch", "--name", "alpha_deg", "--stop", "80"],
    "run": lambda tmp: [
        "run",
        str(write_scene(tmp / "r.toml", RUN_SCENE)),
        "--quiet",
    ],
    "sweep": lambda tmp: [
        "sweep",
        str(write_scene(tmp / "s.toml", SWEEP_SCENE)),
        "--scheduler",
        "synchronous",
        "--quiet",
    ],
}


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_sigterm_locked_command_leaves_nothing(tmp_path, command):
    _sigterm_locked(tmp_path, command)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["fit", "stability", "branch"])
def test_sigterm_calibration_commands_leave_nothing(tmp_path, command):
    _sigterm_locked(tmp_path, command)


def _sigterm_locked(tmp_path, command: str) -> None:
    """SIGTERM once the command holds its folder: exit 143, one line, no
    lock, no staging folder, nothing saying "running", no outputs (a run's
    cache and a sweep's finished batches stay: they are for the next run)."""
    out = tmp_path / "out"
    args = [*LOCKED[command](tmp_path), "--out", str(out)]
    code, _, err = stop_when_ready(args, _locked(out), "the lock")
    assert_stopped(code, err)
    assert left_behind(tmp_path) == []
    kept = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert set(kept) <= {"cache", "batches", "sweep-settings.json"}, kept


HALF_BUILT = """
import sys

import granpde.cli as cli
import granpde.cli.solve as solve


class HalfBuilt:
    # what a signal inside a library's constructor leaves (h5netcdf's File
    # without its _closed): a __del__ that fails when the traceback is freed
    def __init__(self):
        raise KeyboardInterrupt

    def __del__(self):
        self._closed


def command(args):
    HalfBuilt()


solve._cmd_steady = command  # make_parser, called by main, takes it
sys.argv = ["granpde", "steady"]
sys.exit(cli.main())
"""


def test_a_signal_inside_a_constructor_leaves_one_line(tmp_path):
    # SIGTERM during a sweep's batch write stopped h5netcdf's File.__init__:
    # "Exception ignored in: <function File.close ...> AttributeError" and
    # its traceback followed the command's line (suite run at 07:00)
    script = tmp_path / "half_built.py"
    script.write_text(HALF_BUILT)
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 130, proc.stderr
    one_line(proc.stderr, "granpde steady: interrupted")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_stop_inside_a_finalizer_is_not_lost(sig):
    """SIGTERM (or Ctrl-C) while Python runs a finalizer (llvmlite's, during
    numba's first compilation) stops the run just after it: raised inside, Python
    printed it as "Exception ignored" and the run went on (a cold-cache
    ``relax --n 64`` sent SIGTERM 9 s in exited 0 with a 14-line traceback)."""
    from granpde.core.interrupt import Terminated, terminate_as_interrupt

    ran = []

    class Finalized:
        def __del__(self):
            os.kill(os.getpid(), sig)
            for i in range(50):  # Python steps inside, after the signal
                ran.append(i)

    stop = Terminated if sig == signal.SIGTERM else KeyboardInterrupt
    with terminate_as_interrupt(), pytest.raises(stop):
        obj = Finalized()
        del obj
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:  # stopped in here, after it
            pass
    assert len(ran) == 50  # the finalizer ran to its end


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stop_inside_a_weakref_callback_is_not_lost(sig):
    """SIGTERM while Python runs a weakref callback (a WeakValueDictionary's
    ``remove``: no ``__del__`` frame to see) was printed as "Exception ignored
    in: <function WeakValueDictionary.__init__.<locals>.remove>" and lost: a
    SIGTERM'd ``granpde run`` exited 0 (suite run at 07:25). The unraisable
    stop is sent again and stops the run just after."""
    import weakref

    from granpde.core.interrupt import Terminated, terminate_as_interrupt

    class Thing:
        pass

    def callback(ref):
        os.kill(os.getpid(), sig)
        sum(range(1000))  # Python steps inside, after the signal

    stop = Terminated if sig == signal.SIGTERM else KeyboardInterrupt
    with terminate_as_interrupt(), pytest.raises(stop):
        thing = Thing()
        ref = weakref.ref(thing, callback)  # noqa: F841
        del thing
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:  # stopped in here, after it
            pass
