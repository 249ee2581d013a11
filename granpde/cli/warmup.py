"""Compiling granpde's numba kernels once, before the work that is timed.

numba compiles a kernel at its first call and keeps it in an on-disk cache
(``cache=True``; ``NUMBA_CACHE_DIR`` moves the cache). With an empty cache the
first command compiles for several seconds; every later command loads the
kernels in milliseconds. :func:`compile_kernels` runs tiny problems through
the solver parts a command uses, so that their kernels are compiled (or
loaded) before the solvers' clocks and progress bars start, and prints one
line on stderr when it has to compile. ``granpde warmup`` fills the cache on
purpose (after an install, in a container build).

With a core idle (load average at least one below the cores), a child
process compiles meanwhile: with two parts to compile the relaxation's kernels
while this one compiles the steady solver's, with the steady part alone its
kernels outside the Newton march (:data:`SIDE`, a third of the part's
compilation) while this one compiles the march. The child writes them to the
shared cache, from which this process then loads them.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable
from typing import TextIO

__all__ = [
    "PARTS",
    "SIDE",
    "COMPILE_SECONDS",
    "announce",
    "compile_kernels",
    "free_core",
    "probably_uncached",
    "uncached_parts",
]

#: the solver parts whose kernels are compiled separately: ``steady`` (the
#: collocation solver) and ``relax`` (the relaxation's finite volumes,
#: implicit integrators and banded solvers)
PARTS = ("steady", "relax")

#: CPU seconds to compile each part into an empty cache, for the notice:
#: measured by ``granpde warmup`` on 2026-12-22 (AMD EPYC, 2 cores shared
#: with other jobs, numba 0.68.1, Python 3.11); steady after issue 25's cuts:
#: 7.2-7.6 s CPU in one process (load 2.5)
COMPILE_SECONDS = {"steady": 7, "relax": 7}

#: the modules whose kernels each part compiles
_MODULES = {
    "steady": (
        "granpde.steady.collocation.element",
        "granpde.steady.collocation.kernels",
        "granpde.steady.collocation.march",
        "granpde.steady.collocation.adapt",
        "granpde.steady.bvp",
    ),
    "relax": (
        "granpde.relaxation.discretization",
        "granpde.relaxation.integrators",
        "granpde.relaxation.banded",
        "granpde.relaxation.grid",
        "granpde.relaxation.pde",
    ),
}

#: kernels every call of a part compiles, as (module, kernel): their cache
#: entries say whether the part is compiled
_SENTINELS = {
    "steady": (
        ("granpde.steady.collocation.march", "_newton_kernel"),
        ("granpde.steady.collocation.adapt", "_peak_kernel"),
        ("granpde.steady.collocation.element", "_evaluate"),
    ),
    "relax": (("granpde.relaxation.integrators", "ros2_advance"),),
}

#: the steady part's share a child compiles when the steady part is the only
#: one to compile: its kernels outside the Newton march
#: (:func:`granpde.steady.collocation.adapt.compile_outside_march`: residual,
#: velocity, slopes, interpolation and the mesh features' searches). Measured
#: in a cold ``granpde steady`` (numba's compile events, wall time, 2 shared
#: cores at load 6): 3.6 of 11.6 s of compilation without the model's helpers,
#: which both processes compile; the march's kernels the rest. With the child,
#: this process's CPU for the whole command: 7.1 s against 9.7 s without it
SIDE = "steady-side"

NOTICE = "compiling the solvers once, about {seconds} s; later runs reuse them"


def _check(parts: Iterable[str]) -> tuple[str, ...]:
    parts = tuple(parts)
    bad = [p for p in parts if p not in PARTS]
    if bad:
        msg = f"parts={bad!r}: each part must be one of {PARTS}"
        raise ValueError(msg)
    return parts


def _cached(dispatcher) -> bool | None:
    """Whether numba's cache holds an entry of a kernel for this source (None:
    this numba does not say)."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # numba's cache internals moved: do not guess
        return None


def _source(module: str) -> str:
    """The source file of one of granpde's modules, found without importing
    it (``granpde.steady.collocation`` -> ``.../steady/collocation.py``)."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base = os.path.join(package, *module.split(".")[1:])
    return (
        base + ".py"
        if os.path.exists(base + ".py")
        else os.path.join(base, "__init__.py")
    )


def _cache_folders(source: str) -> list[str]:
    """Where numba may keep the cache of a source file: ``NUMBA_CACHE_DIR``,
    the ``__pycache__`` beside it and the user-wide cache (numba's three file
    locators)."""
    folders = [os.environ.get("NUMBA_CACHE_DIR", "")]
    if not folders[0]:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
        here = os.path.dirname(source)
        folders = [os.path.join(here, "__pycache__"), os.path.join(base, "numba")]
    return [f for f in folders if f and os.path.isdir(f)]


def probably_uncached(parts: Iterable[str] = PARTS) -> tuple[str, ...]:
    """The parts without a cache index file newer than their source, found
    without importing numba (milliseconds): for the notice, which must come
    before the seconds of importing numba, scipy and xarray.

    numba names its index files ``<module>.<kernel>-<line>.py<version>.nbi``;
    the search looks for the sentinel kernels' names in the folders of
    :func:`_cache_folders` (in ``NUMBA_CACHE_DIR`` one level down).
    """
    out = []
    for part in _check(parts):
        if not all(_fresh_index(module, name) for module, name in _SENTINELS[part]):
            out.append(part)
    return tuple(out)


def _fresh_index(module: str, name: str) -> bool:
    """Whether a cache index file of kernel ``name`` of ``module`` is newer
    than the module's source (see :func:`probably_uncached`)."""
    path = _source(module)
    stem = os.path.splitext(os.path.basename(path))[0]
    source = os.path.getmtime(path)
    found = False
    for folder in _cache_folders(path):
        for root, dirs, files in os.walk(folder):
            for f in files:
                if f.startswith(f"{stem}.{name}-") and f.endswith(".nbi"):
                    found |= os.path.getmtime(os.path.join(root, f)) >= source
            if root != folder:
                dirs[:] = []  # numba's folders are one level deep
    return found


