"""Benchmark of the pseudo-transient continuation (``relax(method="ptc")``).

Run on purpose (it is not a test)::

    python benchmarks/ptc.py            # 9 repetitions per case
    python benchmarks/ptc.py --quick    # 3 repetitions

For every figure case (base, Figure 5, Figure 6, alpha = 0 and 90 deg) and the
stiff corners (G = 10, S = 3000) it times ``granpde.relax(p, n=256, tol=1e-8,
keep_trajectory=False)`` with ``method="ptc"`` and, in the same run as the
baseline, ``method="ros2"`` (warm: median after one warm-up). It reports steps
and rejections (every factorisation, all continuation stages), the wall-time
ratio ptc / ros2, the difference of the two final states, mean phi - N, and
PASS/FAIL against the targets: figure cases <= 60 factorisations and
<= 0.15x ros2, stiff corners <= 150 and <= 0.3x. It also times ptc with the
trajectory kept (frames at geometric times), for information.

The process is pinned to one core and BLAS/OpenMP/numba threads are set to 1.
"""

from __future__ import annotations

import os

for _var in (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
):
    os.environ[_var] = "1"
if hasattr(os, "sched_setaffinity"):
    try:
        os.sched_setaffinity(0, {1})
    except OSError:  # core 1 not available to this process
        pass

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import granpde  # noqa: E402
from granpde import Params  # noqa: E402

N_CELLS = 256
TOL = 1e-8
FIGURE_CASES = {
    "fig2 base": Params(),
    "fig5 c=100 a=80": Params(M2=94.0, alpha_deg=80.0),
    "fig6 B31=0.5 B32=1 a=80": Params(B31=0.5, B32=1.0, alpha_deg=80.0),
    "alpha = 0": Params(alpha_deg=0.0),
    "alpha = 90": Params(alpha_deg=90.0),
}
STIFF_CASES = {"G = 10": Params(G=10.0), "S = 3000": Params(S=3000.0)}
#: (largest steps + rejections, largest time ratio ptc / ros2)
TARGETS = {
    **dict.fromkeys(FIGURE_CASES, (60, 0.15)),
    **dict.fromkeys(STIFF_CASES, (150, 0.3)),
}


def time_relax(p: Params, method: str, repeats: int, keep: bool = False):
    """Median warm wall time of relax and the last Dataset."""

    def run():
        return granpde.relax(
            p, n=N_CELLS, method=method, tol=TOL, keep_trajectory=keep, progress=False
        )

    ds = run()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        ds = run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), ds


def state_difference(a, b) -> float:
    """max(max |dphi|, max |dU| / max(max |U|, 1)) of two final states."""
    dphi = np.abs(a.phi.values[-1] - b.phi.values[-1]).max()
    scale = max(float(np.abs(b.U.values[-1]).max()), 1.0)
    dU = np.abs(a.U.values[-1] - b.U.values[-1]).max() / scale
    return float(max(dphi, dU))


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args(argv)
    repeats = 3 if args.quick else 9
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    print(
        f"# ptc benchmark (n = {N_CELLS}, tol = {TOL:g}, final state only)\n\n"
        f"granpde {granpde.__version__}, python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.machine()}, affinity {cores}; "
        f"medians of {repeats} warm runs; ros2 measured in the same run\n"
    )
    print(
        "| case | ptc steps (rej.) | ptc [ms] | ros2 steps (rej.) | ros2 [ms] | "
        "ptc/ros2 | ptc kept traj. [ms] (steps) | max diff to ros2 | "
        "mean phi - N | targets |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    ok_all = True
    for name, p in {**FIGURE_CASES, **STIFF_CASES}.items():
        t_ptc, ptc = time_relax(p, "ptc", repeats)
        t_ros2, ros2 = time_relax(p, "ros2", repeats)
        t_kept, kept = time_relax(p, "ptc", repeats, keep=True)
        count = ptc.attrs["steps"] + ptc.attrs["rejected_steps"]
        ratio = t_ptc / t_ros2
        max_count, max_ratio = TARGETS[name]
        ok = count <= max_count and ratio <= max_ratio
        ok_all &= ok
        drift = abs(float(ptc.phi.values[-1].mean()) - p.N) / p.N
        print(
            f"| {name} | {ptc.attrs['steps']} ({ptc.attrs['rejected_steps']}) | "
            f"{1e3 * t_ptc:.2f} | {ros2.attrs['steps']} "
            f"({ros2.attrs['rejected_steps']}) | {1e3 * t_ros2:.1f} | "
            f"{ratio:.3f} | {1e3 * t_kept:.2f} ({kept.attrs['steps']} + "
            f"{kept.attrs['rejected_steps']}) | {state_difference(ptc, ros2):.1e} | "
            f"{drift:.1e} | <= {max_count}, <= {max_ratio:g}x: {verdict(ok)} |",
            flush=True,
        )
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
