"""Benchmark of :func:`granpde.relax` (the py-pde relaxation) at n = 256 cells.

Run on purpose (it is not a test)::

    python benchmarks/relax.py            # full repetitions
    python benchmarks/relax.py --quick    # fewer repetitions

It measures

a. the first call in a fresh process, ``python -c "import granpde;
   granpde.relax()"``, with a cold on-disk numba cache (``NUMBA_CACHE_DIR`` a new
   temporary directory), then again with that cache warm;
b. warm timings (median after one warm-up) of ``granpde.relax(p, n=256)`` to the
   residual 1e-8 for the Figure 2 base case and the Figure 5 case
   (2 M1 + M2 = 100, alpha = 80 deg), for ``method="ros2"`` and ``"ptc"``, with
   and without the trajectory; each with its error against ``solve_steady``
   (:func:`granpde.compare`), steps and final residual;
c. a baseline measured in the same run: the same staggered scheme written in
   plain numpy (no numba; the constitutive functions of :mod:`granpde.core.model`
   called on arrays) integrated with ``scipy.integrate.solve_ivp(method="BDF")``
   with the banded ``jac_sparsity``, in chunks [t, 3 t], until the same relative
   residual is reached. Its rate is checked against the compiled
   :func:`granpde.relaxation.discretization.evaluate` first.

and prints a markdown table with PASS/FAIL against the targets (warm <= 0.1 s,
>= 10x faster than the baseline, first call with compilation <= 10 s).

The process is pinned to one core and BLAS/OpenMP/numba threads are set to 1 so
that timings are comparable between machines and runs (subprocesses inherit both;
``_common``).
"""

from __future__ import annotations

import _common  # noqa: F401  (first: one thread per library and one core)
from _common import verdict  # noqa: E402

# isort: split
import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy
import scipy.sparse
from scipy.integrate import solve_ivp

import granpde
from granpde import Params, compare
from granpde.core import model
from granpde.relaxation import discretization as disc
from granpde.studies import cases as granpde_cases

N_CELLS = 256
TOL = 1e-8
WARM_TARGET = 0.1  # s
SPEEDUP_TARGET = 10.0
FIRST_CALL_TARGET = 10.0  # s
CASES = {name: granpde_cases.CASES[name] for name in granpde_cases.BENCH_CASES}


# ---------------------------------------------------------------------------------
# a. first call in a fresh process
# ---------------------------------------------------------------------------------
def first_call_times() -> tuple[float, float]:
    """Wall time of a fresh process running relax() with a cold, then warm, cache."""
    code = "import granpde; granpde.relax()"
    with tempfile.TemporaryDirectory(prefix="granpde-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = []
        for _ in range(2):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], env=env, check=True)
            out.append(time.perf_counter() - start)
    return out[0], out[1]


# ---------------------------------------------------------------------------------
# b. warm timings of granpde.relax
# ---------------------------------------------------------------------------------
def time_relax(p: Params, method: str, keep: bool, repeats: int) -> dict:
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
    err = compare(ds)
    return {
        "time": statistics.median(times),
        "dU": float(err["diff_max_rel_U"]),
        "dphi": float(err["diff_max_phi"]),
        "steps": int(ds.attrs["steps"]),
        "rejected": int(ds.attrs["rejected_steps"]),
        "residual": float(ds.attrs["final_residual"]),
        "t_final": float(ds.attrs["t_final"]),
        "frames": int(ds.sizes["t"]),
    }


