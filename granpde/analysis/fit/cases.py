"""The cases of a joint fit: :class:`JointCase` (a measured profile with
its own alpha, N and G), :func:`make_case`, the scaling of the material's
coefficients by each case's half-gap (:data:`SCALING`), and the model of a
case (:func:`predict`) with its errors against the data
(:func:`profile_errors`).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from ...core.params import ParameterWarning, Params
from ...relaxation.grid import cell_centres, faces
from ..sensitivity.finite_volume import method_settings
from .data import load_profile_data
from .problem import _Problem

__all__ = [
    "JointCase",
    "make_case",
    "predict",
    "profile_errors",
    "SCALING",
    "MATERIAL",
]


#: the power of d / L that turns a material coefficient in grain units into
#: the model's dimensionless one (scaling "gap"); absent names: power 0
SCALING = {"B31": 1, "B32": 1, "k": 1, "M1": 2, "M2": 2}

#: the material coefficients a joint fit may free (the case parameters
#: alpha_deg, N and G are fixed per case)
MATERIAL = ("B31", "B32", "k", "M1", "M2", "Bp", "Br", "phi_c", "S")


@dataclass(frozen=True)
class JointCase:
    """One case of a joint fit: its data, fixed parameters and scaling.

    Attributes:
        name: the case's name.
        data: the profiles used (``y``, ``U`` and/or ``phi``), as
            ``granpde.analysis.fit.load_profile_data`` returns them.
        alpha_deg, N, G: the case's fixed parameters.
        length: the case's half-gap L in the length unit of the material
            coefficients (grain diameters for the DEM); 1 with scaling "none".
        u_scale: the case's largest |U| of the data: U's residuals are
            relative to it.
        source: the full Dataset it came from (None if built from arrays).
    """

    name: str
    data: xr.Dataset
    alpha_deg: float
    N: float
    G: float
    length: float
    u_scale: float
    source: xr.Dataset | None = field(default=None, repr=False, compare=False)

    def factor(self, name: str, scaling: str) -> float:
        """The case value of ``name`` over the shared value."""
        if scaling == "none":
            return 1.0
        return self.length ** (-SCALING.get(name, 0))

    def params(self, shared: Params, scaling: str) -> Params:
        """The case's dimensionless parameters for the shared coefficients."""
        values = {q: getattr(shared, q) * self.factor(q, scaling) for q in MATERIAL}
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=ParameterWarning)
            return shared.replace(
                alpha_deg=self.alpha_deg, N=self.N, G=self.G, **values
            )


def make_case(
    data: xr.Dataset | str | Path,
    *,
    name: str | None = None,
    alpha_deg: float | None = None,
    N: float | None = None,
    G: float | None = None,
    length: float | None = None,
    phi_min: float = 0.02,
    variables: Sequence[str] = ("U", "phi"),
    edge: float = 0.0,
) -> JointCase:
    """A ``JointCase`` from a data set of ``granpde.datasets`` or a file.

    The case parameters default to the Dataset's attributes (``alpha_deg``,
    ``N_measured`` else ``N``, ``G``, ``half_gap_L``; the DEM files have them).
    U is used only where the measured phi is at least ``phi_min`` (a velocity
    of almost no grains is noise); points closer than ``edge`` (in y) to a
    plate are left out of both variables.

    Raises:
        ValueError: a case parameter missing from both the arguments and the
            attributes, or no points left.
    """
    if isinstance(data, (str, Path)):
        data = xr.load_dataset(data)
    attrs = data.attrs
    given = {"alpha_deg": alpha_deg, "N": N, "G": G, "length": length}
    from_attrs = {
        "alpha_deg": attrs.get("alpha_deg"),
        "N": attrs.get("N_measured", attrs.get("N")),
        "G": attrs.get("G"),
        "length": attrs.get("half_gap_L", 1.0),
    }
    values = {}
    for key, value in given.items():
        value = from_attrs[key] if value is None else value
        if value is None:
            msg = (
                f"case {name or attrs.get('case', '?')}: {key} is neither given "
                "nor an attribute of the data"
            )
            raise ValueError(msg)
        values[key] = float(value)
    unknown = set(variables) - {"U", "phi"}
    if unknown or not variables:
        msg = f"variables must be a non-empty subset of ('U', 'phi'), got {variables}"
        raise ValueError(msg)
    y = data["y"].values
    keep = (y >= -1 + edge) & (y <= 1 - edge)
    out = {}
    if "phi" in data:
        phi = data["phi"].values
        ok_u = keep & np.isfinite(phi) & (phi >= phi_min)
    else:
        ok_u = keep
    for v in variables:
        mask = ok_u if v == "U" else keep
        vals = data[v].values
        mask = mask & np.isfinite(vals)
        if f"{v}_sigma" in data:
            sig = data[f"{v}_sigma"].values
            mask = mask & np.isfinite(sig) & (sig > 0)
        out[v] = mask
    # one y for both variables (fit's data layout): the points where all are kept
    mask = np.logical_and.reduce([out[v] for v in variables])
    if mask.sum() < 3:
        msg = f"case {name or attrs.get('case', '?')}: fewer than 3 points left"
        raise ValueError(msg)
    sub = xr.Dataset(
        {v: ("y", data[v].values[mask]) for v in variables},
        coords={"y": ("y", y[mask])},
    )
    for v in variables:
        if f"{v}_sigma" in data:
            sub[f"{v}_sigma"] = ("y", data[f"{v}_sigma"].values[mask])
    clean = load_profile_data(sub)
    u_scale = float(np.max(np.abs(clean["U"].values))) if "U" in clean else 1.0
    return JointCase(
        name=name or str(attrs.get("case", f"case{id(data)}")),
        data=clean,
        alpha_deg=values["alpha_deg"],
        N=values["N"],
        G=values["G"],
        length=values["length"],
        u_scale=u_scale if u_scale > 0 else 1.0,
        source=data,
    )


