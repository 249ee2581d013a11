"""Set-up and helpers shared by the benchmark scripts: import it first.

Importing this module sets the BLAS, OpenMP and numba thread counts to 1 (before
numpy or numba is imported) and pins the process to one core, so that timings
are comparable between machines and runs; subprocesses inherit both. A process
already restricted to one core (``taskset -c 1 python benchmarks/...``) stays on
that core, otherwise it is pinned to the lowest core it may use.

The timing and error helpers are those of ``granpde bench``
(:mod:`granpde.studies.bench`), re-exported here so that every measurement is made the
same way.
"""

from __future__ import annotations

import os

THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)
for _var in THREAD_VARIABLES:
    os.environ[_var] = "1"


def pin_to_one_core() -> str:
    """Restrict this process to one core; returns which (or ``"no"``)."""
    if not hasattr(os, "sched_setaffinity"):
        return "no"
    core = min(os.sched_getaffinity(0))
    try:
        os.sched_setaffinity(0, {core})
    except OSError:  # the core is not available to this process
        return "no"
    return f"core {core}"


#: the core this process runs on, e.g. ``"core 1"``, or ``"no"``
PINNED = pin_to_one_core()

# after the thread set-up: these import numpy and numba
import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402

import granpde  # noqa: E402
from granpde.core.norms import profile_error  # noqa: E402
from granpde.studies.bench import error_against, median_time  # noqa: E402

__all__ = [
    "PINNED",
    "OPTIONS",
    "STABILITY_CASES",
    "arguments",
    "environment",
    "error_against",
    "median_time",
    "median_times",
    "profile_error",
    "verdict",
]


#: the benchmarks' own options, by name (argparse keywords; ``help`` is what
#: ``--help`` prints): a script names the ones it takes in :func:`arguments`
OPTIONS = {
    "method": {
        "default": "auto",
        "help": "the steady discretisation, granpde.branch's method: auto "
        "(the default), collocation or finite-volume",
    },
    "relax_dt": {
        "action": "store_true",
        "help": "also part 3: ros2 and ptc started from dt = 0.01, 0.1 and 1 tau "
        "(tau = 1 / |leading growth rate|) against the default dt (about a minute)",
    },
}

#: the cases of the stability timings (benchmarks/stability.py, banded.py)
STABILITY_CASES = {
    "base": granpde.Params(),
    "Fig. 5 (alpha 80, M2 94)": granpde.Params(alpha_deg=80, M2=94),
    "G = 10": granpde.Params(G=10),
    "S = 3000": granpde.Params(S=3000),
}


def environment(repeats: int) -> str:
    """One line naming the versions, the machine, the pinning and the repeats."""
    return (
        f"granpde {granpde.__version__}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, python {platform.python_version()}, "
        f"{platform.machine()}, pinned: {PINNED}, median of {repeats} warm runs"
    )


def verdict(ok: bool) -> str:
    """A target's table cell."""
    return "PASS" if ok else "FAIL"


def median_times(fn, repeats: int):
    """Median wall and CPU (this thread's) times of ``repeats`` warm calls of
    ``fn``, and its last result; one call before them warms up.

    On a shared machine the wall time of a call includes the time other
    processes held the core (preemption: about 4 ms slices, at random), the
    CPU time does not; a ratio of two CPU times is the one to trust there.

    Returns:
        (median wall seconds, median CPU seconds, the last result).
    """
    if repeats < 1:
        msg = f"repeats must be at least 1, got {repeats}"
        raise ValueError(msg)
    result = fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.thread_time()
        result = fn()
        cpu.append(time.thread_time() - c)
        wall.append(time.perf_counter() - t)
    return statistics.median(wall), statistics.median(cpu), result


def exit_status(ok: bool) -> int:
    """A benchmark's exit status: 0 when every target is met, else 1."""
    return 0 if ok else 1


def arguments(doc: str, quick: int, full: int, *names: str, **options: dict):
    """A benchmark's command line: ``--quick``, the options ``names`` of
    :data:`OPTIONS` and ``options`` (option name without its dashes ->
    keywords of ``add_argument``, ``help`` among them: ``--help`` explains
    every flag). Prints the :func:`environment` line.

    Returns:
        (the parsed arguments, the repeats: ``quick`` with ``--quick``, else
        ``full``).

    Raises:
        ValueError: an option without a ``help`` text.
        KeyError: a name that is not one of :data:`OPTIONS`.
    """
    options = {**{name: OPTIONS[name] for name in names}, **options}
    silent = [name for name, kw in options.items() if not kw.get("help")]
    if silent:
        msg = f"benchmark option(s) {', '.join(silent)} need a help text (help=...)"
        raise ValueError(msg)
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"fewer repetitions: {quick} warm run(s) per timing instead of {full}",
    )
    for name, kw in options.items():
        ap.add_argument("--" + name.replace("_", "-"), **kw)
    args = ap.parse_args()
    repeats = quick if args.quick else full
    print(environment(repeats))
    return args, repeats
