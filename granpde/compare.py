"""compare: cross-validate the relaxation against the steady solver."""

from __future__ import annotations

import numpy as np
import xarray as xr

from .params import Params
from .steady import SteadyInterpolant, solve_steady
from .storage import dimensionless, last_frame

__all__ = ["compare"]


def compare(relaxed: xr.Dataset, steady: xr.Dataset | None = None) -> xr.Dataset:
    """Differences between a relaxed (last frame) and a steady solution.

    The steady profiles are interpolated onto the relaxation's points (U at the
    faces, phi at the cell centres) with cubic Hermite splines that use the
    steady solver's own derivatives, so interpolation adds far less than the
    relaxation's discretisation error.

    Args:
        relaxed: a :func:`granpde.relax` result.
        steady: a :func:`granpde.solve_steady` result for the same parameters
            (solved here with the default :class:`~granpde.SteadySettings`, whose
            error is far below the relaxation's, if omitted).

    Returns:
        Dataset of scalars ``max_abs_dU``, ``rms_dU``, ``max_rel_dU`` (relative
        to max |U|), ``max_abs_dphi``, ``rms_dphi``, with the parameters and n
        in ``attrs``.

    Raises:
        ValueError: the two results are for different parameters.
    """
    p = Params.from_attrs(relaxed.attrs)
    if steady is None:
        steady = solve_steady(p)
    q = Params.from_attrs(steady.attrs)
    if p != q:
        msg = f"compare: relaxed result is for {p!r} but steady result for {q!r}"
        raise ValueError(msg)
    U, phi = last_frame(relaxed, "U"), last_frame(relaxed, "phi")
    y_U = U[U.dims[0]].values
    y_phi = phi[phi.dims[0]].values
    spline = SteadyInterpolant(steady)
    dU = U.values - spline.U(y_U)
    dphi = phi.values - spline.phi(y_phi)
    Umax = float(np.max(np.abs(steady["U"].values)))
    out = {
        "max_abs_dU": float(np.max(np.abs(dU))),
        "rms_dU": float(np.sqrt(np.mean(dU**2))),
        "max_rel_dU": float(np.max(np.abs(dU)) / Umax) if Umax > 0 else float("nan"),
        "max_abs_dphi": float(np.max(np.abs(dphi))),
        "rms_dphi": float(np.sqrt(np.mean(dphi**2))),
    }
    long_names = {
        "max_abs_dU": "max |U_relax - U_steady|",
        "rms_dU": "rms of U_relax - U_steady",
        "max_rel_dU": "max |U_relax - U_steady| / max |U_steady|",
        "max_abs_dphi": "max |phi_relax - phi_steady|",
        "rms_dphi": "rms of phi_relax - phi_steady",
    }
    ds = xr.Dataset({k: ((), v, dimensionless(long_names[k])) for k, v in out.items()})
    ds.attrs.update(p.as_dict())
    ds.attrs["n"] = int(relaxed.attrs.get("n", phi.size))
    return ds
