"""Benchmark of ``granpde.branch``: a branch in alpha_deg against independent solves.

Run on purpose (it is not a test)::

    python benchmarks/branch.py            # 5 repetitions
    python benchmarks/branch.py --quick    # 1 repetition
    python benchmarks/branch.py --method finite-volume

The base case's branch in alpha_deg from 20 to 80 (warm medians, same run):

* ``branch(..., stability_n=None)`` (the steady branch alone) and with the
  growth rate at every point (``stability_n=128``);
* independent ``solve_steady(q)`` calls at the branch's own alpha values
  (the default collocation method, and ``method="bvp"`` for reference);
* every point against its independent solve: max |dU| / max U and max |dphi|
  on the branch's profile points.

Targets: at least 10 points; every point within 1e-8 of its independent
solve; the branch at most 0.5x the time of the independent solves. Both
CPU and wall times are printed; the target is judged on CPU time (this
thread's), which on a shared machine does not count the time other
processes held the core.

The process is pinned to one core and BLAS/OpenMP/numba threads are set to 1.
"""

from __future__ import annotations

import sys  # noqa: E402

import _common  # noqa: F401  (first: one thread per library and one core)
import numpy as np  # noqa: E402
from _common import arguments, exit_status, median_times, verdict  # noqa: E402

import granpde  # noqa: E402
from granpde.analysis.branch import branch  # noqa: E402


def main() -> int:
    args, repeats = arguments(__doc__, 1, 5, "method")
    p = granpde.Params()
    w_branch, t_branch, ds = median_times(
        lambda: branch(p, "alpha_deg", 80.0, method=args.method, stability_n=None),
        repeats,
    )
    w_rates, t_rates, _ = median_times(
        lambda: branch(p, "alpha_deg", 80.0, method=args.method, stability_n=128),
        repeats,
    )
    alphas = ds["alpha_deg"].values
    y = ds["y"].values

    def independent():
        return [
            granpde.solve_steady(p.replace(alpha_deg=float(a)), y=y) for a in alphas
        ]

    w_solves, t_solves, refs = median_times(independent, repeats)

    def independent_bvp():
        return [
            granpde.solve_steady(p.replace(alpha_deg=float(a)), method="bvp", y=y)
            for a in alphas
        ]

    w_bvp, t_bvp, _ = median_times(independent_bvp, max(1, repeats // 2))
    dU = [
        float(np.max(np.abs(ds["U"].values[i] - r["U"].values)) / r["U"].max())
        for i, r in enumerate(refs)
    ]
    dphi = [
        float(np.max(np.abs(ds["phi"].values[i] - r["phi"].values)))
        for i, r in enumerate(refs)
    ]
    worst = max(max(dU), max(dphi))
    ratio = t_branch / t_solves
    print(
        f"\nmethod {ds.attrs['method']}, {ds.sizes['point']} points, "
        f"{ds.attrs['fold_count']} folds"
    )
    print("| what | CPU time (ms) | wall time (ms) |")
    print("|---|---:|---:|")
    rows = [
        ("branch, steady states only", t_branch, w_branch),
        ("branch with growth rates (n = 128)", t_rates, w_rates),
        (f"{alphas.size} independent solve_steady calls", t_solves, w_solves),
        (f"{alphas.size} independent solve_steady(method='bvp')", t_bvp, w_bvp),
    ]
    for what, cpu, wall in rows:
        print(f"| {what} | {cpu * 1e3:.1f} | {wall * 1e3:.1f} |")
    print(
        f"branch / independent = {ratio:.3f} CPU, {w_branch / w_solves:.3f} wall "
        f"(target <= 0.5, CPU: {verdict(ratio <= 0.5)})"
    )
    print(f"with growth rates / independent = {t_rates / t_solves:.2f} CPU")
    print(f"branch / independent bvp solves = {t_branch / t_bvp:.3f} CPU")
    print(
        f"max over points: |dU|/max U = {max(dU):.2e}, |dphi| = {max(dphi):.2e} "
        f"(target <= 1e-8: {verdict(worst <= 1e-8)}); points >= 10: "
        f"{verdict(alphas.size >= 10)}"
    )
    return exit_status(ratio <= 0.5 and worst <= 1e-8 and alphas.size >= 10)


if __name__ == "__main__":
    sys.exit(main())
