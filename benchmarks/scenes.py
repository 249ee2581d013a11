"""Benchmark of scenes: the whole paper from a cold start, and what skipping saves.

Run on purpose (it is not a test)::

    python benchmarks/scenes.py            # full repetitions
    python benchmarks/scenes.py --quick    # fewer repetitions

It measures

a. the nine figure scenes (both solvers, figures) in one ``granpde run`` process:
   from a cold start (new numba cache, empty output folder), with a warm numba
   cache, and again on the same output folder (every case from the cache);
b. the gain of each thing the runner skips, as medians of warm runs against the
   same work not skipped, measured in this run:
   - steady-only scene vs the same scene with the relaxation too;
   - relaxation keeping only the final state vs keeping the trajectory;
   - terms with zero coefficients (M1 = M2 = 0, Br = 0, B32 = 0) skipped by the
     rate kernel, vs the same terms evaluated (coefficients 1e-300, which give
     the same numbers);
   - a fine sweep (Br from -10 to -12, 11 members) with warm starts from the
     neighbour vs every member from the default start;
   - a scene re-run on its output folder (cache) vs computed afresh.

Timings are wall-clock medians; the machine is shared, so ratios measured in the
same run are the figures to read.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import granpde
from granpde import Params, discretization
from granpde.runner import run_scene
from granpde.scene import parse_scene

ROOT = Path(__file__).resolve().parent.parent
FIGURES = [ROOT / "runs" / f"fig{n}.toml" for n in range(2, 11)]


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def paper_runs() -> dict[str, float]:
    """Wall time of `granpde run` on the nine figure scenes, three ways."""
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "numba-cache"))
        cmd = [
            sys.executable,
            "-m",
            "granpde.cli",
            "run",
            *map(str, FIGURES),
            "--quiet",
        ]
        for label, out in (
            ("cold start", "a"),
            ("warm numba cache", "b"),
            ("all cases cached", "b"),
        ):
            t = time.perf_counter()
            subprocess.run(
                [*cmd, "--out", str(Path(tmp) / out)],
                env=env,
                check=True,
                stdout=subprocess.DEVNULL,
            )
            results[label] = time.perf_counter() - t
    return results


def rate_kernel_times(repeats: int) -> tuple[float, float]:
    """evaluate() with zero coefficients vs tiny ones (all terms computed)."""
    n = 256
    zero = Params(M1=0.0, M2=0.0, Br=0.0, B32=0.0)
    tiny = Params(M1=1e-300, M2=0.0, Br=-1e-300, B32=1e-300)
    z = np.zeros(2 * n - 1)
    z[0::2] = np.linspace(0.6, 0.1, n)
    z[1::2] = 0.02
    f, R = np.empty_like(z), np.empty((2, n - 1))
    out = []
    for p in (zero, tiny):
        coef = discretization.coefficients(p)

        def run(coef=coef):
            for _ in range(1000):
                discretization.evaluate(z, coef, f, R)

        out.append(median_time(run, repeats) / 1000)
    f0 = f.copy()
    discretization.evaluate(z, discretization.coefficients(zero), f, R)
    assert np.allclose(f, f0, rtol=1e-12, atol=1e-14), "tiny coefficients changed f"
    return out[0], out[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    reps = 3 if args.quick else 7
    rows = []

    paper = paper_runs()
    for label, seconds in paper.items():
        rows.append(
            (
                "nine figure scenes, both solvers, figures",
                label,
                f"{seconds:.1f} s",
                "target <= 60 s" if label == "cold start" else "",
            )
        )

    with tempfile.TemporaryDirectory() as tmp:
        base = {"sweep": {"Br": [-0.1, -1, -10, -100]}, "outputs": {"figure": False}}
        only = parse_scene(dict(base, solvers=["steady"]))
        both = parse_scene(dict(base, solvers=["steady", "relax"]))
        t_only = median_time(
            lambda: run_scene(only, Path(tmp) / "o", force=True, echo=False), reps
        )
        t_both = median_time(
            lambda: run_scene(both, Path(tmp) / "b", force=True, echo=False), reps
        )
        rows.append(
            (
                "Figure 2 sweep",
                "steady only vs steady + relax",
                f"{t_only * 1e3:.0f} ms vs {t_both * 1e3:.0f} ms",
                f"{t_both / t_only:.1f}x",
            )
        )

        p = Params()
        t_final = median_time(lambda: granpde.relax(p, keep_trajectory=False), reps)
        t_traj = median_time(lambda: granpde.relax(p, keep_trajectory=True), reps)
        rows.append(
            (
                "relax base case n=256",
                "final state only vs trajectory",
                f"{t_final * 1e3:.1f} ms vs {t_traj * 1e3:.1f} ms",
                f"{t_traj / t_final:.2f}x",
            )
        )

        t_zero, t_tiny = rate_kernel_times(reps)
        rows.append(
            (
                "rate kernel n=256, M1=M2=Br=B32=0",
                "zero terms skipped vs evaluated",
                f"{t_zero * 1e6:.1f} us vs {t_tiny * 1e6:.1f} us",
                f"{t_tiny / t_zero:.2f}x",
            )
        )

        fine = {
            "sweep": {"Br": list(np.linspace(-10, -12, 11))},
            "outputs": {"figure": False, "profiles": False},
        }
        cold = parse_scene(dict(fine, warm_start=False))
        warm = parse_scene(dict(fine, warm_start="auto"))
        t_cold = median_time(
            lambda: run_scene(cold, Path(tmp) / "c", force=True, echo=False), reps
        )
        t_warm = median_time(
            lambda: run_scene(warm, Path(tmp) / "w", force=True, echo=False), reps
        )
        rows.append(
            (
                "fine Br sweep, 11 steady solves",
                "warm start vs default start",
                f"{t_warm * 1e3:.0f} ms vs {t_cold * 1e3:.0f} ms",
                f"{t_cold / t_warm:.2f}x",
            )
        )

        scene = parse_scene(dict(base, solvers=["steady", "relax"]))
        run_scene(scene, Path(tmp) / "cache", echo=False)
        t_cached = median_time(
            lambda: run_scene(scene, Path(tmp) / "cache", echo=False), reps
        )
        rows.append(
            (
                "Figure 2 sweep, both solvers",
                "from cache vs computed",
                f"{t_cached * 1e3:.0f} ms vs {t_both * 1e3:.0f} ms",
                f"{t_both / t_cached:.1f}x",
            )
        )

    print(
        f"granpde {granpde.__version__}, python {sys.version.split()[0]}, "
        f"median of {reps} warm runs\n"
    )
    print("| work | comparison | times | gain |")
    print("| --- | --- | --- | --- |")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
