"""Run one DEM case of the data set to a statistically steady state.

    python validation/dem/run_case.py CASE [--cases cases.toml] [--out DIR] [--dest D]

The geometry is the model's: grains between two parallel rough plates (one
layer of frozen grains each, at z = 0 and z = H), periodic along the flow (x)
and across it (y), gravity at the inclination alpha: g = (sin a, 0, -cos a).
The mean volume fraction of the mobile grains over the gap [0, H] is N.

The run has two phases. The approach: chunks of ``chunk_time`` with a time
series of the mean velocity and kinetic energy; after each chunk (and at least
``t_min``) the test of :func:`steady_test` decides whether the flow is
statistically steady; ``t_max`` caps it (the case is then flagged
``steady = 0``). The averaging: ``blocks`` blocks of snapshots, each
coarse-grained (granpde.datasets.coarse_grain) into profiles; the block means give the
uncertainties. A restart file is written after every chunk and every block, so
a killed run started again resumes where it was (``state.json``).

Writes into ``DIR/CASE/``: ``in.lammps`` (every command given to LAMMPS),
``log.lammps``, ``state.json``, and at the end ``profiles.npz`` and
``meta.json``, which ``to_netcdf.py`` turns into the data set's file
``D/dem-CASE.nc`` (run at the end unless ``--no-netcdf``).

LAMMPS (GPL) is run through its Python module here only; granpde does not
import it. Exit statuses (as the granpde command's): 0 done, 1 LAMMPS failed
or the flow blew up, 2 bad input, 3 LAMMPS or its MPI library missing, 130
interrupted (resumable).
"""

from __future__ import annotations

import argparse
import ctypes.util
import glob
import json
import math
import os
import signal
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))  # granpde of this checkout

from granpde.datasets.coarse_grain import COMPONENTS, ProfileAccumulator  # noqa: E402

EXIT_INPUT, EXIT_NO_LAMMPS, EXIT_LAMMPS, EXIT_INTERRUPT = 2, 3, 1, 130
DEFAULT_OUT = Path(os.environ.get("GRANPDE_DEM_RUNS", "/work/dem-runs"))
LIB_DIR = Path.home() / ".cache" / "granpde-dem" / "lib"

REQUIRED = ("alpha", "N", "H", "seed")
#: the optional keys and their values when neither [defaults] nor the case
#: gives them (those of cases.toml)
DEFAULTS = {
    "Lx": 10.0, "Ly": 8.0, "polydispersity": 0.1, "kn": 2.0e4,
    "restitution": 0.9, "friction": 0.5, "dt_per_collision": 28.0,
    "width": 0.5, "dz": 0.25, "chunk_time": 20.0, "series_every": 0.5,
    "t_min": 100.0, "t_max": 500.0, "steady_window": 40.0, "steady_rtol": 0.02,
    "sample_time": 80.0, "blocks": 8, "sample_every": 0.5,
}  # fmt: skip
KNOWN = set(REQUIRED) | set(DEFAULTS)


def fail(msg: str, status: int) -> None:
    """Print ``msg`` to stderr and exit with ``status``."""
    print(f"run_case: {msg}", file=sys.stderr)
    sys.exit(status)


