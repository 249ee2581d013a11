"""``python -m granpde ARGS`` as processes forked from a prepared interpreter.

A fresh ``python -m granpde`` spends 1.5-2 s importing numpy, scipy, numba,
py-pde and xarray before it runs a command; a test that needs a real process
(its exit status, a crash that must not take the test run with it, what it
prints to its own stderr) pays that every time. Here one server process per
test process imports the command line and those modules once, and forks a
child for each command. The child is a real process: it runs the
``granpde`` module as ``python -m`` does (``runpy``, ``sys.argv`` set), writes
to its own standard streams, exits through the interpreter's normal shut-down
and is waited for, so its exit status is the one a shell would see (negative:
the signal that killed it). What it does not cover is the interpreter's start
and the imports themselves; the tests of those start a fresh interpreter.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: the server: imports once, then forks a child per request (one JSON line
#: each on stdin); it answers the child's pid, then its exit status
SERVER = r"""
import gc, json, os, runpy, sys
import granpde.cli
import granpde.analysis.fit, granpde.analysis.sensitivity, granpde.steady.solve
import granpde.relaxation.relax, granpde.io.netcdf, granpde.studies.sweeps
import granpde.plotting.figures, granpde.studies.runner
import matplotlib.backends.backend_agg
# what every process pays once: numba's kernels loaded from its cache,
# xarray's writer imports, matplotlib's fonts (results thrown away)
import tempfile
from granpde import Params, RelaxSettings, relax, sensitivity, solve_steady
steady = solve_steady(Params())
relax(Params(), RelaxSettings(n=16, keep_trajectory=False))
sens = sensitivity(Params(), settings=RelaxSettings(n=16))
granpde.io.netcdf.netcdf_bytes(steady)
with tempfile.TemporaryDirectory() as warm:
    granpde.plotting.figures.plot_sensitivity(sens, os.path.join(warm, "s.png"))
del steady, sens
requests = sys.stdin.buffer
answers = os.fdopen(os.dup(sys.stdout.fileno()), "w", buffering=1)
# the children leave these objects alone: a child does not copy their pages
# and its shut-down does not walk them (a steady command 0.6 -> 0.17 s)
gc.collect()
gc.freeze()
answers.write("ready\n")
for line in requests:
    job = json.loads(line)
    pid = os.fork()
    if pid == 0:  # the child: the command, as `python -m granpde` runs it
        os.chdir(job["cwd"])
        os.environ.clear()
        os.environ.update(job["env"])
        for fd, name, flags in ((0, os.devnull, os.O_RDONLY),
                                (1, job["out"], os.O_WRONLY),
                                (2, job["err"], os.O_WRONLY)):
            os.dup2(os.open(name, flags), fd)
        answers.close()
        sys.argv = ["granpde", *job["args"]]
        runpy.run_module("granpde", run_name="__main__", alter_sys=True)
        raise SystemExit(0)
    answers.write(f"{pid}\n")
    _, status = os.waitpid(pid, 0)
    answers.write(f"{os.waitstatus_to_exitcode(status)}\n")
"""


class ForkedCli:
    """The server process and the requests sent to it (one at a time)."""

    def __init__(self, env: dict) -> None:
        self._pending = b""  # read from the server, not yet a whole line
        self.proc = subprocess.Popen(
            [sys.executable, "-c", SERVER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            bufsize=1,
        )
        self._read(120.0, "the server's start")

    def _read(self, timeout: float, what: str, child: int | None = None) -> str:
        # lines are split here from what os.read gives: a buffered reader
        # would take the child's status along with its pid, and select(),
        # which sees only the pipe, would then wait out the whole timeout
        end = time.monotonic() + timeout
        fd = self.proc.stdout.fileno()
        while b"\n" not in self._pending:
            left = end - time.monotonic()
            ready, _, _ = select.select([fd], [], [], max(left, 0.0))
            if not ready:
                if child is not None:
                    with contextlib.suppress(ProcessLookupError):  # just ended
                        os.kill(child, signal.SIGKILL)  # unreaped: its pid is its
                    self._read(30.0, "status of the killed child")
                msg = f"no {what} within {timeout} s"
                raise TimeoutError(msg)
            chunk = os.read(fd, 4096)
            if not chunk:
                msg = f"the granpde fork server ended (code {self.proc.wait()})"
                raise RuntimeError(msg)
            self._pending += chunk
        line, _, self._pending = self._pending.partition(b"\n")
        return line.decode().strip()

    def run(
        self,
        args: list[str | os.PathLike],
        *,
        cwd: Path | None,
        env: dict,
        timeout: float,
    ) -> tuple[int, str, str]:
        return self.start(args, cwd=cwd, env=env).wait(timeout)

    def start(
        self, args: list[str | os.PathLike], *, cwd: Path | None, env: dict
    ) -> ForkedJob:
        """Start ``granpde ARGS`` in a forked child; wait for it with
        :meth:`ForkedJob.wait` before the next request."""
        tmp = tempfile.TemporaryDirectory()
        out, err = Path(tmp.name, "out"), Path(tmp.name, "err")
        out.touch()
        err.touch()
        job = {
            "args": [os.fspath(a) for a in args],  # as subprocess takes them
            "cwd": str(cwd or Path.cwd()),
            "env": env,
            "out": str(out),
            "err": str(err),
        }
        self.proc.stdin.write(json.dumps(job) + "\n")
        self.proc.stdin.flush()
        pid = int(self._read(30.0, "child"))
        return ForkedJob(self, pid, args, tmp)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(30)


class ForkedJob:
    """A command running in a child of the server: its ``pid``, and
    :meth:`wait` for its end."""

    def __init__(self, server: ForkedCli, pid: int, args, tmp) -> None:
        self.server, self.pid, self.args, self._tmp = server, pid, args, tmp

    def wait(self, timeout: float) -> tuple[int, str, str]:
        """(exit status, stdout, stderr) once the child has ended."""
        try:
            what = f"end of granpde {self.args}"
            code = int(self.server._read(timeout, what, child=self.pid))
            out, err = (Path(self._tmp.name, n).read_text() for n in ("out", "err"))
            return code, out, err
        finally:
            self._tmp.cleanup()


_SERVER: ForkedCli | None = None


def _server(env: dict) -> ForkedCli:
    global _SERVER
    if _SERVER is None or _SERVER.proc.poll() is not None:
        _SERVER = ForkedCli(env)
        atexit.register(_SERVER.close)
    return _SERVER


def run_forked(
    args: list[str | os.PathLike], *, cwd: Path | None, env: dict, timeout: float
) -> tuple[int, str, str]:
    """``python -m granpde ARGS`` forked from this test process's server
    (started on first use): (exit status, stdout, stderr)."""
    return _server(env).run(args, cwd=cwd, env=env, timeout=timeout)


def start_forked(
    args: list[str | os.PathLike], *, cwd: Path | None, env: dict
) -> ForkedJob:
    """``python -m granpde ARGS`` forked from the server, running: signal its
    ``pid``, then :meth:`ForkedJob.wait` (before any other forked command)."""
    return _server(env).start(args, cwd=cwd, env=env)
