"""Compiling granpde's numba kernels once, before the work that is timed.

:func:`compile_kernels` runs tiny problems through the solver parts a piece
of work uses, so that their kernels are compiled (or loaded from numba's
cache) before the solvers' clocks and progress bars start, and prints one
line on stderr when it has to compile (:mod:`granpde.core.kernel_cache`, which
finds the cache without importing numba). The command line calls it before
its timed work, :func:`granpde.run_scene` likewise (so that the times of a
scene's table are the solvers' own from Python too), and ``granpde warmup``
fills the cache on purpose (after an install, in a container build). A part
prepared once in a process is not exercised again there.

With a core idle (load average at least one below the cores), a child
process compiles meanwhile: with two parts to compile the relaxation's kernels
while this one compiles the steady solver's, with the steady part alone its
kernels outside the Newton march (:data:`SIDE`, a third of the part's
compilation) while this one compiles the march. The child writes them to the
shared cache, from which this process then loads them.
"""

from __future__ import annotations

import importlib
import os
import sys
import time
from collections.abc import Iterable
from typing import TextIO

from ..core.kernel_cache import (
    _SENTINELS,
    COMPILE_SECONDS,
    PARTS,
    _cached,
    _check,
    _Notice,
    announce,
    free_core,
)
from ..core.params import Params
from ..relaxation.run import relax
from ..settings.relax import RelaxSettings
from ..steady.collocation.adapt import compile_outside_march
from ..steady.solve import solve_steady

__all__ = ["SIDE", "compile_kernels", "uncached_parts"]

#: the parts whose kernels this process has compiled or loaded: numba keeps
#: them for the process's life, so they are not exercised again
_READY: set[str] = set()


def uncached_parts(parts: Iterable[str] = PARTS) -> tuple[str, ...]:
    """The parts whose kernels are not in numba's cache yet (to be compiled).

    A part counts as compiled when its main kernels have cache entries for the
    current sources; a numba that does not expose its cache counts as cached,
    and its compilation is then announced when it starts.
    """
    out = []
    for part in _check(parts):
        kernels = [
            getattr(importlib.import_module(module), name)
            for module, name in _SENTINELS[part]
        ]
        if any(_cached(kernel) is False for kernel in kernels):
            out.append(part)
    return tuple(out)


#: the steady part's share a child compiles when the steady part is the only
#: one to compile: its kernels outside the Newton march
#: (:func:`granpde.steady.collocation.adapt.compile_outside_march`: residual,
#: velocity, slopes, interpolation and the mesh features' searches). Measured
#: in a cold ``granpde steady`` (numba's compile events, wall time, 2 shared
#: cores at load 6): 3.6 of 11.6 s of compilation without the model's helpers,
#: which both processes compile; the march's kernels the rest. With the child,
#: this process's CPU for the whole command: 7.1 s against 9.7 s without it
SIDE = "steady-side"


def _exercise(part: str) -> None:
    """Tiny problems that call every kernel of a part with the argument types
    of real runs (milliseconds once compiled)."""
    if part == "steady":
        solve_steady(Params())
    elif part == SIDE:
        compile_outside_march(Params())
    else:
        # settings passed whole, as the command line passes them
        relax(Params(), RelaxSettings(n=16), progress=False)
        cheap = RelaxSettings(n=16, method="ptc", keep_trajectory=False)
        relax(Params(), cheap, progress=False)


def _child(parts: tuple[str, ...]):
    """A process (``subprocess.Popen``) that compiles ``parts`` (of
    :data:`PARTS`, or :data:`SIDE`) into the shared cache."""
    import subprocess

    # the folder holding this granpde (granpde/studies/warmup.py, two up)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    code = (
        "from granpde.studies.warmup import _exercise; "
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
        ``seconds`` (wall time of the whole preparation; microseconds for
        parts this process has prepared before).

    Raises:
        ValueError: a part not in :data:`PARTS`.
    """
    parts = _check(parts)
    start = time.perf_counter()
    announce(parts, stream)  # from the cache's files (the CLI's came earlier)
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
            if part not in _READY:
                _exercise(part)
                _READY.add(part)
    finally:
        event.unregister("numba:compile", listener)
        if child is not None and child.poll() is None:
            child.terminate()
            child.wait()
    return {"compiled": todo, "seconds": time.perf_counter() - start}
