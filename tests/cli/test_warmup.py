"""Compiling the kernels before the timed work (granpde.cli.warmup, granpde warmup)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

import granpde
from granpde.cli import main, warmup


def run_with_cache(code: str, cache: Path) -> subprocess.CompletedProcess:
    """``python -c code`` in a fresh interpreter whose numba cache is the
    folder ``cache``, its output captured as text."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True
    )


def test_an_empty_cache_is_seen_without_importing_numba(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert warmup.probably_uncached() == ("steady", "relax")
    code = (
        "import sys; from granpde.cli.warmup import probably_uncached; "
        "probably_uncached(); print('numba' in sys.modules)"
    )
    out = run_with_cache(code, tmp_path)
    assert out.stdout.strip() == "False", out.stderr


def test_index_files_newer_than_the_source_count_as_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    sub = tmp_path / "granpde_0123abcd"  # numba's folder per source folder
    sub.mkdir()
    stems = {"march": "_newton_kernel", "adapt": "_peak_kernel"}
    stems["element"] = "_evaluate"
    for stem, name in stems.items():
        (sub / f"{stem}.{name}-594.py311.nbi").write_bytes(b"")
    assert warmup.probably_uncached() == ("relax",)
    # an index older than its source is stale: numba compiles again
    src = min(
        Path(warmup._source(f"granpde.steady.collocation.{stem}")).stat().st_mtime
        for stem in stems
    )
    for f in sub.iterdir():
        os.utime(f, (src - 10, src - 10))
    assert warmup.probably_uncached(["steady"]) == ("steady",)


def test_announce_prints_the_notice_once(tmp_path):
    code = (
        "import sys; from granpde.cli.warmup import announce; "
        "print(announce(['steady'], sys.stderr), announce(PARTS := ['relax']))"
    )
    out = run_with_cache(code, tmp_path)
    assert out.stdout.split() == ["True", "True"]  # both parts are uncached
    seconds = warmup.COMPILE_SECONDS["steady"]
    assert out.stderr == (
        f"granpde: compiling the solvers once, about {seconds} s; "
        "later runs reuse them\n"
    )


def test_compiled_parts_are_reported_cached_and_quiet(capsys):
    """In the suite's own cache: compiled once, then numba holds every
    sentinel kernel and the preparation is a few milliseconds of tiny solves."""
    warmup.compile_kernels(stream=None)
    assert warmup.uncached_parts() == ()
    result = warmup.compile_kernels()
    assert result["compiled"] == ()
    assert capsys.readouterr().err == ""
    # the tiny problems, once compiled: measured 0.03 s warm on 2 shared
    # cores; 5 s would mean that something compiled
    assert result["seconds"] < 5


def test_unknown_part_is_refused():
    with pytest.raises(ValueError, match="'bvp'"):
        warmup.compile_kernels(["bvp"])


def test_warmup_command(capsys):
    assert main(["warmup"]) == 0
    assert "compiled nothing (all cached)" in capsys.readouterr().out


@pytest.mark.slow
def test_first_run_says_it_compiles_within_two_seconds(tmp_path):
    """A fresh cache: the notice is the first line, before the imports; the
    steady solver's printed time is its own (the kernels compiled first)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env["PYTHONPATH"] = str(Path(granpde.__file__).parents[1])
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "granpde", "steady"],
        env=env,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    first = proc.stderr.readline()
    seen = time.perf_counter() - start
    out, err = proc.communicate(timeout=600)
    assert first.startswith("granpde: compiling the solvers once"), first + err
    # measured 0.8 s on 2 cores under a load of 6 (python start 0.1 s, the
    # CLI's light imports 0.5 s); 2 s is the promise
    assert seen < 2.0, seen
    assert proc.returncode == 0, err
    line = next(x for x in out.splitlines() if x.startswith("steady:"))
    # the solve itself: measured 2-40 ms warm; compilation would be seconds
    assert float(line.split("time=")[1].split()[0]) < 2000, line


def test_the_child_compiles_only_with_an_idle_core(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.4, 0.4, 0.4))
    assert warmup.free_core()
    monkeypatch.setattr(os, "getloadavg", lambda: (1.6, 1.0, 1.0))
    assert not warmup.free_core()
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert not warmup.free_core()


#: a cold default solve in a process of its own: the granpde functions numba
#: compiles there (kernels and the model's helpers), by module
_COMPILED = (
    "import collections, json; from numba.core import event\n"
    "seen = collections.Counter()\n"
    "class L(event.Listener):\n"
    "    def on_start(self, ev):\n"
    "        f = getattr(ev.data.get('dispatcher'), 'py_func', None)\n"
    "        m = getattr(f, '__module__', '')\n"
    "        if m.startswith('granpde.'): seen[m.rsplit('.', 1)[1]] += 1\n"
    "    def on_end(self, ev): pass\n"
    "event.register('numba:compile', L())\n"
    "from granpde import solve_steady; solve_steady()\n"
    "print(json.dumps(seen))\n"
)


def _compiled_by_a_solve(cache: Path) -> dict:
    import json

    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env["PYTHONPATH"] = str(Path(granpde.__file__).parents[1])
    out = subprocess.run(
        [sys.executable, "-c", _COMPILED], env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


@pytest.mark.slow
def test_the_side_leaves_the_newton_march_to_this_process(tmp_path):
    """The steady part's side (compiled by the child with an idle core) holds
    every kernel a solve needs outside the march: after it, a solve compiles
    nothing of element or adapt, and six kernels fewer than a cold one."""
    cold = _compiled_by_a_solve(tmp_path / "cold")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "side")}
    env["PYTHONPATH"] = str(Path(granpde.__file__).parents[1])
    code = SIDE_CODE
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    after = _compiled_by_a_solve(tmp_path / "side")
    # measured: cold 17 (element 1, adapt 1, kernels 8 with the march's
    # called helpers, march 2, model 5: shear_function twice), after the
    # side 11 (the six kernels of kernels, element and adapt outside it)
    assert "element" not in after and "adapt" not in after, after
    assert sum(after.values()) <= sum(cold.values()) - 6, (cold, after)


#: what the child runs for the side
SIDE_CODE = (
    "from granpde.steady.collocation.adapt import compile_outside_march; "
    "from granpde import Params; compile_outside_march(Params())"
)
