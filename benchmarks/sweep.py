"""Benchmark: a 200-case sweep (both solvers), serial against LocalCluster(2).

Run on purpose (it is not a test)::

    python benchmarks/sweep.py           # 200 cases: alpha (5) x G (4) x N (10)
    python benchmarks/sweep.py --quick   # 40 cases

Serial is ``granpde.sweep(..., executor=Executor("synchronous"))`` in this
process, after a warm-up (kernels compiled), with the sweep's default
relaxation (ptc: only the final state is kept) and, as the baseline measured in
the same run, with ``method="ros2"``. The cluster time includes its workers'
warm-up; the cluster start is reported apart. Throughput is cases per second
of wall time.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from granpde import RelaxSettings
from granpde.studies.executor import Executor
from granpde.studies.sweeps import sweep


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="a smaller grid: 40 cases instead of 200"
    )
    parser.add_argument("--n", type=int, default=256, help="relaxation cells")
    args = parser.parse_args(argv)
    grid = {
        "alpha_deg": [10.0, 20.0, 45.0, 60.0, 80.0],
        "G": [0.5, 1.0, 2.5, 5.0],
        "N": list(np.round(np.linspace(0.2, 0.5, 2 if args.quick else 10), 4)),
    }
    cases = int(np.prod([len(v) for v in grid.values()]))
    sync = Executor("synchronous", progress=False)
    relax = RelaxSettings(n=args.n)  # no method: ptc in a sweep
    ros2 = RelaxSettings(n=args.n, method="ros2")
    sweep(grid={"alpha_deg": [20.0]}, relax=relax, executor=sync)  # warm-up
    sweep(grid={"alpha_deg": [20.0]}, relax=ros2, executor=sync)

    t = time.perf_counter()
    serial = sweep(grid=grid, relax=relax, executor=sync)
    t_serial = time.perf_counter() - t
    t = time.perf_counter()
    sweep(grid=grid, relax=ros2, executor=sync)
    t_ros2 = time.perf_counter() - t

    from distributed import Client, LocalCluster

    t = time.perf_counter()
    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        host="127.0.0.1",
    )
    client = Client(cluster)
    t_start = time.perf_counter() - t
    t = time.perf_counter()
    parallel = sweep(grid=grid, relax=relax, executor=Executor(client, progress=False))
    t_parallel = time.perf_counter() - t
    client.close()
    cluster.close()

    same = all(
        np.array_equal(serial[v].values, parallel[v].values)
        for v in serial.data_vars
        if not v.endswith("_time")
    )
    ok = int((parallel.steady_status == "converged").sum()) + int(
        (parallel.relax_status == "converged").sum()
    )
    print(
        f"{cases} cases (steady + relax n={args.n}), results identical: {same}, "
        f"{ok}/{2 * cases} solver runs converged\n"
    )
    print("| run | wall time [s] | cases/s | speed-up |")
    print("| --- | --- | --- | --- |")
    print(
        f"| baseline: serial, relax method ros2 | {t_ros2:.2f} | "
        f"{cases / t_ros2:.1f} | {t_serial / t_ros2:.2f} |"
    )
    print(f"| serial (one process) | {t_serial:.2f} | {cases / t_serial:.1f} | 1.00 |")
    print(
        f"| LocalCluster(2), sweep only | {t_parallel:.2f} | "
        f"{cases / t_parallel:.1f} | {t_serial / t_parallel:.2f} |"
    )
    total = t_parallel + t_start
    print(
        f"| LocalCluster(2), incl. {t_start:.1f} s cluster start | {total:.2f} | "
        f"{cases / total:.1f} | {t_serial / total:.2f} |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
