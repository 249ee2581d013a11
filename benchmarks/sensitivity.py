"""Benchmark of ``granpde.sensitivity``: the collocation method's cost against
the finite-volume method's (issue 27: within 2x).

Run on purpose (it is not a test)::

    python benchmarks/sensitivity.py           # 15 repetitions
    python benchmarks/sensitivity.py --quick   # 5 repetitions

All twelve parameters at n = 256, for the base case, Figure 5 and the dilute
case of issue 27: warm medians of the wall and CPU time of
``sensitivity(p, method=...)`` for both methods in the same run, and their
ratio (CPU, the one to trust on a shared machine). Target: collocation at
most 2x the finite volume on every case (the condition for making it the
default).

The process is pinned to one core and BLAS/OpenMP/numba threads are set to 1.
"""

from __future__ import annotations

import sys

import _common  # noqa: F401  (first: one thread per library and one core)
from _common import arguments, exit_status, median_times, verdict

import granpde
from granpde import Params
from granpde.studies.cases import DILUTE

CASES = {
    "base": Params(),
    "fig5": Params(alpha_deg=80, M2=94),
    "dilute": DILUTE,
}


def main() -> int:
    _, repeats = arguments(__doc__, quick=5, full=15)
    ok = True
    print(
        "| case | finite volume ms (CPU) | collocation ms (CPU) | ratio (CPU) | <= 2x |"
    )
    print("|---|---|---|---|---|")
    for name, p in CASES.items():
        times = {}
        for method in ("finite-volume", "collocation"):
            wall, cpu, _ = median_times(
                lambda p=p, m=method: granpde.sensitivity(p, method=m), repeats
            )
            times[method] = (wall, cpu)
        ratio = times["collocation"][1] / times["finite-volume"][1]
        ok &= ratio <= 2.0
        fv, co = times["finite-volume"], times["collocation"]
        print(
            f"| {name} | {fv[0] * 1e3:.1f} ({fv[1] * 1e3:.1f}) | "
            f"{co[0] * 1e3:.1f} ({co[1] * 1e3:.1f}) | {ratio:.2f} | "
            f"{verdict(ratio <= 2)} |"
        )
    return exit_status(ok)


if __name__ == "__main__":
    sys.exit(main())
