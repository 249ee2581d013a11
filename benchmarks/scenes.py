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
   - terms with zero coefficients (M1 = M2 = 0, Br = 0, B32 = 0) skipped by the
     rate kernel, vs the same terms evaluated (coefficients 1e-300, which give
     the same numbers);
   - a fine sweep (Br from -10 to -12, 11 members) with warm starts from the
     neighbour vs every member from the default start;
   - a scene re-run on its output folder (cache) vs computed afresh.

Timings are wall-clock medians; the machine is shared, so ratios measured in the
same run are the figures to read. A relaxation keeping only its final state
against one keeping the trajectory is measured in ``benchmarks/relax.py`` (b.).
"""

from __future__ import annotations

# first: one thread per library and one core, before numpy is imported
from _common import environment, median_time

# isort: split
import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from granpde import Params
from granpde.relaxation import discretization
from granpde.studies.runner import run_scene
from granpde.studies.scene import SCENES_DIR, Scene, parse_scene

ROOT = Path(__file__).resolve().parent.parent
FIGURES = [SCENES_DIR / f"fig{n}.toml" for n in range(2, 11)]


def scene_time(scene: Scene, folder: Path, repeats: int, force: bool = True) -> float:
    """Median wall time of running ``scene`` into ``folder`` (cached if not force)."""
    seconds, _ = median_time(
        lambda: run_scene(scene, folder, force=force, echo=False), repeats
    )
    return seconds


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

        out.append(median_time(run, repeats)[0] / 1000)
    f0 = f.copy()
    discretization.evaluate(z, discretization.coefficients(zero), f, R)
    assert np.allclose(f, f0, rtol=1e-12, atol=1e-14), "tiny coefficients changed f"
    return out[0], out[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="fewer repetitions: 3 instead of 7"
    )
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
        tmp = Path(tmp)
        base = {"sweep": {"Br": [-0.1, -1, -10, -100]}, "outputs": {"figure": False}}
        both = parse_scene(dict(base, solvers=["steady", "relax"]))
        t_only = scene_time(
            parse_scene(dict(base, solvers=["steady"])), tmp / "o", reps
        )
        t_both = scene_time(both, tmp / "b", reps)
        rows.append(
            (
                "Figure 2 sweep",
                "steady only vs steady + relax",
                f"{t_only * 1e3:.0f} ms vs {t_both * 1e3:.0f} ms",
                f"{t_both / t_only:.1f}x",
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
        cold, warm = (parse_scene(dict(fine, warm_start=w)) for w in (False, "auto"))
        t_cold = scene_time(cold, tmp / "c", reps)
        t_warm = scene_time(warm, tmp / "w", reps)
        rows.append(
            (
                "fine Br sweep, 11 steady solves",
                "warm start vs default start",
                f"{t_warm * 1e3:.0f} ms vs {t_cold * 1e3:.0f} ms",
                f"{t_cold / t_warm:.2f}x",
            )
        )

        # the warm-up run fills the cache that the timed runs read
        t_cached = scene_time(both, tmp / "cache", reps, force=False)
        rows.append(
            (
                "Figure 2 sweep, both solvers",
                "from cache vs computed",
                f"{t_cached * 1e3:.0f} ms vs {t_both * 1e3:.0f} ms",
                f"{t_both / t_cached:.1f}x",
            )
        )

    print(environment(reps) + "\n")
    print("| work | comparison | times | gain |")
    print("| --- | --- | --- | --- |")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
