"""Benchmark of ``granpde stress``: the steady solver's time against the
relaxation's on the whole stress map (issue 28's first target).

Run on purpose (it is not a test)::

    python benchmarks/stress.py              # 3 runs of the 213 cases
    python benchmarks/stress.py --repeats 5
    python benchmarks/stress.py --quick      # the 78-case sample

Each run is :func:`granpde.studies.stress.run_stress` as the command runs it
(two worker processes, each loading the kernels before its first timed
case), into a temporary folder. Per run: the steady solves summed, the
relaxations summed (each solver's own ``wall_time``, both measured in the
same run on the same cases), their ratio and the slowest steady case; then
the medians over the runs against the targets: the steady solves at most 2x
the relaxations, no steady case above 1 s. The exit status is 1 when a
median misses its target.

Unlike the other scripts this one is not pinned to one core: the command
runs two workers, and so does the benchmark (the ratio is a same-run ratio;
the absolute times depend on the load, which is printed).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

#: the targets: steady / relaxation summed, and the slowest steady case (s)
RATIO_TARGET = 2.0
SLOWEST_TARGET = 1.0


def one_run(quick: bool) -> dict:
    """One ``granpde stress`` run; its :func:`solve_times` and wall time."""
    from granpde.studies.stress import run_stress, solve_times

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the map's warnings are its outcomes
        start = time.perf_counter()
        rows = run_stress(Path(tmp) / "stress", quick=quick, echo=False)
        wall = time.perf_counter() - start
    return {**solve_times(rows), "wall": wall, "cases": len(rows)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="the 78-case sample")
    ap.add_argument("--repeats", type=int, default=3, help="runs of the whole map")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats={args.repeats}: at least 1 run")
    from granpde.studies.stress import LEVELS

    print(f"load average {', '.join(f'{v:.1f}' for v in os.getloadavg())}")
    runs = []
    for i in range(args.repeats):
        r = one_run(args.quick)
        runs.append(r)
        case = ", ".join(f"{k}={r['row'][k]:g}" for k in LEVELS)
        print(
            f"run {i + 1}: {r['cases']} cases in {r['wall']:.1f} s; steady "
            f"{r['steady']:.2f} s, relax {r['relax']:.2f} s, ratio "
            f"{r['ratio']:.2f}; slowest steady {r['slowest']:.2f} s ({case}, "
            f"{r['row']['steady_status']})",
            flush=True,
        )
    ratio = statistics.median(r["ratio"] for r in runs)
    slowest = statistics.median(r["slowest"] for r in runs)
    ok_ratio, ok_slowest = ratio <= RATIO_TARGET, slowest <= SLOWEST_TARGET
    print(
        f"median ratio {ratio:.2f} (target <= {RATIO_TARGET:g}): "
        f"{'met' if ok_ratio else 'MISSED'}"
    )
    print(
        f"median slowest steady case {slowest:.2f} s (target <= "
        f"{SLOWEST_TARGET:g} s): {'met' if ok_slowest else 'MISSED'}"
    )
    print(f"load average {', '.join(f'{v:.1f}' for v in os.getloadavg())}")
    return 0 if ok_ratio and ok_slowest else 1


if __name__ == "__main__":
    sys.exit(main())
