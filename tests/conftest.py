"""Shared fixtures and helpers.

One cached steady solve per parameter set and tolerance; the fit tests'
synthetic profiles; the command line in this process (``run_cli``) and as a
process (for the tests where the process is the point); the synchronous
executor; scene files. Test modules import the helpers with ``from conftest
import ...`` (pytest puts ``tests/`` on the path).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import granpde
import granpde.cli
from granpde import Params, solve_steady
from granpde.core import kernel_cache
from granpde.studies.executor import Executor

# pytest rewrites the asserts of every test module it collects and caches the
# result as a .pyc in the module's __pycache__, unless sys.dont_write_bytecode
# is set (PYTHONDONTWRITEBYTECODE=1, as on the development machine): then every
# process (each xdist worker, every session) rewrites all 77 test modules again.
# So it is off here whatever the environment says (the folders are gitignored).
# Measured on the 2 shared cores with the variable set (load 2.5-3, medians of
# 4 interleaved): collecting the suite took 5.1 s of CPU with no cache and 2.9 s
# with it, in each worker. Modules imported after this line (granpde's own,
# loaded by the tests) get their .pyc too, which the commands the tests start
# as processes read (Python reads a .pyc whatever the variable says).
sys.dont_write_bytecode = False

#: uniform evaluation grid for profiles (the solver's C1 interpolant is sampled)
FINE_Y = np.linspace(-1.0, 1.0, 4001)


@pytest.fixture(scope="session")
def fine_y() -> np.ndarray:
    return FINE_Y


@pytest.fixture(scope="session")
def steady():
    """``steady(params, tol=None, method=None)``: a steady solution on ``FINE_Y``,
    cached (None: the SteadySettings default).

    Many tests look at the same figure cases; solving each once keeps the
    suite fast. The returned Dataset must not be modified. The warnings of
    the solve (a PhysicalRangeWarning where phi leaves [0, 1]) are given
    again on every call, so that each test asking for such a case sees, and
    asserts, them whatever ran first.
    """
    cache: dict[tuple, tuple[object, list]] = {}

    def solve(params: Params, tol: float | None = None, method: str | None = None):
        key = (params, tol, method)
        if key not in cache:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                options = {k: v for k, v in (("tol", tol), ("method", method)) if v}
                ds = solve_steady(params, y=FINE_Y, **options)
            cache[key] = (ds, caught)
        ds, caught = cache[key]
        for w in caught:
            warnings.warn(w.message, stacklevel=2)
        return ds

    return solve


@contextlib.contextmanager
def warns_each(category: type[Warning], *patterns: str):
    """``pytest.warns(category, match=p)`` for every pattern: each must be
    seen; a warning counts for the first pattern it matches; one matching
    none of them is given again (pytest 8) and shows in the report. For code
    that warns several things at once."""
    with contextlib.ExitStack() as stack:
        for pattern in reversed(patterns):  # the last entered sees them first
            stack.enter_context(pytest.warns(category, match=pattern))
        yield


# -- the fit tests' synthetic profiles ----------------------------------------------
# One set per test module (module scope, as when each fit module defined its
# own): the data of tests/helpers/fit_data.py at its truth, clean and noisy,
# and the fit of the noisy set. Imported when first asked for, so that the
# modules not fitting anything do not load granpde.analysis.


@pytest.fixture(scope="module")
def clean():
    """Noise-free profiles of the discrete model at ``TRUTH``."""
    from helpers.fit_data import TRUTH, synthetic

    return synthetic(TRUTH)


@pytest.fixture(scope="module")
def noise(clean):
    """(sigma_U, sigma_phi) of the noisy data: 1 % of max U, and 0.005."""
    return (0.01 * float(clean["U"].max()), 0.005)


@pytest.fixture(scope="module")
def noisy(noise):
    """Noisy data with sigma columns (seed 1)."""
    from helpers.fit_data import TRUTH, synthetic

    return synthetic(TRUTH, noise=noise, seed=1)


@pytest.fixture(scope="module")
def reference(noisy):
    """The fit with absolute sigmas, the yardstick of the other weightings."""
    from helpers.fit_data import N_CELLS

    return granpde.fit(noisy, ["B31", "Br"], n=N_CELLS)


# -- the command line, in this process and as a process -------------------------------
# The command-line tests call ``granpde.cli.main([...])`` in this process
# (``run_cli``, or ``main`` with ``capsys``): a process costs 2-3 s of imports.
# ``run_process`` and ``start_cli`` are for the tests where the process is the
# point (a real signal, pipe, exit status of the interpreter, a crash that
# would take pytest with it, or a clean import), each of which says so beside
# its call.

#: the command line as a process of this interpreter (no dependence on PATH)
GRANPDE = [sys.executable, "-m", "granpde"]
#: guard against a hang, not a timing assertion
GUARD = 120.0
#: the executor of the tests that run cases in this process
SYNC = Executor("synchronous", progress=False)


def cli_env() -> dict:
    """The environment of a ``granpde`` process: this tree first on the path."""
    root = str(Path(granpde.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH", "")
    return {**os.environ, "PYTHONPATH": f"{root}{os.pathsep}{path}" if path else root}


def process_state() -> dict:
    """What a command run in this process must leave as it found it: the
    warnings filters and display, the handlers of the root logger and the
    signals that stop a run, the working folder, matplotlib's backend."""
    state = {
        "warnings.filters": list(warnings.filters),
        "warnings.showwarning": warnings.showwarning,
        "logging handlers": list(logging.getLogger().handlers),
        "logging level": logging.getLogger().level,
        "cwd": os.getcwd(),
        "stdout": sys.stdout,
        "stderr": sys.stderr,
    }
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        state[signal.Signals(sig).name] = signal.getsignal(sig)
    if "matplotlib" in sys.modules:
        # the backend chosen so far (None: not yet), read without choosing
        # one: get_backend() would import pyplot and fix the backend itself
        rc = sys.modules["matplotlib"].rcParams
        state["matplotlib backend"] = rc._get_backend_or_none()
    return state


