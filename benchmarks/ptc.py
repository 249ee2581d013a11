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

import argparse  # noqa: E402
import sys  # noqa: E402

import _common  # noqa: F401  (first: one thread per library and one core)
import numpy as np  # noqa: E402
from _common import environment, median_time, verdict  # noqa: E402

import granpde  # noqa: E402
from granpde import Params  # noqa: E402
from granpde.studies.cases import CASES, PTC_TARGETS  # noqa: E402

N_CELLS = 256
TOL = 1e-8
#: (largest steps + rejections, largest time ratio ptc / ros2)
TARGETS = PTC_TARGETS


def time_relax(p: Params, method: str, repeats: int, keep: bool = False):
    """Median warm wall time of relax and the last Dataset."""
    return median_time(
        lambda: granpde.relax(
            p, n=N_CELLS, method=method, tol=TOL, keep_trajectory=keep, progress=False
        ),
        repeats,
    )


def state_difference(a, b) -> float:
    """max(max |dphi|, max |dU| / max(max |U|, 1)) of two final states."""
    dphi = np.abs(a.phi.values[-1] - b.phi.values[-1]).max()
    scale = max(float(np.abs(b.U.values[-1]).max()), 1.0)
    dU = np.abs(a.U.values[-1] - b.U.values[-1]).max() / scale
    return float(max(dphi, dU))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args(argv)
    repeats = 3 if args.quick else 9
    print(
        f"# ptc benchmark (n = {N_CELLS}, tol = {TOL:g}, final state only)\n\n"
        f"{environment(repeats)}; ros2 measured in the same run\n"
    )
    print(
        "| case | ptc steps (rej.) | ptc [ms] | ros2 steps (rej.) | ros2 [ms] | "
        "ptc/ros2 | ptc kept traj. [ms] (steps) | max diff to ros2 | "
        "mean phi - N | targets |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    ok_all = True
    for name, p in ((name, CASES[name]) for name in TARGETS):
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