def predict(
    shared: Params,
    case: JointCase,
    *,
    scaling: str = "gap",
    n: int = 128,
    method: str = "collocation",
) -> dict:
    """The model of ``case`` for the shared coefficients ``shared``.

    Args:
        shared, case, scaling: the coefficients, the case and how they are
            scaled to it.
        n: cells of the grid of the returned profiles (finite-volume: of the
            discrete model).
        method: the model, as :func:`granpde.fit`'s: ``"collocation"`` (the
            solution's piecewise polynomials at the grid and at the data's
            points) or ``"finite-volume"`` (the discrete steady state at n
            cells, interpolated to the data's points).

    Returns a dict: ``y_face``, ``U`` (faces), ``y``, ``phi`` (cell centres),
    ``N1``, ``N2`` (cell centres, from the centred shear rate), ``U_data`` /
    ``phi_data`` at the case's data points, ``errors`` (``profile_errors``)
    and ``params`` (the case's dimensionless parameters).

    Raises:
        ValueError: an unknown method.
        NumericalError: the model has no steady state there.
    """
    p = case.params(shared, scaling)
    settings, n = method_settings(method, None, "predict", n=n)
    # the fit's own model at the data (fitted: collocation or finite volume)
    problem = _Problem(case.data, ["B31"], p, settings, n)
    s = problem._sensitivities(p)
    model = problem.fitted(s)
    yf, yc = faces(n), cell_centres(n)
    w = (np.diff(s.U) / (yf[1] - yf[0])) ** 2
    return {
        "y_face": yf,
        "U": s.U,
        "y": yc,
        "phi": s.phi,
        "N1": -2.0 * p.M1 * (s.phi + s.phi**2) * w,
        "N2": (2.0 * p.M1 + p.M2) * (s.phi + s.phi**2) * w,
        **{f"{v}_data": model[v] for v in model},
        "errors": profile_errors(case, model),
        "params": p,
    }


def profile_errors(case: JointCase, model: Mapping[str, np.ndarray]) -> dict:
    """U's relative L2 error and phi's max and rms errors at the data's points."""
    out = {}
    if "U" in case.data and "U" in model:
        d = case.data["U"].values
        out["U_rel_l2"] = float(np.linalg.norm(model["U"] - d) / np.linalg.norm(d))
    if "phi" in case.data and "phi" in model:
        e = model["phi"] - case.data["phi"].values
        out["phi_max"] = float(np.max(np.abs(e)))
        out["phi_rms"] = float(np.sqrt(np.mean(e**2)))
    return out
