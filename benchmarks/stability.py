"""Benchmark of ``granpde.stability``: its cost and its check against the relaxation.

Run on purpose (it is not a test)::

    python benchmarks/stability.py            # 9 repetitions
    python benchmarks/stability.py --quick    # 3 repetitions, n = 64 decay only
    python benchmarks/stability.py --relax-dt # also 3. (about a minute)

1. Cost at n = 256, base case (warm medians, same run): the eigen-solve alone
   (shift-invert ``eigs`` at sigma = 0 on the mass-constrained bordered
   operator, 6 modes, with the left eigenvectors of the pseudo-time share)
   against a dense eigen-decomposition of the same 511 x 511 Jacobian
   (``scipy.linalg.eig``), and the whole ``stability()`` call without and
   with the 2n check. Target: the eigen-solve <= 50 ms.
2. The leading growth rate against the late-time decay rate of a ros2
   relaxation (slope of ln(max distance to the steady state) in t while the
   distance falls from 1e-3 to 1e-7), for the base case, Figure 5 and the
   corners G = 10 and S = 3000, at n = 64: with ros2's default rtol = 1e-3
   and with rtol = 1e-8 (time-accurate down to the 1e-7 distance). Target:
   within 2 %.
3. With ``--relax-dt``: would ``relax`` gain from the predicted relaxation
   time tau = 1 / |leading growth rate| (issue 16)? For the figure cases and
   the corners G = 10, S = 3000 at n = 256: the CPU time of ``stability()``
   (no 2n check, 1 mode), and ros2 (with a trajectory) and ptc (without)
   from the default first dt and from dt = 0.01, 0.1 and 1 tau: steps,
   rejected steps, t_final / tau (the room a t_max guard in units of tau
   would need) and CPU time, medians of 3.

The process is pinned to one core and BLAS/OpenMP/numba threads are set to 1.
"""

from __future__ import annotations

import sys  # noqa: E402

import _common  # noqa: F401  (first: one thread per library and one core)
import numpy as np  # noqa: E402
import scipy.linalg as la  # noqa: E402
from _common import (  # noqa: E402
    STABILITY_CASES,
    arguments,
    exit_status,
    median_time,
    median_times,
    verdict,
)

import granpde  # noqa: E402
from granpde.analysis.linear_stability import decay_rate as stability_decay_rate
from granpde.analysis.linear_stability import (  # noqa: E402
    jacobian_sparse,
    spectrum,
    stability,
    steady_point,
)
from granpde.relaxation import discretization as disc  # noqa: E402
from granpde.studies.cases import FIGURE_CASES  # noqa: E402


def decay_rate(p, n, rtol, steady) -> float:
    """Late-time decay rate of a ros2 relaxation towards ``steady``."""
    return stability_decay_rate(p, steady, n=n, rtol=rtol)[0]


def main() -> int:
    args, repeats = arguments(__doc__, 3, 9, "relax_dt")
    n = 256
    p = granpde.Params()
    z, _ = steady_point(p, granpde.RelaxSettings(n=n))
    coef = disc.coefficients(p)
    t_eigs, spec = median_time(lambda: spectrum(z, coef, 6), repeats)
    dense = jacobian_sparse(z, coef).toarray()
    t_dense, (w, _) = median_time(lambda: la.eig(dense), max(1, repeats // 3))
    t_call, _ = median_time(lambda: stability(p, n=n, check_convergence=False), repeats)
    t_full, ds = median_time(lambda: stability(p, n=n), repeats)
    lead_dense = np.sort(w.real)[-2]  # the largest is the mass mode's 0
    print(f"\n## cost at n = {n}, base case")
    print("| what | time (ms) |")
    print("|---|---:|")
    print(f"| eigs, shift-invert, 6 modes (+ left vectors) | {t_eigs * 1e3:.1f} |")
    print(f"| dense scipy.linalg.eig, 511 x 511 | {t_dense * 1e3:.1f} |")
    print(f"| stability(), no 2n check (ptc + Newton + eigs) | {t_call * 1e3:.1f} |")
    print(f"| stability(), with the 2n check | {t_full * 1e3:.1f} |")
    print(
        f"dense / eigs = {t_dense / t_eigs:.0f}x; leading eigenvalue eigs "
        f"{spec.leading.real:.10f}, dense {lead_dense:.10f}; eigen-solve <= 50 ms: "
        f"{verdict(t_eigs <= 0.05)}; change n -> 2n "
        f"{ds.attrs['growth_rate_change_2n']:.2g}"
    )
    agree = decay_table()  # printed whatever the cost's verdict
    if args.relax_dt:
        relax_dt_table()
    return exit_status(t_eigs <= 0.05 and agree)


def decay_table() -> bool:
    """The table of leading growth rates against ros2 decay rates at n = 64;
    whether every case agrees within 2 %."""
    print("\n## leading growth rate vs ros2 decay rate, n = 64")
    print(
        "| case | growth rate | decay, rtol 1e-3 | decay, rtol 1e-8 | "
        "rel. diff (1e-8) | within 2 % |"
    )
    print("|---|---:|---:|---:|---:|---|")
    agree = []
    for name, q in STABILITY_CASES.items():
        st = stability(q, n=64, modes=2, check_convergence=False)
        lead = float(st["growth_rate"][0])
        coarse = decay_rate(q, 64, 1e-3, st)
        fine = decay_rate(q, 64, 1e-8, st)
        diff = fine / lead - 1
        agree.append(abs(diff) <= 0.02)
        cells = [name, f"{lead:.5f}", f"{coarse:.5f}", f"{fine:.5f}", f"{diff:+.2%}"]
        print("| " + " | ".join([*cells, verdict(agree[-1])]) + " |")
    return all(agree)


def relax_dt_table(repeats: int = 3) -> None:
    """Section 3: relax from first steps set by the relaxation time."""
    cases = {
        **FIGURE_CASES,
        "G = 10": STABILITY_CASES["G = 10"],
        "S = 3000": STABILITY_CASES["S = 3000"],
    }
    print("\n## relax with dt from the relaxation time tau, n = 256 (CPU, ms)")
    print(
        "| case | tau | stability() | method | dt | steps | rejected | "
        "t_final / tau | relax |"
    )
    print("|---|---:|---:|---|---|---:|---:|---:|---:|")
    for name, q in cases.items():
        _, c_st, st = median_times(
            lambda q=q: stability(q, n=256, modes=1, check_convergence=False),
            repeats,
        )
        tau = float(st["relaxation_time"])
        for method in ("ros2", "ptc"):
            for f in (None, 0.01, 0.1, 1.0):
                kw = {"method": method, "keep_trajectory": method == "ros2"}
                if f is not None:
                    kw["dt"] = f * tau
                _, c, ds = median_times(
                    lambda q=q, kw=kw: granpde.relax(q, progress=False, **kw), repeats
                )
                a = ds.attrs
                cells = [name, f"{tau:.3g}", f"{c_st * 1e3:.1f}", method]
                cells += ["default" if f is None else f"{f:g} tau", str(a["steps"])]
                cells += [str(a["rejected_steps"]), f"{a['t_final'] / tau:.3g}"]
                print("| " + " | ".join([*cells, f"{c * 1e3:.1f}"]) + " |")


if __name__ == "__main__":
    sys.exit(main())
