"""Synthetic profile data for fit: the model's profiles at a known truth,
with or without noise, as a Dataset or a CSV file. The model is fit's
default, the collocation solution at the data's points (the same code path
as the fit's model, so no discretisation bias), or the finite-volume
steady state at n cells interpolated linearly (``method="finite-volume"``,
for fits with that method)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from granpde import Params
from granpde.analysis.fit import interpolation_matrix
from granpde.analysis.sensitivity import (
    collocation_sensitivities,
    steady_sensitivities,
)
from helpers.fit import write_csv

N_CELLS = 128
TRUTH = Params(B31=1.3, Br=-12.0)
#: the FitWarning of a parameter with a standard error larger than itself
UNDET = "is not determined to better than 100%"
Y = np.linspace(-0.98, 0.98, 40)


def model_profiles(p: Params, y, method="collocation", n=N_CELLS):
    """(U, phi) of the fit's model of ``method`` at y: the collocation at the
    points, or the finite-volume steady state at n cells interpolated."""
    if method == "collocation":
        at = collocation_sensitivities(p, ["B31"], estimate=False).at(y)
        return at["U"][0], at["phi"][0]
    s = steady_sensitivities(p, ["B31"], n=n)
    U = interpolation_matrix(y, np.linspace(-1, 1, n + 1)) @ s.U
    phi = interpolation_matrix(y, -1 + (np.arange(n) + 0.5) * 2 / n) @ s.phi
    return U, phi


def synthetic(
    p: Params, y=Y, noise=None, seed=0, n=N_CELLS, method="collocation"
) -> xr.Dataset:
    """Profiles of the model of ``method`` at y (finite-volume: at n cells);
    with noise (sigma_U, sigma_phi)."""
    U, phi = model_profiles(p, y, method, n)
    data = {"U": ("y", U), "phi": ("y", phi)}
    if noise is not None:
        rng = np.random.default_rng(seed)
        sU, sphi = noise
        data["U"] = ("y", U + sU * rng.normal(size=y.size))
        data["phi"] = ("y", phi + sphi * rng.normal(size=y.size))
        data["U_sigma"] = ("y", np.full(y.size, sU))
        data["phi_sigma"] = ("y", np.full(y.size, sphi))
    return xr.Dataset(data, coords={"y": y})


def csv_data(tmp_path: Path) -> Path:
    """Noisy profiles at :data:`TRUTH` as the CSV file ``tmp_path/d.csv``."""
    data = synthetic(TRUTH, noise=(3e-4, 0.005), seed=1)
    return Path(write_csv(data, tmp_path / "d.csv"))