# ---------------------------------------------------------------------------------
# c. the plain-numpy + scipy BDF baseline
# ---------------------------------------------------------------------------------
class PlainStaggered:
    """The staggered scheme of granpde.relaxation.discretization in vectorised numpy.

    Unknowns interleaved as z = [phi_0, U_1, phi_1, ..., U_{n-1}, phi_{n-1}] so
    that the Jacobian is banded (3 sub- and super-diagonals), as in granpde.
    Mobility m(phi) = phi.
    """

    def __init__(self, p: Params, n: int):
        self.p, self.n, self.dy = p, n, 2.0 / n
        self.gx, self.gy = p.g_x, p.g_y
        self.U = np.zeros(n + 1)
        self.J = np.zeros(n + 1)
        self.f = np.empty(2 * n - 1)
        self.nfev = 0

    def balances(self, z):
        p, dy = self.p, self.dy
        phi = z[0::2]
        U = self.U
        U[1:-1] = z[1::2]
        w = np.diff(U) / dy
        tau = model.tau(w, phi, p.B31, p.B32, p.k)
        T = model.Tyy(w, phi, p.Bp, p.Br, p.c_normal, p.S, p.phi_c)
        phi_f = 0.5 * (phi[:-1] + phi[1:])
        rx = np.diff(tau) / dy + phi_f * self.gx
        ry = np.diff(T) / dy - phi_f * self.gy
        return phi, phi_f, rx, ry

    def rate(self, t, z):
        self.nfev += 1
        phi, phi_f, rx, ry = self.balances(z)
        f = np.empty(z.size)
        f[1::2] = rx / phi_f
        self.J[1:-1] = phi_f * ry
        f[0::2] = -np.diff(self.J) / self.dy
        return f

    def residual(self, z) -> float:
        """granpde's steady-state measure (disc.relative_residual), in numpy."""
        f = np.empty(z.size)
        R = np.empty((4, self.n - 1))
        disc.evaluate(z, disc.coefficients(self.p), f, R)
        weight = self.p.G * 0.5 * (z[0:-2:2] + z[2::2])
        excess = np.maximum(np.abs(R[:2]) - disc.ROUNDOFF * R[2:], 0.0)
        return float(np.max(excess / weight))

    def sparsity(self):
        m = 2 * self.n - 1
        return scipy.sparse.diags(
            [np.ones(m - abs(k)) for k in range(-3, 4)],
            list(range(-3, 4)),
            format="csc",
        )

    def initial(self):
        z = np.zeros(2 * self.n - 1)
        z[0::2] = self.p.N
        return z


def check_plain_rate(p: Params, n: int = N_CELLS, seed: int = 1) -> float:
    """max |f_numpy - f_numba| / max |f| on a random state (should be <~ 1e-12)."""
    rng = np.random.default_rng(seed)
    plain = PlainStaggered(p, n)
    z = plain.initial()
    z[0::2] = rng.uniform(0.2, 0.7, n)
    z[1::2] = rng.uniform(0.0, 2.0, n - 1)
    f = np.empty_like(z)
    R = np.empty((4, n - 1))
    disc.evaluate(z, disc.coefficients(p), f, R)
    g = plain.rate(0.0, z)
    return float(np.max(np.abs(g - f)) / np.max(np.abs(f)))


def plain_bdf(p: Params, rtol=1e-6, atol=1e-9, t_first=1e-2, t_max=1e6) -> dict:
    """Integrate the plain scheme with BDF in chunks [t, 3 t] until steady."""
    plain = PlainStaggered(p, N_CELLS)
    sparsity = plain.sparsity()
    z = plain.initial()
    t, t_next = 0.0, t_first
    first_step = None
    chunks = steps = 0
    res = plain.residual(z)
    start = time.perf_counter()
    while res >= TOL:
        if t >= t_max:
            msg = f"baseline not steady by t={t_max:g}: residual {res:.3g}"
            raise RuntimeError(msg)
        sol = solve_ivp(
            plain.rate,
            (t, t_next),
            z,
            method="BDF",
            jac_sparsity=sparsity,
            rtol=rtol,
            atol=atol,
            first_step=first_step,
        )
        if not sol.success:
            raise RuntimeError(f"baseline BDF failed at t={t:g}: {sol.message}")
        z = sol.y[:, -1]
        steps += sol.t.size - 1
        if sol.t.size > 1:  # carry the last step size into the next chunk
            first_step = min(float(sol.t[-1] - sol.t[-2]), 2 * t_next)
        t, t_next = t_next, 3.0 * t_next
        chunks += 1
        res = plain.residual(z)
    wall = time.perf_counter() - start
    return {
        "time": wall,
        "residual": res,
        "t_final": t,
        "steps": steps,
        "chunks": chunks,
        "nfev": plain.nfev,
        "z": z,
    }


def baseline_error(p: Params, z: np.ndarray) -> tuple[float, float]:
    """Error of the baseline's final state against solve_steady, like compare()."""
    import xarray as xr

    n = N_CELLS
    dy = 2.0 / n
    U = np.zeros(n + 1)
    U[1:-1] = z[1::2]
    ds = xr.Dataset(
        {"U": ("y_face", U), "phi": ("y", z[0::2])},
        coords={
            "y_face": np.linspace(-1.0, 1.0, n + 1),
            "y": -1.0 + (np.arange(n) + 0.5) * dy,
        },
        attrs={**p.as_dict(), "n": n},
    )
    err = compare(ds)
    return float(err["diff_max_rel_U"]), float(err["diff_max_phi"])


def time_baseline(p: Params, repeats: int) -> dict:
    runs = [plain_bdf(p) for _ in range(repeats)]
    out = dict(runs[-1])
    out["time"] = statistics.median(r["time"] for r in runs)
    out["dU"], out["dphi"] = baseline_error(p, out.pop("z"))
    return out


