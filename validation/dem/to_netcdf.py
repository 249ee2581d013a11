"""Turn a finished DEM case (profiles.npz, meta.json) into the data set's file.

    python validation/dem/to_netcdf.py CASE [--out RUNS] [--dest FOLDER]

Writes ``FOLDER/dem-CASE.nc`` (default: granpde/datasets/dem/ of this
checkout), CF-1.11, through :func:`granpde.io.netcdf.write_netcdf`, and
refreshes the summary table ``FOLDER/summary.csv``.

Units: the DEM's, grain diameter d = 1, grain density rho_p = 1, g = 1. They
are the model's dimensionless units with the velocity scale u0 = sqrt(g d), the
stress scale rho_p g d and the half-gap L = H / 2 as length (y = z / L - 1),
so that G = L / d (docs/dem.md).

Every profile is the mean of the block profiles, with its standard error
(``*_sigma``: the standard deviation of the block means over sqrt(blocks)).
The LAMMPS coordinates map to the model's as x -> x (along the flow),
z -> y (across the gap), y -> z (across the flow).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import xarray as xr

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(ROOT))

from granpde.datasets.coarse_grain import COMPONENTS, remove_shear_broadening  # noqa: E402
from granpde.io.netcdf import write_netcdf  # noqa: E402

DEFAULT_OUT = Path("/work/dem-runs")
DEFAULT_DEST = ROOT / "granpde" / "datasets" / "dem"

# LAMMPS component -> the model's name (LAMMPS z is the model's y, y its z)
STRESSES = {
    "Txx": ("xx", "normal stress along the flow"),
    "Tyy": ("zz", "normal stress across the gap"),
    "Tzz": ("yy", "normal stress across the flow (vorticity direction)"),
    "Txy": ("xz", "shear stress"),
}

#: the columns of summary.csv
SUMMARY = (
    "name", "alpha_deg", "N", "H", "G", "n_grains", "steady", "t_steady",
    "t_total", "wall_time_s", "cpu_time_s", "U_max", "phi_max",
)  # fmt: skip


def _mean_se(stack: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = stack.shape[0]
    return stack.mean(axis=0), stack.std(axis=0, ddof=1) / math.sqrt(n)


def build(run_dir: Path) -> xr.Dataset:
    """The Dataset of one finished case directory."""
    p = dict(np.load(run_dir / "profiles.npz"))
    meta = json.loads((run_dir / "meta.json").read_text())
    case, state, contact = meta["case"], meta["state"], meta["contact"]
    # the kernel's shear broadening out of every block's kinetic stress
    fixed = [
        remove_shear_broadening(
            {k: p[k][b] for k in p if k != "z"}, p["z"], float(case["width"])
        )
        for b in range(p["phi"].shape[0])
    ]
    for key in ("stress_kinetic", "stress", "temperature"):
        p[key] = np.stack([f[key] for f in fixed])
    H = float(case["H"])
    L = H / 2.0
    z = p["z"]
    y = z / L - 1.0
    comp = {c: i for i, c in enumerate(meta["components"])}
    assert tuple(meta["components"]) == COMPONENTS
    dims = ("y",)
    data: dict[str, tuple] = {}

    def add(name, stack, long_name, units="1"):
        mean, se = _mean_se(stack)
        data[name] = (dims, mean, {"long_name": long_name, "units": units})
        data[f"{name}_sigma"] = (
            dims,
            se,
            {
                "long_name": f"standard error of the {long_name} (block averages)",
                "units": units,
            },
        )

    add("phi", p["phi"], "volume fraction")
    add("U", p["u"][:, 0, :], "velocity along the plates")
    add("V_normal", p["u"][:, 2, :], "velocity across the gap (zero in steady flow)")
    s = p["stress"]
    for name, (c, long_name) in STRESSES.items():
        add(name, s[:, comp[c], :], f"{long_name}, Cauchy, tension positive")
    add(
        "N1",
        s[:, comp["xx"], :] - s[:, comp["zz"], :],
        "first normal stress difference Txx - Tyy",
    )
    add(
        "N2",
        s[:, comp["zz"], :] - s[:, comp["yy"], :],
        "second normal stress difference Tyy - Tzz",
    )
    add(
        "Tyy_kinetic",
        p["stress_kinetic"][:, comp["zz"], :],
        "kinetic (streaming) part of Tyy",
    )
    add(
        "granular_temperature",
        p["temperature"],
        "granular temperature (velocity fluctuation variance / 3)",
    )
    add(
        "rho_unreflected",
        p["rho_plain"],
        "mass density with the kernel not reflected at the plates",
    )
    series = meta["series"]
    Y_NAME = "position across the gap (bottom plate y = -1, top plate y = 1)"
    Z_NAME = "height above the bottom plate's grain centres, in grain diameters"
    T_NAME = "DEM time since the start, in sqrt(d/g)"
    coords = {
        "y": (dims, y, {"long_name": Y_NAME, "units": "1"}),
        "z_dem": (dims, z, {"long_name": Z_NAME, "units": "1"}),
        "t_series": (
            ("t_series",),
            np.asarray(series["t"]),
            {"long_name": T_NAME, "units": "1"},
        ),
    }
    data["series_U"] = (
        ("t_series",),
        np.asarray(series["vx"]),
        {"long_name": "mean velocity of the grains along the flow", "units": "1"},
    )
    data["series_ke"] = (
        ("t_series",),
        np.asarray(series["ke"]),
        {"long_name": "kinetic energy per grain", "units": "1"},
    )
    data["series_zc"] = (
        ("t_series",),
        np.asarray(series["zc"]),
        {"long_name": "height of the grains' centre of mass", "units": "1"},
    )
    phi_mean = float(np.trapezoid(data["phi"][1], z) / H)
    attrs = {
        "title": f"DEM of grains between two rough inclined plates: {case['name']}",
        "case": case["name"],
        "alpha_deg": float(case["alpha"]),
        "N": float(case["N"]),
        "N_measured": phi_mean,
        "G": L,
        "gap_H": H,
        "half_gap_L": L,
        "velocity_scale": "sqrt(g d)",
        "stress_scale": "rho_p g d",
        "length_scale": "half gap L = H / 2 (y = z / L - 1)",
        "steady": int(bool(state["steady"])),
        "t_steady": float(state["t_steady"]),
        "t_total": float(state["t"]),
        "wall_time_s": float(state["wall_time"]),
        "cpu_time_s": float(state["cpu_time"]),
        "blocks": int(case["blocks"]),
        "snapshots_per_block": int(state["n_snapshots_per_block"]),
        "sample_time": float(case["sample_time"]),
        "n_grains": int(state["n_flow"]),
        # -1: not recorded (the cases run before the count and the plates'
        # reflecting planes: a few small grains could pass a plate)
        "n_grains_outside_gap": int(state.get("n_outside_gap", -1)),
        "n_plate_grains_bottom": int(state["n_wall_bottom"]),
        "n_plate_grains_top": int(state["n_wall_top"]),
        "seed": int(case["seed"]),
        "Lx": float(case["Lx"]),
        "Ly": float(case["Ly"]),
        "polydispersity": float(case["polydispersity"]),
        "kn": float(contact["kn"]),
        "kt": float(contact["kt"]),
        "gamma_n": float(contact["gamma_n"]),
        "gamma_t": float(contact["gamma_t"]),
        "restitution": float(case["restitution"]),
        "friction": float(case["friction"]),
        "timestep": float(contact["dt"]),
        "collision_time": float(contact["t_collision"]),
        "kernel": (
            "Gaussian, reflected at the plates for mass-like fields; contact "
            "stress by the branch-vector line integral; kinetic stress without "
            "the kernel's shear broadening"
        ),
        "kernel_width": float(case["width"]),
        "steady_test": (
            f"halves of the last {case['steady_window']} sqrt(d/g) of mean "
            "velocity, kinetic energy and centre-of-mass height agree within 2 "
            f"standard errors + {case['steady_rtol']} of the mean"
            + ("" if "drift" not in str(state.get("steady_checks", ""))
               else f"; the mean velocity drifts less than {case['steady_rtol']}")
        ),
        "lammps_version": str(meta["lammps_version"]),
        "lammps_input": meta["lammps_input"],
        "comment": (
            "Profiles in the DEM's units (d = rho_p = g = 1), which are the model's "
            "dimensionless units with u0 = sqrt(g d) and length L = H/2; *_sigma are "
            "standard errors of block means."
        ),
    }  # fmt: skip
    return xr.Dataset(data, coords=coords, attrs=attrs)


def summary_row(ds: xr.Dataset) -> dict:
    """The summary table's row of one case file."""
    a = ds.attrs
    return {
        "name": a["case"],
        "alpha_deg": a["alpha_deg"],
        "N": a["N"],
        "H": a["gap_H"],
        "G": a["G"],
        "n_grains": a["n_grains"],
        "steady": a["steady"],
        "t_steady": round(a["t_steady"], 1),
        "t_total": round(a["t_total"], 1),
        "wall_time_s": round(a["wall_time_s"], 1),
        "cpu_time_s": round(a["cpu_time_s"], 1),
        "U_max": round(float(ds["U"].max()), 4),
        "phi_max": round(float(ds["phi"].max()), 4),
    }


def write_summary(dest: Path) -> Path:
    """Rewrite ``dest/summary.csv`` from the case files in ``dest``."""
    rows = []
    for f in sorted(dest.glob("dem-*.nc")):
        with xr.open_dataset(f) as ds:
            rows.append(summary_row(ds))
    path = dest / "summary.csv"
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=SUMMARY)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--dest", type=Path, default=DEFAULT_DEST)
    args = ap.parse_args(argv)
    run_dir = args.out / args.case
    if not (run_dir / "profiles.npz").exists():
        print(
            f"to_netcdf: {run_dir} has no profiles.npz (not finished)", file=sys.stderr
        )
        return 2
    ds = build(run_dir)
    args.dest.mkdir(parents=True, exist_ok=True)
    path = write_netcdf(
        ds,
        args.dest / f"dem-{args.case}.nc",
        overwrite=True,
        title=ds.attrs["title"],
        history=f"validation/dem/to_netcdf.py {args.case}",
    )
    write_summary(args.dest)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