#: whether this process has printed the notice (once per process)
_SHOWN = {"notice": False}


def announce(parts: Iterable[str], stream: TextIO | None = sys.stderr) -> bool:
    """Print the compiling notice now if the parts look uncached (see
    :func:`probably_uncached`); returns whether it was printed."""
    todo = probably_uncached(parts)
    if todo:
        _Notice(stream, sum(COMPILE_SECONDS[p] for p in todo)).say()
    return bool(todo)


def uncached_parts(parts: Iterable[str] = PARTS) -> tuple[str, ...]:
    """The parts whose kernels are not in numba's cache yet (to be compiled).

    A part counts as compiled when its main kernels have cache entries for the
    current sources; a numba that does not expose its cache counts as cached,
    and its compilation is then announced when it starts.
    """
    import importlib

    out = []
    for part in _check(parts):
        kernels = [
            getattr(importlib.import_module(module), name)
            for module, name in _SENTINELS[part]
        ]
        if any(_cached(kernel) is False for kernel in kernels):
            out.append(part)
    return tuple(out)


class _Notice:
    """Prints the compiling line once: when asked, or else at the first
    compilation of a granpde kernel (numba's ``numba:compile`` event)."""

    def __init__(self, stream: TextIO | None, seconds: int):
        self.stream, self.seconds = stream, seconds

    def say(self) -> None:
        if _SHOWN["notice"] or self.stream is None:
            return
        _SHOWN["notice"] = True
        print(f"granpde: {NOTICE.format(seconds=self.seconds)}", file=self.stream)
        self.stream.flush()

    def listener(self):
        from numba.core import event

        notice = self

        class _Listener(event.Listener):
            def on_start(self, ev) -> None:
                func = getattr(ev.data.get("dispatcher"), "py_func", None)
                if getattr(func, "__module__", "").startswith("granpde."):
                    notice.say()

            def on_end(self, ev) -> None:
                pass

        return _Listener()


def _exercise(part: str) -> None:
    """Tiny problems that call every kernel of a part with the argument types
    of real runs (milliseconds once compiled)."""
    from ..core.params import Params

    if part == "steady":
        from ..steady.solve import solve_steady

        solve_steady(Params())
    elif part == SIDE:
        from ..steady.collocation.adapt import compile_outside_march

        compile_outside_march(Params())
    else:
        from ..relaxation.run import relax
        from ..settings.specs import RelaxSettings

        # settings passed whole, as the command line passes them
        relax(Params(), RelaxSettings(n=16), progress=False)
        cheap = RelaxSettings(n=16, method="ptc", keep_trajectory=False)
        relax(Params(), cheap, progress=False)


def free_core() -> bool:
    """Whether a core is likely idle (load average at least one below the
    cores): only then does a compiling child save time. On a loaded machine
    it would only add its imports (measured: 29.0 s of CPU against 26.5 s for
    a cold quickstart at load 13, and no shorter wall time)."""
    try:
        load = os.getloadavg()[0]
    except OSError:  # not on every platform
        return False
    cores = os.cpu_count() or 1
    return cores > 1 and load <= cores - 1


def _child(parts: tuple[str, ...]):
    """A process (``subprocess.Popen``) that compiles ``parts`` (of
    :data:`PARTS`, or :data:`SIDE`) into the shared cache."""
    import subprocess

    import granpde

    root = os.path.dirname(os.path.dirname(os.path.abspath(granpde.__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    code = (
        "from granpde.cli.warmup import _exercise; "
        f"[_exercise(part) for part in {parts!r}]"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code],
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def compile_kernels(
    parts: Iterable[str] = PARTS,
    *,
    stream: TextIO | None = sys.stderr,
    parallel: bool = True,
) -> dict:
    """Compile (or load from numba's cache) the kernels of the solver parts.

    Args:
        parts: which of :data:`PARTS` to prepare.
        stream: where the one-line notice goes when something is compiled
            (None: nowhere).
        parallel: with an idle core, compile in a child process meanwhile:
            the relaxation's kernels with two parts to compile, the steady
            part's :data:`SIDE` with that part alone.

    Returns:
        A dict with ``compiled`` (the parts that were not cached) and
        ``seconds`` (wall time of the whole preparation).
    """
    parts = _check(parts)
    start = time.perf_counter()
    announce(parts, stream)  # before the seconds of importing numba
    todo = uncached_parts(parts)
    notice = _Notice(stream, sum(COMPILE_SECONDS[p] for p in todo) or 10)
    if todo:
        notice.say()
    from numba.core import event

    listener = notice.listener()
    event.register("numba:compile", listener)
    child = None
    try:
        helped = todo[1:] or ((SIDE,) if todo == ("steady",) else ())
        if parallel and helped and free_core():
            # the side's kernels are needed after the march's: loaded from
            # the cache when the child is through, compiled here if not yet
            child = _child(helped)
        for part in parts:
            if child is not None and part in todo[1:]:
                child.wait()  # then loaded from the cache the child filled
                child = None
            _exercise(part)
    finally:
        event.unregister("numba:compile", listener)
        if child is not None and child.poll() is None:
            child.terminate()
            child.wait()
    return {"compiled": todo, "seconds": time.perf_counter() - start}
