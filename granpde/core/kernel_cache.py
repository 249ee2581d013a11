"""What numba's cache holds of granpde's kernels, found without importing
numba, and the one line that says they are being compiled.

numba compiles a kernel at its first call and keeps it in an on-disk cache
(``cache=True``; ``NUMBA_CACHE_DIR`` moves the cache). With an empty cache the
first command compiles for several seconds; every later command loads the
kernels in milliseconds. :func:`probably_uncached` and :func:`announce` look
at the cache's files only (milliseconds), so that the notice comes before the
seconds of importing numba, scipy and xarray; the compiling itself is
:func:`granpde.studies.warmup.compile_kernels`, which the command line and
:func:`granpde.run_scene` call before their timed work.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from typing import TextIO

__all__ = [
    "PARTS",
    "COMPILE_SECONDS",
    "NOTICE",
    "announce",
    "free_core",
    "probably_uncached",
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
    for folder in _cache_folders(path):
        for root, dirs, files in os.walk(folder):
            for f in files:
                if (
                    f.startswith(f"{stem}.{name}-")
                    and f.endswith(".nbi")
                    and os.path.getmtime(os.path.join(root, f)) >= source
                ):
                    return True
            if root != folder:
                dirs[:] = []  # numba's folders are one level deep
    return False


#: whether this process has printed the notice (once per process)
_SHOWN = {"notice": False}


def announce(parts: Iterable[str], stream: TextIO | None = sys.stderr) -> bool:
    """Print the compiling notice now if the parts look uncached (see
    :func:`probably_uncached`); returns whether it was printed."""
    todo = probably_uncached(parts)
    if todo:
        _Notice(stream, sum(COMPILE_SECONDS[p] for p in todo)).say()
    return bool(todo)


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
