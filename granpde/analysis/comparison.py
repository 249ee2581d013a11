"""compare: cross-validate the relaxation against the steady solver."""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..core.norms import profile_error
from ..core.params import Params
from ..io.netcdf import dimensionless, last_frame
from ..io.rows import DIFFERENCES
from ..steady.solve import SteadyInterpolant, solve_steady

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
        Dataset of the scalars of :data:`DIFFERENCES` (``diff_max_U``,
        ``diff_rms_U``, ``diff_max_rel_U`` relative to the steady max |U| by
        :func:`profile_error`, ``diff_max_phi``, ``diff_rms_phi``), with the
        parameters and n in ``attrs``.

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
    U_ref, phi_ref = spline.U(y_U), spline.phi(y_phi)
    dU, dphi = U.values - U_ref, phi.values - phi_ref
    rel_U, max_phi = profile_error(
        U.values, phi.values, U_ref, phi_ref, U_scale=np.max(np.abs(steady["U"].values))
    )
    out = {
        "diff_max_U": float(np.max(np.abs(dU))),
        "diff_rms_U": float(np.sqrt(np.mean(dU**2))),
        "diff_max_rel_U": rel_U,
        "diff_max_phi": max_phi,
        "diff_rms_phi": float(np.sqrt(np.mean(dphi**2))),
    }
    ds = xr.Dataset({k: ((), v, dimensionless(DIFFERENCES[k])) for k, v in out.items()})
    ds.attrs.update(p.as_dict())
    ds.attrs["n"] = int(relaxed.attrs.get("n", phi.size))
    return ds
