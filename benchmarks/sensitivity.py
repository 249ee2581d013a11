"""Benchmark of ``granpde.sensitivity``: the default (collocation) against the
default of d2b46ae, the tree at which issue 27 was filed (target: within 2x).

Run on purpose (it is not a test)::

    python benchmarks/sensitivity.py                       # 15 repetitions
    python benchmarks/sensitivity.py --quick               # 5 repetitions
    python benchmarks/sensitivity.py --baseline /path/to/old/checkout

All twelve parameters at n = 256, for the base case, Figure 5, Figure 6 and
the dilute case of issue 27: the whole ``sensitivity(p)`` call (its steady
solve included), warm. The baseline is d2b46ae's ``granpde.sensitivity(p)``
(the finite-volume method, then the only one), run in a subprocess on that
tree (``--baseline``, or extracted here with ``git archive d2b46ae``); one
call of each in turn, the baseline and today's default and finite-volume
methods interleaved, repeated, medians of the wall and CPU times. The ratio
is of CPU times (the one to trust on a shared machine). Where the old tree
cannot be had (no git history), the default is compared with today's
finite-volume method instead, and the table says so.

The process is pinned to one core and BLAS/OpenMP/numba threads are set to 1
(the subprocess inherits both).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401  (first: one thread per library and one core)
from _common import arguments, exit_status, verdict

import granpde
from granpde import Params
from granpde.studies.cases import DILUTE, FIGURE_CASES

#: the tree at which issue 27 was filed
BASELINE_COMMIT = "d2b46ae"

CASES = {
    "base": FIGURE_CASES["fig2"],
    "fig5": FIGURE_CASES["fig5"],
    "fig6": FIGURE_CASES["fig6"],
    "dilute": DILUTE,
}

#: the baseline's worker: reads one JSON parameter dict a line, answers
#: "wall cpu" of one warm ``granpde.sensitivity(p)`` (the call before it warms)
WORKER = """
import json, sys, time
import granpde
print("ready", granpde.__file__, flush=True)
for line in sys.stdin:
    p = granpde.Params(**json.loads(line))
    granpde.sensitivity(p)
    t, c = time.perf_counter(), time.thread_time()
    granpde.sensitivity(p)
    print(time.perf_counter() - t, time.thread_time() - c, flush=True)
"""


def _extract_baseline(folder: Path) -> Path | None:
    """d2b46ae's tree in ``folder`` by ``git archive`` (None: not available)."""
    root = Path(__file__).resolve().parent.parent
    try:
        tar = subprocess.run(
            ["git", "-C", str(root), "archive", BASELINE_COMMIT, "granpde"],
            capture_output=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    archive = folder / "baseline.tar"
    archive.write_bytes(tar)
    with tarfile.open(archive) as t:
        t.extractall(folder, filter="data")
    return folder


class Baseline:
    """The baseline tree's ``granpde.sensitivity`` in a subprocess."""

    def __init__(self, tree: Path):
        env = dict(os.environ, PYTHONPATH=str(tree))
        self.proc = subprocess.Popen(
            [sys.executable, "-c", WORKER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=tree,
        )
        line = self.proc.stdout.readline().split()
        if not line or line[0] != "ready" or not line[1].startswith(str(tree)):
            self.close()
            msg = f"the baseline in {tree} did not start ({line})"
            raise RuntimeError(msg)

    def time(self, p: Params) -> tuple[float, float]:
        self.proc.stdin.write(json.dumps(p.as_dict()) + "\n")
        self.proc.stdin.flush()
        wall, cpu = map(float, self.proc.stdout.readline().split())
        return wall, cpu

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def _time_here(p: Params, method: str) -> tuple[float, float]:
    granpde.sensitivity(p, method=method)  # warm, as the baseline's worker
    t, c = time.perf_counter(), time.thread_time()
    granpde.sensitivity(p, method=method)
    return time.perf_counter() - t, time.thread_time() - c


def main() -> int:
    args, repeats = arguments(
        __doc__,
        quick=5,
        full=15,
        baseline={
            "default": None,
            "help": f"a checkout of {BASELINE_COMMIT} (default: extracted from "
            "this repository's history with git archive)",
        },
    )
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(args.baseline) if args.baseline else _extract_baseline(Path(tmp))
        baseline = None
        if tree is not None:
            try:
                baseline = Baseline(tree)
            except (OSError, RuntimeError) as err:
                print(f"baseline unavailable: {err}")
        if baseline is None:
            print(
                f"NOTE: {BASELINE_COMMIT} could not be had: the default is "
                "compared with today's finite-volume method instead"
            )
        try:
            return _table(baseline, repeats)
        finally:
            if baseline is not None:
                baseline.close()


def _table(baseline: Baseline | None, repeats: int) -> int:
    label = f"{BASELINE_COMMIT} default" if baseline else "finite volume (today)"
    times: dict = {}
    loads = []
    for _ in range(repeats):
        for name, p in CASES.items():
            row = times.setdefault(name, {"base": [], "co": [], "fv": []})
            if baseline is not None:
                row["base"].append(baseline.time(p))
            row["co"].append(_time_here(p, "collocation"))
            row["fv"].append(_time_here(p, "finite-volume"))
        loads.append(os.getloadavg()[0])
    print(f"load (1 min) {min(loads):.1f}-{max(loads):.1f}, interleaved, medians")
    print(
        f"| case | {label} ms (CPU) | default ms (CPU) | ratio (CPU) | <= 2x | "
        "finite volume ms (CPU) |"
    )
    print("|---|---|---|---|---|---|")
    ok = True
    for name, row in times.items():
        med = {
            k: tuple(statistics.median(x[i] for x in v) * 1e3 for i in (0, 1))
            for k, v in row.items()
            if v
        }
        ref = med["base"] if baseline is not None else med["fv"]
        ratio = med["co"][1] / ref[1]
        ok &= ratio <= 2.0
        print(
            f"| {name} | {ref[0]:.1f} ({ref[1]:.1f}) | {med['co'][0]:.1f} "
            f"({med['co'][1]:.1f}) | {ratio:.2f} | {verdict(ratio <= 2)} | "
            f"{med['fv'][0]:.1f} ({med['fv'][1]:.1f}) |"
        )
    return exit_status(ok)


if __name__ == "__main__":
    sys.exit(main())
