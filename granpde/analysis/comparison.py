"""compare: cross-validate the relaxation against the steady solver."""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..core import norms
from ..core.params import Params
from ..io.netcdf import dimensionless, last_frame
from ..io.rows import DIFFERENCES
from ..steady.solve import SteadyInterpolant, solve_steady

__all__ = ["compare", "profile_error"]


def profile_error(U, phi, U_ref, phi_ref, *, U_scale=None) -> tuple[float, float]:
    """(max |U - U_ref| / max |U_ref|, max |phi - phi_ref|) at common points.

    The one error measure of granpde (:func:`granpde.core.norms.profile_error`,
    which the collocation's error estimate uses too): :func:`compare`,
    ``granpde bench``, the benchmarks and the tests use it; a single figure
    of merit is the larger of the two.

    Args:
        U: velocity at the points.
        phi: volume fraction at the same points.
        U_ref: reference velocity there.
        phi_ref: reference volume fraction there.
        U_scale: the velocity scale (default max |U_ref| at the points; the
            steady solver's mesh maximum when the points are a coarser grid).

    Returns:
        The relative velocity error and the absolute volume-fraction error. A
        zero velocity scale gives a relative error of 0 where U equals U_ref,
        else infinity (a relative error against nothing is unbounded).
    """
    return norms.profile_error(U, phi, U_ref, phi_ref, U_scale=U_scale)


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