def run_cli(*args: str | os.PathLike, cwd: Path | None = None):
    """``granpde ARGS`` through ``granpde.cli.main`` in this process:
    (exit status, stdout, stderr), the status from main's return value or
    from its ``SystemExit`` (argparse's errors, ``--help``).

    ``cwd`` is the working folder of the command, this process's again
    after it. The test fails if the command left this process's state
    changed (:func:`process_state`).
    """
    out, err = io.StringIO(), io.StringIO()
    folder = contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext()
    with folder:
        before = process_state()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = granpde.cli.main([os.fspath(a) for a in args])
            except SystemExit as stop:
                code = stop.code if isinstance(stop.code, int) else 1
        after = process_state()
    left = {k: (before.get(k), after.get(k)) for k in before | after}
    left = {k: v for k, v in left.items() if v[0] != v[1]}
    assert left == {}, f"granpde {' '.join(map(str, args))} left behind {left}"
    return code, out.getvalue(), err.getvalue()


def run_process(
    *args: str | os.PathLike, cwd: Path | None = None, timeout: float = GUARD
):
    """``python -m granpde ARGS`` as a process of a fresh interpreter:
    (exit status, stdout, stderr); for the tests where the process is the
    point (what happens before the command runs, a crash of the interpreter)."""
    proc = subprocess.run(
        [*GRANPDE, *map(os.fspath, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        env=cli_env(),
    )
    return proc.returncode, proc.stdout, proc.stderr


def start_cli(*args: str, cwd: Path | None = None, **popen) -> subprocess.Popen:
    """``granpde ARGS`` started as a process, its output piped."""
    return subprocess.Popen(
        [*GRANPDE, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd,
        env=cli_env(),
        **popen,
    )


def _signal(proc: subprocess.Popen, sig: int, group: bool) -> None:
    """Send ``sig`` to ``proc``, or to its whole process group (as a terminal's
    Ctrl-C does) if ``group``."""
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)


def wait_for(proc: subprocess.Popen, ready, what: str, *, group=False) -> None:
    """Wait until ``ready()`` holds; fail if the process ends first."""
    deadline = time.monotonic() + GUARD
    while not ready():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"ended (code {proc.returncode}) before {what}:\n{err}")
        if time.monotonic() > deadline:
            _signal(proc, signal.SIGKILL, group)
            pytest.fail(f"no {what} within {GUARD} s")
        time.sleep(0.05)


def interrupt(proc: subprocess.Popen, *, group=False) -> tuple[int, str, str]:
    """SIGINT ``proc`` (or its process group) and wait for it: (exit status,
    stdout, stderr)."""
    _signal(proc, signal.SIGINT, group)
    try:
        out, err = proc.communicate(timeout=GUARD)
    finally:
        if proc.poll() is None:
            _signal(proc, signal.SIGKILL, group)
    return proc.returncode, out, err


def interrupt_when(
    proc: subprocess.Popen, ready, what: str, *, group=False
) -> tuple[int, str, str]:
    """:func:`wait_for` ``ready()``, then :func:`interrupt`: a Ctrl-C at the
    moment the test wants it (exit status, stdout, stderr)."""
    wait_for(proc, ready, what, group=group)
    return interrupt(proc, group=group)


#: the start of the first line of a command that compiles numba kernels
#: (granpde.core.kernel_cache.NOTICE, before its number of seconds):
#: information before the work, printed or not by whether this process or an
#: earlier one filled the cache, so tests of a command's error line skip it
COMPILE_NOTICE = "granpde: " + kernel_cache.NOTICE.partition("{")[0]


def error_lines(err: str) -> list[str]:
    """The non-blank stderr lines of a command but the compiling notice."""
    return [
        line
        for line in err.splitlines()
        if line.strip() and not line.startswith(COMPILE_NOTICE)
    ]


def one_line(err: str, *words: str) -> str:
    """The single stderr line of a failed command, checked for ``words``."""
    assert "Traceback" not in err, err
    lines = error_lines(err)
    assert len(lines) == 1, err
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def write_scene(path: Path, text: str) -> Path:
    """Write a scene file (TOML) and return its path."""
    path.write_text(text)
    return path


def _hold_lock(folder: str, owner: str, ready, done) -> None:
    from granpde.io.lock import FolderLock

    with FolderLock(folder, owner):
        ready.set()
        done.wait(GUARD)


@contextlib.contextmanager
def held_lock(folder: Path, owner: str = "fit"):
    """Another live process holding the lock of ``folder`` (a forked child,
    its ``FolderLock`` taken); yields its pid."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    ready, done = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=_hold_lock, args=(str(folder), owner, ready, done))
    proc.start()
    try:
        assert ready.wait(GUARD), "the lock holder did not start"
        yield proc.pid
    finally:
        done.set()
        proc.join(GUARD)
        if proc.is_alive():
            proc.kill()
            proc.join()


# -- nothing written into the repository ---------------------------------------------
# Tests write under tmp_path. A command run without --out writes into the working
# folder's runs/out/, which in a test run is the repository: the session fails
# if anything new appeared there. Checked once, by the controller of an xdist
# run (its workers share the tree), so it costs two walks of one folder.

#: the folder of the default outputs, relative to the root of the test run
TREE_OUTPUTS = Path("runs", "out")


def tree_outputs(root: Path) -> set[str]:
    """Every path under ``root / TREE_OUTPUTS``, the folder itself included,
    relative to ``root`` (empty if there is no such folder)."""
    folder = root / TREE_OUTPUTS
    if not folder.exists():
        return set()
    return {str(folder.relative_to(root))} | {
        str(p.relative_to(root)) for p in folder.rglob("*")
    }


def _guards_the_tree(config) -> bool:
    return not hasattr(config, "workerinput")  # an xdist worker: its controller does


def pytest_sessionstart(session) -> None:
    if _guards_the_tree(session.config):
        session.config.stash[_TREE_BEFORE] = tree_outputs(session.config.rootpath)
        _fill_the_kernel_cache(session.config)


# -- numba's cache filled once, before the workers start ------------------------------
# With an empty cache (a fresh checkout, or NUMBA_CACHE_DIR an empty folder) every
# process that calls a kernel compiles it: both xdist workers at once, and every
# command the tests start as a process before the cache is written (the signal
# tests run early). The controller compiles them once, the steady solver's and
# the relaxation's parts in two processes at the same time (the workers are not
# running yet: both cores are free); the workers and the commands then load
# them. conftest's pytest_sessionstart runs before xdist's, which starts the
# workers; a look at the cache files (milliseconds, numba not imported) skips
# it when the cache is warm. Measured on the 2 shared cores: the cold suite's
# CPU time 265 -> 237 s (its compilations once instead of in every process).


def _fill_the_kernel_cache(config) -> None:
    todo = kernel_cache.probably_uncached()
    if not todo:
        return
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(
            f"granpde: numba cache empty for {', '.join(todo)}: "
            "compiling the kernels once"
        )
    # processes: the controller stays without numba, and the cache they fill
    # is the one (NUMBA_CACHE_DIR passed on) the workers and commands read
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                "from granpde.studies.warmup import compile_kernels; "
                f"compile_kernels([{part!r}], stream=None, parallel=False)",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=cli_env(),
        )
        for part in todo
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=10 * GUARD)  # a hang, not a timing
        if proc.returncode != 0 and reporter is not None:  # the tests fail too
            reporter.write_line(f"compiling the kernels failed:\n{err}", red=True)


def pytest_sessionfinish(session, exitstatus) -> None:
    before = session.config.stash.get(_TREE_BEFORE, None)
    if before is None:
        return
    new = sorted(tree_outputs(session.config.rootpath) - before)
    if not new:
        return
    shown = ", ".join(new[:10]) + (
        f" and {len(new) - 10} more" if len(new) > 10 else ""
    )
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    message = (
        f"the tests wrote into {session.config.rootpath / TREE_OUTPUTS}: {shown} "
        "(a test must write under tmp_path)"
    )
    if reporter is not None:
        reporter.write("\n")  # after the progress line (xdist leaves it open)
        reporter.write_line(f"ERROR: {message}", red=True, bold=True)
    if session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


_TREE_BEFORE = pytest.StashKey[set]()