# ---------------------------------------------------------------------------------
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args(argv)
    repeats = 3 if args.quick else 9
    base_repeats = 1 if args.quick else 3

    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    print(
        f"# granpde.relax benchmark (n = {N_CELLS}, tol = {TOL:g})\n\n"
        f"granpde {granpde.__version__}, python {platform.python_version()}, "
        f"numpy {np.__version__}, scipy {scipy.__version__}, "
        f"{platform.machine()}, "
        f"affinity {cores}"
        f"; warm runs: median of {repeats} after 1 warm-up; baseline: median of "
        f"{base_repeats}\n",
        flush=True,
    )

    cold, warm_cache = first_call_times()

    for name, p in CASES.items():
        d = check_plain_rate(p)
        print(f"plain numpy rate vs compiled evaluate, {name}: max rel diff {d:.2e}")
        if not d < 1e-12:
            print("  WARNING: the baseline's rate does not match granpde's")
    print(flush=True)

    rows = []
    baselines = {}
    for name, p in CASES.items():
        baselines[name] = time_baseline(p, base_repeats)
        for method in ("ros2", "ptc"):
            for keep in (True, False):
                r = time_relax(p, method, keep, repeats)
                r.update(case=name, method=method, keep=keep)
                rows.append(r)

    print("## a. first call in a fresh process (`import granpde; granpde.relax()`)\n")
    print("| numba cache | wall time [s] | target | |")
    print("|---|---:|---|---|")
    print(
        f"| cold (fresh NUMBA_CACHE_DIR, includes compilation) | {cold:.2f} | "
        f"<= {FIRST_CALL_TARGET:g} s | {verdict(cold <= FIRST_CALL_TARGET)} |"
    )
    print(f"| warm (same cache dir, second process) | {warm_cache:.2f} | | |")

    print("\n## b. warm relax(p, n=256) to residual 1e-8, and c. baseline\n")
    print(
        "| case | solver | trajectory | time [s] | steps (rej.) | t_final | "
        "final residual | max rel dU | max abs dphi | baseline/this | "
        "<= 0.1 s | >= 10x |"
    )
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|---|")
    for r in rows:
        b = baselines[r["case"]]
        ratio = b["time"] / r["time"]
        traj = f"kept ({r['frames']} frames)" if r["keep"] else "final only"
        print(
            f"| {r['case']} | granpde {r['method']} | {traj} | {r['time']:.4f} | "
            f"{r['steps']} ({r['rejected']}) | {r['t_final']:.3g} | "
            f"{r['residual']:.2e} | {r['dU']:.2e} | {r['dphi']:.2e} | "
            f"{ratio:.0f}x | {verdict(r['time'] <= WARM_TARGET)} | "
            f"{verdict(ratio >= SPEEDUP_TARGET)} |"
        )
    for name, b in baselines.items():
        print(
            f"| {name} | baseline: numpy + solve_ivp BDF (rtol 1e-6, atol 1e-9, "
            f"banded jac_sparsity, {b['chunks']} chunks, {b['nfev']} rate evals) | "
            f"final only | {b['time']:.3f} | {b['steps']} | {b['t_final']:.3g} | "
            f"{b['residual']:.2e} | {b['dU']:.2e} | {b['dphi']:.2e} | 1x | | |"
        )

    default = [r for r in rows if r["method"] == "ros2" and r["keep"]]
    ok = cold <= FIRST_CALL_TARGET
    print("\n## Targets (default call: method='ros2', trajectory kept)\n")
    print("| target | measured | |")
    print("|---|---|---|")
    for r in default:
        b = baselines[r["case"]]
        ratio = b["time"] / r["time"]
        ok &= r["time"] <= WARM_TARGET and ratio >= SPEEDUP_TARGET
        print(
            f"| warm <= {WARM_TARGET:g} s, {r['case']} | {r['time']:.4f} s | "
            f"{verdict(r['time'] <= WARM_TARGET)} |"
        )
        print(
            f"| >= {SPEEDUP_TARGET:g}x faster than baseline, {r['case']} | "
            f"{ratio:.0f}x ({b['time']:.3f} s / {r['time']:.4f} s) | "
            f"{verdict(ratio >= SPEEDUP_TARGET)} |"
        )
    print(
        f"| first call incl. compilation <= {FIRST_CALL_TARGET:g} s | {cold:.2f} s "
        f"(warm cache {warm_cache:.2f} s) | {verdict(cold <= FIRST_CALL_TARGET)} |"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
