"""Benchmark of the banded linear algebra of the finite-volume steady system.

Run on purpose (it is not a test)::

    python benchmarks/banded.py            # 7 repetitions
    python benchmarks/banded.py --quick    # 3 repetitions

Warm medians, same run, CPU time of this thread (the machine is shared):

1. The factorisation of B, the Jacobian of the finite-volume steady system
   (J's band with the dense mean row, ``granpde.relaxation.fv_steady``), at n = 256 and
   n = 1500 (3000 unknowns): the banded LU with its bordering step
   (``granpde.relaxation.banded.BorderedBandLU``) against ``scipy.sparse.linalg.splu``
   of the same matrix, factorisation plus one solve, and the largest
   difference of the two solutions. Target: the banded one at least 5x
   faster.
2. ``granpde.stability`` (the default, with its 2n check) against a ptc
   relaxation (``relax(method="ptc", keep_trajectory=False)``) at n = 256,
   for the base case, Fig. 5 (alpha 80, M2 94), G = 10 and S = 3000: the
   same-run ratio, the leading growth rate at n and 2n and how the 2n one
   was found (the attribute ``check_2n``). Target (issue 28): at most 3x.
3. ``granpde.sensitivity`` at n = 256 (all twelve parameters) against the
   same ptc relaxation, and the finite-volume branch of the base case in
   alpha_deg from 20 to 80 (n = 256, growth rates at n = 128): times and
   ratios, printed for the record (their before/after figures cannot be
   same-run; ``docs/performance.md`` has them).

The process is pinned to one core and BLAS/OpenMP/numba threads are set to 1.
"""

from __future__ import annotations

import sys  # noqa: E402

import _common  # noqa: F401  (first: one thread per library and one core)
import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    STABILITY_CASES,
    arguments,
    exit_status,
    median_times,
    verdict,
)
from scipy.sparse.linalg import splu  # noqa: E402

import granpde  # noqa: E402
from granpde.analysis.branch import branch  # noqa: E402
from granpde.analysis.linear_stability import stability  # noqa: E402
from granpde.analysis.sensitivity import sensitivity  # noqa: E402
from granpde.relaxation import discretization as disc  # noqa: E402
from granpde.relaxation import fv_steady as fv  # noqa: E402

#: issue 28: stability with its 2n check at most this times a ptc relaxation
STABILITY_RATIO = 3.0
#: the banded factorisation at least this much faster than SuperLU
FACTOR_SPEEDUP = 5.0


def factor_table(repeats: int) -> bool:
    """Section 1; whether the banded LU meets its target at every size."""
    print("\n## factorisation + one solve of B (CPU, ms)")
    print("| n | unknowns | banded + border | SuperLU | ratio | max rel. diff | 5x |")
    print("|---:|---:|---:|---:|---:|---:|---|")
    ok = []
    p = granpde.Params()
    for n in (256, 1500):
        z = fv.steady_state(p, granpde.RelaxSettings(n=n)).z
        coef = disc.coefficients(p)
        b = np.random.default_rng(0).standard_normal(z.size)
        B = fv.bordered_jacobian(z, coef)
        band = fv.jacobian_band(z, coef)
        _, t_band, x_band = median_times(
            lambda band=band, b=b: fv.SteadyJacobian(band).solve(b), repeats
        )
        _, t_lu, x_lu = median_times(lambda B=B, b=b: splu(B).solve(b), repeats)
        diff = float(np.max(np.abs(x_band - x_lu)) / np.max(np.abs(x_lu)))
        ok.append(t_lu >= FACTOR_SPEEDUP * t_band)
        cells = [str(n), str(z.size), f"{t_band * 1e3:.2f}", f"{t_lu * 1e3:.2f}"]
        cells += [f"{t_lu / t_band:.1f}", f"{diff:.1e}", verdict(ok[-1])]
        print("| " + " | ".join(cells) + " |")
    return all(ok)


def _ptc(p):
    return granpde.relax(p, n=256, method="ptc", keep_trajectory=False, progress=False)


def stability_table(repeats: int) -> bool:
    """Section 2; whether every case meets the ratio target."""
    print("\n## stability (2n check) vs ptc relaxation, n = 256 (CPU, ms)")
    print(
        "| case | stability | ptc | ratio | leading growth rate | at 2n | "
        "2n check | <= 3x |"
    )
    print("|---|---:|---:|---:|---:|---:|---|---|")
    ok = []
    for name, p in STABILITY_CASES.items():
        _, t_st, ds = median_times(lambda p=p: stability(p, n=256), repeats)
        _, t_ptc, _ = median_times(lambda p=p: _ptc(p), repeats)
        ratio = t_st / t_ptc
        ok.append(ratio <= STABILITY_RATIO)
        lead, lead2 = (
            ds.attrs["leading_growth_rate"],
            ds.attrs["leading_growth_rate_2n"],
        )
        cells = [name, f"{t_st * 1e3:.1f}", f"{t_ptc * 1e3:.1f}", f"{ratio:.2f}"]
        cells += [f"{lead:.12f}", f"{lead2:.12f}", ds.attrs["check_2n"]]
        print("| " + " | ".join([*cells, verdict(ok[-1])]) + " |")
    return all(ok)


def record_table(repeats: int) -> None:
    """Section 3: sensitivity and a finite-volume branch, for the record."""
    print("\n## sensitivity and a finite-volume branch (CPU, ms)")
    print("| what | time | ptc relaxation | ratio |")
    print("|---|---:|---:|---:|")
    p = granpde.Params()
    _, t_ptc, _ = median_times(lambda: _ptc(p), repeats)
    _, t_sens, _ = median_times(lambda: sensitivity(p, n=256), repeats)
    print(
        f"| sensitivity, n = 256, 12 parameters | {t_sens * 1e3:.1f} | "
        f"{t_ptc * 1e3:.1f} | {t_sens / t_ptc:.2f} |"
    )
    _, t_br, ds = median_times(
        lambda: branch(p, "alpha_deg", 80.0, method="finite-volume", stability_n=128),
        max(1, repeats // 3),
    )
    print(
        f"| finite-volume branch, alpha 20 -> 80 ({ds.sizes['point']} points, "
        f"growth rates at n = 128) | {t_br * 1e3:.0f} | {t_ptc * 1e3:.1f} | "
        f"{t_br / t_ptc:.1f} |"
    )


def main() -> int:
    _, repeats = arguments(__doc__, 3, 7)
    factor_ok = factor_table(repeats)
    stability_ok = stability_table(repeats)
    record_table(repeats)
    return exit_status(factor_ok and stability_ok)


if __name__ == "__main__":
    sys.exit(main())