def load_case(name: str, path: Path) -> dict:
    """The parameters of case ``name`` from the TOML file ``path``, validated."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        fail(f"cannot read cases file {path}: {exc}", EXIT_INPUT)
    cases = data.get("case", {})
    if name not in cases:
        fail(f"case {name!r} not in {path}; known: {', '.join(cases)}", EXIT_INPUT)
    case = dict(DEFAULTS)
    case.update(data.get("defaults", {}))
    case.update(cases[name])
    unknown = set(case) - KNOWN
    if unknown:
        fail(f"case {name!r}: unknown keys {sorted(unknown)}", EXIT_INPUT)
    missing = [k for k in REQUIRED if k not in case]
    if missing:
        fail(f"case {name!r}: missing keys {missing}", EXIT_INPUT)
    for key, value in case.items():
        if key == "seed" and not (
            isinstance(value, int) and not isinstance(value, bool)
        ):
            fail(f"case {name!r}: seed={value!r} must be an integer", EXIT_INPUT)
        if (
            key in KNOWN
            and not isinstance(value, (int, float))
            or isinstance(value, bool)
        ):
            fail(f"case {name!r}: {key}={value!r} must be a number", EXIT_INPUT)
    checks = {
        "alpha": 0 < case["alpha"] < 90,
        "N": 0.05 <= case["N"] <= 0.6,
        "H": case["H"] >= 6,
        "polydispersity": 0 <= case["polydispersity"] < 0.5,
        "restitution": 0 < case["restitution"] <= 1,
        "friction": case["friction"] >= 0,
        "kn": case["kn"] > 0,
        "t_max": case["t_max"] >= case["t_min"],
        "blocks": case["blocks"] >= 2,
    }
    bad = [k for k, ok in checks.items() if not ok]
    if bad:
        fail(
            f"case {name!r}: out of range: " + ", ".join(f"{k}={case[k]}" for k in bad),
            EXIT_INPUT,
        )
    case["name"] = name
    return case


def ensure_mpi_runtime() -> None:
    """Make ``libmpi.so.12`` loadable for the lammps wheel, or exit clearly.

    The wheel links against libmpi.so.12 and does not ship it; MPICH's
    libmpich.so.12 (Debian: ``apt-get install libmpich12``) provides the same
    ABI. A link named libmpi.so.12 in LIB_DIR and LIB_DIR on LD_LIBRARY_PATH
    (the process re-executes itself once to apply it) is enough for serial
    runs.
    """
    if ctypes.util.find_library("mpi") and _lammps_loads():
        return
    if os.environ.get("_GRANPDE_DEM_REEXEC"):
        if _lammps_loads():
            return
        fail(
            "the lammps module does not load even with libmpi.so.12 on "
            f"LD_LIBRARY_PATH={os.environ.get('LD_LIBRARY_PATH')}; is the `dem` "
            "extra installed (pip install 'granpde[dem]')?",
            EXIT_NO_LAMMPS,
        )
    candidates = glob.glob("/usr/lib/*/libmpich.so.12") + glob.glob(
        "/usr/lib/libmpich.so.12"
    )
    target = LIB_DIR / "libmpi.so.12"
    if not target.exists():
        if not candidates:
            fail(
                "LAMMPS needs libmpi.so.12 and none was found; install MPICH's "
                "runtime (Debian/Ubuntu: apt-get install libmpich12) or put a "
                "libmpi.so.12 on LD_LIBRARY_PATH",
                EXIT_NO_LAMMPS,
            )
        LIB_DIR.mkdir(parents=True, exist_ok=True)
        target.symlink_to(candidates[0])
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = f"{LIB_DIR}:{env.get('LD_LIBRARY_PATH', '')}"
    env["_GRANPDE_DEM_REEXEC"] = "1"
    os.execve(sys.executable, [sys.executable, *sys.argv], env)


def _lammps_loads() -> bool:
    try:
        from lammps import lammps  # noqa: F401

        lmp = lammps(cmdargs=["-screen", "none", "-log", "none", "-nocite"])
        lmp.close()
    except (ImportError, OSError):
        return False
    return True


def contact_coefficients(case: dict) -> dict:
    """Hookean contact constants from stiffness and restitution (mean grains).

    m_eff d'' + m_eff gamma_n d' + kn d = 0 for the overlap d of two mean
    grains (m_eff = m / 2): restitution e = exp(-gamma_n pi / (2 omega)) with
    omega = sqrt(kn / m_eff - gamma_n^2 / 4); the time step is a fixed
    fraction of the collision time pi / omega.
    """
    p = case["polydispersity"]
    mean_d3 = 1.0 if p == 0 else ((1 + p) ** 4 - (1 - p) ** 4) / (8 * p)
    m = math.pi / 6.0 * mean_d3
    m_eff = m / 2.0
    beta = -math.log(case["restitution"]) / math.pi
    omega0 = math.sqrt(case["kn"] / m_eff)
    omega = omega0 / math.sqrt(1.0 + beta**2)
    gamma_n = 2.0 * beta * omega
    t_col = math.pi / omega
    return {
        "kn": case["kn"],
        "kt": 2.0 / 7.0 * case["kn"],
        "gamma_n": gamma_n,
        "gamma_t": 0.5 * gamma_n,
        "t_collision": t_col,
        "dt": t_col / case["dt_per_collision"],
        "mean_volume": math.pi / 6.0 * mean_d3,
    }


def rsa_plate(Lx: float, Ly: float, rng: np.random.Generator) -> np.ndarray:
    """A saturated random sequential packing of unit disks, periodic in x, y.

    Saturated: no unit sphere fits through it (a hole that let one through
    would have room for another disk).
    """
    pts: list[np.ndarray] = []
    misses = 0
    while misses < 20000:
        p = rng.random(2) * (Lx, Ly)
        if pts:
            d = np.asarray(pts) - p
            d[:, 0] -= Lx * np.round(d[:, 0] / Lx)
            d[:, 1] -= Ly * np.round(d[:, 1] / Ly)
            if np.min(np.einsum("ij,ij->i", d, d)) < 1.0:
                misses += 1
                continue
        pts.append(p)
        misses = 0
    return np.asarray(pts)


def lattice_sites(Lx: float, Ly: float, z0: float, z1: float, n: int):
    """Face-centred sites in the slab, at least n, with the largest spacing."""
    best = None
    for nx in range(1, 16):
        for ny in range(1, 16):
            ax, ay = Lx / nx, Ly / ny
            nz = max(1, math.ceil(n / (4 * nx * ny)))
            az = (z1 - z0) / max(nz - 0.5, 0.5)
            nn = min(
                math.hypot(ax, ay) / 2,
                math.hypot(ax, az) / 2,
                math.hypot(ay, az) / 2,
                ax,
                ay,
                az,
            )
            if best is None or nn > best[0]:
                best = (nn, nx, ny, nz, ax, ay, az)
    nn, nx, ny, nz, ax, ay, az = best
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    idx = np.stack(
        np.meshgrid(range(nx), range(ny), range(nz), indexing="ij"), -1
    ).reshape(-1, 3)
    sites = (idx[:, None, :] + basis[None, :, :]).reshape(-1, 3) * (ax, ay, az)
    sites[:, 2] += z0
    sites = sites[sites[:, 2] <= z1 + 1e-9]
    return sites, nn


def write_data(case: dict, path: Path) -> dict:
    """The initial configuration as a LAMMPS data file; returns its counts."""
    rng = np.random.default_rng(case["seed"])
    Lx, Ly, H, p = case["Lx"], case["Ly"], case["H"], case["polydispersity"]
    coef = contact_coefficients(case)
    n_flow = int(round(case["N"] * Lx * Ly * H / coef["mean_volume"]))
    bottom = rsa_plate(Lx, Ly, rng)
    top = rsa_plate(Lx, Ly, rng)
    r_max = 0.5 * (1 + p)
    z0, z1 = 0.5 + r_max + 0.02, H - 0.5 - r_max - 0.02
    sites, nn = lattice_sites(Lx, Ly, z0, z1, n_flow)
    if len(sites) < n_flow:
        fail(f"case {case['name']}: N={case['N']} does not fit the gap", EXIT_INPUT)
    chosen = sites[rng.choice(len(sites), n_flow, replace=False)]
    diam = rng.uniform(1 - p, 1 + p, n_flow)
    lines = [
        f"granpde DEM case {case['name']} (seed {case['seed']})",
        "",
        f"{n_flow + len(bottom) + len(top)} atoms",
        "2 atom types",
        "",
        f"0 {Lx} xlo xhi",
        f"0 {Ly} ylo yhi",
        f"-1.5 {H + 1.5} zlo zhi",
        "",
        "Atoms # sphere",
        "",
    ]
    k = 1
    for (x, y, z), d in zip(chosen, diam, strict=True):
        lines.append(f"{k} 1 {d:.6f} 1.0 {x:.6f} {y:.6f} {z:.6f}")
        k += 1
    for plate, z in ((bottom, 0.0), (top, H)):
        for x, y in plate:
            lines.append(f"{k} 2 1.0 1.0 {x:.6f} {y:.6f} {z:.6f}")
            k += 1
    path.write_text("\n".join(lines) + "\n")
    return {
        "n_flow": n_flow,
        "n_wall_bottom": len(bottom),
        "n_wall_top": len(top),
        "lattice_spacing": nn,
    }


def steady_test(
    values: np.ndarray, rtol: float, nblock: int = 4, trend: bool = False
) -> dict:
    """Whether a time series is statistically steady over its samples.

    The two halves' means must agree within twice the standard error of their
    difference (each half's error from ``nblock`` block means, which absorbs
    the correlation time) plus ``rtol`` of their magnitude. With ``trend``,
    the least-squares line through the samples must also change by less than
    ``rtol`` of the mean over the window, whatever the noise: a slow
    acceleration hides in the noise of the halves' means (a 40-degree run
    passed the first test while its mean velocity still rose 3% per 20
    sqrt(d/g)).
    """
    v = np.asarray(values, dtype=float)
    half = len(v) // 2
    if half < 2 * nblock:
        return {"steady": False, "reason": "too few samples"}
    a, b = v[len(v) - 2 * half : len(v) - half], v[len(v) - half :]

    def mean_se(x):
        m = len(x) // nblock * nblock
        blocks = x[:m].reshape(nblock, -1).mean(axis=1)
        return x.mean(), blocks.std(ddof=1) / math.sqrt(nblock)

    ma, sa = mean_se(a)
    mb, sb = mean_se(b)
    allowed = 2.0 * math.hypot(sa, sb) + rtol * max(abs(ma), abs(mb))
    out = {
        "steady": bool(abs(mb - ma) <= allowed),
        "first": ma,
        "second": mb,
        "allowed": allowed,
    }
    if trend:
        t = np.arange(2 * half, dtype=float)
        slope = np.polyfit(t, v[len(v) - 2 * half :], 1)[0]
        drift = slope * (2 * half)
        out["drift"] = float(drift)
        limit = rtol * abs(float(np.mean(v[len(v) - 2 * half :])))
        out["steady"] = bool(out["steady"] and abs(drift) <= limit)
    return out


class Run:
    """One case's LAMMPS instance, its state file and its two phases."""

    def __init__(self, case: dict, out: Path):
        self.case = case
        self.dir = out / case["name"]
        self.dir.mkdir(parents=True, exist_ok=True)
        self.state_path = self.dir / "state.json"
        self.coef = contact_coefficients(case)
        self.dt = self.coef["dt"]
        self.lmp = None
        self.commands: list[str] = []
        self.first_run = True
        self.state = (
            json.loads(self.state_path.read_text())
            if self.state_path.exists()
            else {"phase": "new", "t": 0.0,
                  "series": {"t": [], "vx": [], "ke": [], "zc": []},
                  "blocks_done": 0, "wall_time": 0.0, "cpu_time": 0.0, "steady": None,
                  "t_steady": None, "steady_checks": []}
        )  # fmt: skip
        self._t0 = time.time()
        self._c0 = time.process_time()

    # -- LAMMPS -----------------------------------------------------------
    def cmd(self, text: str) -> None:
        for line in text.strip().splitlines():
            line = line.strip()
            if line:
                self.commands.append(line)
                self.lmp.command(line)

    def start(self) -> None:
        from lammps import lammps

        log = self.dir / "log.lammps"
        self.lmp = lammps(cmdargs=["-screen", "none", "-log", str(log), "-nocite"])
        c, k = self.case, self.coef
        restart = self.dir / "restart.bin"
        if self.state["phase"] == "new" or not restart.exists():
            counts = write_data(c, self.dir / "initial.data")
            self.state.update(counts)
            self.state["phase"] = "approach"
            self.state["t"] = 0.0
            self.cmd(
                """
                units lj
                atom_style sphere
                atom_modify map array
                boundary p p f
                newton off
                comm_modify vel yes
                """
            )
            self.cmd(f"read_data {self.dir / 'initial.data'}")
        else:
            self.cmd("atom_modify map array")
            self.cmd(f"read_restart {restart}")
        a = math.radians(c["alpha"])
        pair = (
            f"{k['kn']:.8g} {k['kt']:.8g} {k['gamma_n']:.8g} {k['gamma_t']:.8g} "
            f"{c['friction']:.8g} 1"
        )
        self.cmd(
            f"""
            pair_style gran/hooke/history {pair}
            pair_coeff * *
            group flow type 1
            group wall type 2
            neighbor 0.3 bin
            neigh_modify delay 0 every 1 check yes exclude type 2 2
            timestep {self.dt:.10g}
            fix integrate flow nve/sphere
            fix frozen wall freeze
            fix gravity flow gravity 1.0 vector {math.sin(a):.12g} 0 {-math.cos(a):.12g}
            fix safety flow wall/reflect zlo 0.0 zhi {c["H"]:.10g}
            compute ke flow ke
            variable vx equal vcm(flow,x)
            variable zc equal xcm(flow,z)
            compute contacts all pair/local dx dy dz fx fy fz p1 p2 p3 cutoff radius
            compute partners all property/local patom1 patom2 cutoff radius
            thermo 100000
            """
        )
        if self.state["phase"] == "approach" and self.state["t"] == 0.0:
            self.cmd(f"velocity flow create 0.1 {c['seed']} loop geom")
        self.n_flow = self.state["n_flow"]

    def run(self, steps: int) -> None:
        if self.first_run:
            self.lmp.command(f"run {steps}")
            self.first_run = False
        else:
            self.lmp.command(f"run {steps} pre no post no")
        self.state["t"] += steps * self.dt

    def save(self) -> None:
        """Write the restart file and the state, each atomically.

        The state is serialised first (a failure there replaces nothing);
        the two files are replaced one right after the other.
        """
        now, cpu = time.time(), time.process_time()
        self.state["wall_time"] += now - self._t0
        self.state["cpu_time"] += cpu - self._c0
        self._t0, self._c0 = now, cpu
        text = json.dumps(self.state, indent=1)
        tmp = self.dir / "restart.tmp"
        self.lmp.command(f"write_restart {tmp}")
        state_tmp = self.state_path.with_suffix(".tmp")
        state_tmp.write_text(text)
        os.replace(tmp, self.dir / "restart.bin")
        os.replace(state_tmp, self.state_path)

    # -- phase 1: to a steady state ----------------------------------------
    def approach(self) -> None:
        c, s = self.case, self.state
        n_series = max(1, round(c["series_every"] / self.dt))
        per_chunk = max(1, round(c["chunk_time"] / c["series_every"]))
        while s["phase"] == "approach":
            for _ in range(per_chunk):
                self.run(n_series)
                ser = s["series"]
                ser["t"].append(s["t"])
                ser["vx"].append(self.lmp.extract_variable("vx"))
                ser["ke"].append(self.lmp.extract_compute("ke", 0, 0) / self.n_flow)
                ser["zc"].append(self.lmp.extract_variable("zc"))
                v = ser["vx"][-1]
                if not math.isfinite(v) or abs(v) > 1e4:
                    s["phase"] = "failed"
                    s["failure"] = f"mean velocity {v} at t={s['t']:.1f}"
                    self.save()
                    fail(f"case {c['name']}: blow-up: {s['failure']}", EXIT_LAMMPS)
            if s["t"] >= c["t_min"] - 1e-9:
                n_win = round(c["steady_window"] / c["series_every"])
                tests = {
                    q: steady_test(
                        np.asarray(s["series"][q][-n_win:]),
                        c["steady_rtol"],
                        trend=q == "vx",
                    )
                    for q in ("vx", "ke", "zc")
                }
                ok = all(t["steady"] for t in tests.values())
                s["steady_checks"].append(
                    {"t": s["t"], **{q: t for q, t in tests.items()}}
                )
                print(
                    f"{c['name']}: t={s['t']:.0f} vx={s['series']['vx'][-1]:.3f} "
                    f"steady={ok}", flush=True,
                )  # fmt: skip
                if ok or s["t"] >= c["t_max"] - 1e-9:
                    s["steady"] = ok
                    s["t_steady"] = s["t"]
                    s["phase"] = "sample"
            self.save()

    # -- phase 2: averages ----------------------------------------------------
    def accumulator(self) -> ProfileAccumulator:
        c = self.case
        nz = int(round(c["H"] / c["dz"])) + 1
        zg = np.linspace(0.0, c["H"], nz)
        return ProfileAccumulator(zg, c["width"], 0.0, c["H"], c["Lx"] * c["Ly"])

    def snapshot(self, acc: ProfileAccumulator) -> None:
        from lammps import LMP_STYLE_LOCAL, LMP_TYPE_ARRAY

        lmp = self.lmp
        n = lmp.extract_global("nlocal")
        x = lmp.numpy.extract_atom("x")[:n]
        v = lmp.numpy.extract_atom("v")[:n]
        r = lmp.numpy.extract_atom("radius")[:n]
        m = lmp.numpy.extract_atom("rmass")[:n]
        typ = lmp.numpy.extract_atom("type")[:n]
        ids = lmp.numpy.extract_atom("id")[:n]
        mob = typ == 1
        acc.add_particles(x[mob, 2], v[mob], m[mob], 4.0 / 3.0 * np.pi * r[mob] ** 3)
        pl = lmp.numpy.extract_compute("contacts", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        pp = lmp.numpy.extract_compute("partners", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        if pl is not None and len(np.atleast_2d(pl)) and pp is not None:
            pl = np.atleast_2d(pl)
            pp = np.atleast_2d(pp)
            where = np.full(int(ids.max()) + 1, -1)
            where[ids] = np.arange(n)
            i1 = where[pp[:, 0].astype(int)]
            z1 = x[i1, 2]
            force = pl[:, 3:6] + pl[:, 6:9]
            acc.add_contacts(z1, pl[:, 0:3], force)
        acc.finish_snapshot()

    def sample(self) -> None:
        c, s = self.case, self.state
        blocks_path = self.dir / "blocks.npz"
        done = dict(np.load(blocks_path)) if blocks_path.exists() else {}
        n_snap = max(1, round(c["sample_every"] / self.dt))
        per_block = max(1, round(c["sample_time"] / c["blocks"] / c["sample_every"]))
        acc = self.accumulator()
        while s["blocks_done"] < c["blocks"]:
            acc.reset()
            for _ in range(per_block):
                self.run(n_snap)
                self.snapshot(acc)
            f = acc.fields()
            b = s["blocks_done"]
            for key, val in f.items():
                done[f"b{b}_{key}"] = val
            tmp = self.dir / "blocks.tmp.npz"
            np.savez(tmp, **done)
            os.replace(tmp, blocks_path)
            s["blocks_done"] = b + 1
            print(
                f"{c['name']}: block {b + 1}/{c['blocks']} t={s['t']:.0f}", flush=True
            )
            self.save()
        s["phase"] = "done"
        s["n_snapshots_per_block"] = per_block
        self.save()
        self.finish(done, acc.zg)

    def recorded_input(self) -> str:
        """The first leg's LAMMPS commands, and how often the run resumed."""
        first = self.dir / "in.lammps"
        text = first.read_text() if first.exists() else "\n".join(self.commands)
        legs = len(list(self.dir.glob("in.resume-*.lammps")))
        if "read_data" not in text:
            text = (
                "# (the first leg's commands were not kept; this leg resumed from "
                "a restart file; a fresh run reads the data file of the seed)\n" + text
            )
        if legs:
            text += f"# resumed {legs} time(s) from restart files (read_restart)\n"
        return text

    def finish(self, done: dict, zg: np.ndarray) -> None:
        c, s = self.case, self.state
        n = self.lmp.extract_global("nlocal")
        z = self.lmp.numpy.extract_atom("x")[:n, 2]
        mobile = self.lmp.numpy.extract_atom("type")[:n] == 1
        # grains past a plate (none since the reflecting planes at the plates)
        s["n_outside_gap"] = int(np.sum(mobile & ((z < 0) | (z > c["H"]))))
        keys = sorted({k.split("_", 1)[1] for k in done})
        profiles = {"z": zg}
        for key in keys:
            stack = np.stack([done[f"b{b}_{key}"] for b in range(c["blocks"])])
            profiles[key] = stack
        np.savez(self.dir / "profiles.npz", **profiles)
        meta = {
            "case": c,
            "contact": self.coef,
            "state": {k: v for k, v in s.items() if k != "series"},
            "series": s["series"],
            "lammps_version": self.lmp.version(),
            "lammps_input": self.recorded_input(),
            "components": list(COMPONENTS),
        }
        (self.dir / "meta.json").write_text(json.dumps(meta, indent=1))
        for f in ("restart.bin", "initial.data"):
            (self.dir / f).unlink(missing_ok=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case")
    ap.add_argument("--cases", type=Path, default=HERE / "cases.toml")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="runs folder")
    ap.add_argument(
        "--dest",
        type=Path,
        default=HERE.parent.parent / "granpde" / "datasets" / "dem",
        help="folder of the data set's files (default: the package's)",
    )
    ap.add_argument(
        "--no-netcdf", action="store_true", help="stop at profiles.npz, meta.json"
    )
    args = ap.parse_args(argv)
    case = load_case(args.case, args.cases)
    ensure_mpi_runtime()
    run = Run(case, args.out)
    if run.state["phase"] == "done":
        print(f"{case['name']}: already done ({run.dir})")
        return 0

    def stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        run.start()
        # the commands of this process; a resumed run records its own
        # the first leg's commands stay in in.lammps; a resumed leg (from
        # read_restart) adds in.resume-K.lammps
        first = run.dir / "in.lammps"
        legs = len(list(run.dir.glob("in.resume-*.lammps")))
        target = (
            first if not first.exists() else run.dir / f"in.resume-{legs + 1}.lammps"
        )
        target.write_text("\n".join(run.commands) + "\n")
        run.approach()
        run.sample()
        if not args.no_netcdf:
            # the data set's file, as to_netcdf.py CASE writes it
            import to_netcdf

            to_netcdf.main(
                [case["name"], "--out", str(args.out), "--dest", str(args.dest)]
            )
    except KeyboardInterrupt:
        msg = f"{case['name']}: interrupted at t={run.state['t']:.1f}; "
        print(msg + "start again to resume from the last restart", file=sys.stderr)
        return EXIT_INTERRUPT
    except Exception as exc:  # LAMMPS raises plain Exception
        if "ERROR" in str(exc):
            fail(f"case {case['name']}: LAMMPS failed: {exc}", EXIT_LAMMPS)
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
