"""validation/dem/run_case.py: the steady test, the contact constants, the plates'
holes and the case file checks (no LAMMPS needed); a killed run resumes (slow,
LAMMPS)."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
from helpers import ROOT

import granpde.datasets as gd

SCRIPT = ROOT / "validation" / "dem" / "run_case.py"


def _load():
    spec = importlib.util.spec_from_file_location("run_case", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


rc = _load()


def test_steady_test_on_the_40_degree_case():
    """The shipped 40-degree case: at t = 80 the halves agreed while the mean
    velocity still rose (+3%); the trend test held it back until t_steady."""
    ds = gd.load("a40_N45_H16")
    t, u = ds["t_series"].values, ds["series_U"].values
    early = u[t <= 80.01][-80:]
    assert rc.steady_test(early, 0.02)["steady"]
    out = rc.steady_test(early, 0.02, trend=True)
    assert not out["steady"] and out["drift"] > 0.02 * early.mean()
    late = u[t <= ds.attrs["t_steady"] + 0.01][-80:]
    assert rc.steady_test(late, 0.02, trend=True)["steady"]
    assert not rc.steady_test(u[:10], 0.02)["steady"]  # too few samples


def test_steady_test_on_stationary_noise_and_a_drift():
    rng = np.random.default_rng(0)
    # AR(1) noise of 1% (the DEM's mean velocity fluctuates by 1-3%),
    # correlation time 5 samples, 80 samples
    x = np.zeros(80)
    for i in range(1, 80):
        x[i] = 0.8 * x[i - 1] + rng.normal(0.0, 0.01 * math.sqrt(1 - 0.64))
    assert rc.steady_test(1 + x, 0.02, trend=True)["steady"]
    assert not rc.steady_test(1 + x + np.linspace(0, 0.05, 80), 0.02, trend=True)[
        "steady"
    ]


def test_contact_constants_give_the_requested_restitution():
    case = dict(rc.DEFAULTS, alpha=30.0, N=0.4, H=16.0, seed=1, name="t")
    k = rc.contact_coefficients(case)
    m_eff = k["mean_volume"] / 2  # density 1
    # integrate the damped linear oscillator of one collision numerically
    w0, g = math.sqrt(k["kn"] / m_eff), k["gamma_n"]
    dt = k["t_collision"] / 20000
    x, v = 0.0, -1.0  # approaching at unit speed
    t = 0.0
    while True:
        a = -(w0**2) * x - g * v if x < 0 else 0.0
        v += a * dt
        x += v * dt
        t += dt
        if x >= 0 and v > 0:
            break
    # measured 0.9000 and t within 0.01% of t_collision
    assert v == pytest.approx(case["restitution"], rel=1e-3)
    assert t == pytest.approx(k["t_collision"], rel=1e-3)
    assert k["dt"] == pytest.approx(k["t_collision"] / 28)


def test_plate_holes_stop_the_largest_grains_but_not_the_smallest():
    """Why the plates need their reflecting planes (docs/dem.md)."""
    largest = []
    for seed in range(4):
        pts = rc.rsa_plate(4.0, 3.5, np.random.default_rng(seed))
        gx, gy = np.meshgrid(np.linspace(0, 4, 161), np.linspace(0, 3.5, 141))
        grid = np.stack([gx.ravel(), gy.ravel()], 1)
        d = grid[:, None, :] - pts[None, :, :]
        d[..., 0] -= 4.0 * np.round(d[..., 0] / 4.0)
        d[..., 1] -= 3.5 * np.round(d[..., 1] / 3.5)
        largest.append(np.sqrt((d**2).sum(-1)).min(axis=1).max())
    # a grain of diameter d passes a hole at distance g from the nearest
    # plate grain if g >= (1 + d) / 2: never the largest (d = 1.1: 1.05), but
    # the smallest (0.9: 0.95) where a hole is that large (measured largest
    # holes 0.97-1.03 d on these and on the cases' plates)
    assert max(largest) < 1.05
    assert max(largest) > 0.95


def run(args, **kw):
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, **kw
    )


def test_bad_case_files_exit_2_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "c.toml"

    def status(*args):
        with pytest.raises(SystemExit) as exc:
            rc.main([*args, "--out", str(tmp_path)])
        return exc.value.code, capsys.readouterr().err

    bad.write_text("[case.x]\nalpha = 95\nN = 0.4\nH = 16\nseed = 1\n")
    code, err = status("x", "--cases", str(bad))
    assert code == 2 and "alpha=95" in err
    bad.write_text("[case.x]\nalpha = 30\nN = 0.4\nH = 16\nseed = 1\nkn2 = 1\n")
    code, err = status("x", "--cases", str(bad))
    assert code == 2 and "unknown keys ['kn2']" in err
    bad.write_text("[case.x]\nalpha = 30\nN = 0.4\nH = 16\nseed = 1.5\n")
    code, err = status("x", "--cases", str(bad))
    assert code == 2 and "seed=1.5 must be an integer" in err
    code, err = status("nope")
    assert code == 2 and "known: a24_N45_H16" in err
    # the command line itself: the same status from a fresh interpreter
    r = run(["nope", "--out", str(tmp_path)])
    assert r.returncode == 2 and "known: a24_N45_H16" in r.stderr


QUICK = """
[defaults]
chunk_time = 2.0
t_min = 4.0
t_max = 6.0
steady_window = 4.0
sample_time = 2.0
blocks = 2
Lx = 6.0
Ly = 5.0
[case.tiny]
alpha = 30.0
N = 0.4
H = 8.0
seed = 7
"""


@pytest.mark.slow
def test_a_killed_run_resumes_from_its_restart(tmp_path):
    pytest.importorskip("lammps")
    cases = tmp_path / "cases.toml"
    cases.write_text(QUICK)
    args = [
        "tiny",
        "--cases",
        str(cases),
        "--out",
        str(tmp_path),
        "--dest",
        str(tmp_path),
    ]
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), *args], stderr=subprocess.PIPE, text=True
    )
    state = tmp_path / "tiny" / "state.json"
    deadline = time.time() + 300
    while time.time() < deadline:
        if state.exists() and json.loads(state.read_text())["t"] >= 2.0:
            break
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 3:
        pytest.skip(f"no MPI runtime for LAMMPS: {err}")
    assert proc.returncode == 130, err
    before = json.loads(state.read_text())
    assert (
        before["phase"] == "approach" and (tmp_path / "tiny" / "restart.bin").exists()
    )
    r = run(args, timeout=600)
    assert r.returncode == 0, r.stderr
    after = json.loads(state.read_text())
    assert after["phase"] == "done"
    t = np.asarray(after["series"]["t"])
    # the resumed series continues the saved one: no repeated or lost sample
    assert np.all(np.diff(t) > 0) and np.allclose(np.diff(t), t[1] - t[0], rtol=1e-6)
    assert (tmp_path / "dem-tiny.nc").exists()
    with xr.open_dataset(tmp_path / "dem-tiny.nc") as ds:
        assert ds.attrs["n_grains_outside_gap"] == 0  # the reflecting planes
    assert not (tmp_path / "tiny" / "restart.bin").exists()  # raw data not kept
