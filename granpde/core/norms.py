"""The one error measure of two steady profiles: max(|U - U*| / max|U*|, |phi - phi*|).

:func:`profile_error` is used by :func:`granpde.compare` (the relaxation
against the steady solution), ``granpde bench``, the benchmarks and by the
collocation solver's error estimate
(:func:`granpde.steady.collocation.adapt.element_differences`,
:func:`granpde.steady.collocation.problem.difference`).

Zero velocity (``max|U*| = 0``, e.g. ``alpha = 0``): the relative velocity
error is 0 where U equals U* everywhere and infinity otherwise (a relative
error against nothing is unbounded). Everywhere else it is the plain quotient.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["relative", "profile_error", "combined_error"]


def relative(difference, scale: float):
    """``difference / scale`` with the zero-velocity convention of this module.

    Args:
        difference: a non-negative number or array (a max |U - U*|).
        scale: the velocity scale max|U*| (>= 0).

    Returns:
        The quotient; for ``scale == 0``: 0 where the difference is 0, else
        infinity (float or array like ``difference``).
    """
    if scale > 0:
        return difference / scale
    if np.ndim(difference) == 0:
        return 0.0 if difference == 0 else math.inf
    d = np.asarray(difference, dtype=float)
    return np.where(d == 0, 0.0, math.inf)


def profile_error(U, phi, U_ref, phi_ref, *, U_scale=None, axis=None):
    """(max |U - U_ref| / max |U_ref|, max |phi - phi_ref|) at common points.

    Args:
        U: velocity at the points.
        phi: volume fraction at the same points.
        U_ref: reference velocity there.
        phi_ref: reference volume fraction there.
        U_scale: the velocity scale (default max |U_ref| over all points).
        axis: the axis the maxima are taken along (default: all; e.g. 1 for
            one error per row of (rows, points) arrays).

    Returns:
        The relative velocity error and the absolute volume-fraction error
        (floats, or arrays along the rows with ``axis``); a zero velocity
        scale as in :func:`relative`.
    """
    U, U_ref = np.asarray(U, dtype=float), np.asarray(U_ref, dtype=float)
    dU = np.max(np.abs(U - U_ref), axis=axis)
    scale = float(np.max(np.abs(U_ref))) if U_scale is None else float(U_scale)
    dphi = np.max(
        np.abs(np.asarray(phi, dtype=float) - np.asarray(phi_ref, dtype=float)),
        axis=axis,
    )
    if axis is None:
        return relative(float(dU), scale), float(dphi)
    return relative(dU, scale), dphi


def combined_error(U, phi, U_ref, phi_ref, *, U_scale=None, axis=None):
    """The larger of the two parts of :func:`profile_error`: the single figure
    of merit max(|U - U*| / max|U*|, |phi - phi*|) (a float, or per row with
    ``axis``)."""
    eU, ephi = profile_error(U, phi, U_ref, phi_ref, U_scale=U_scale, axis=axis)
    if axis is None:
        return max(eU, ephi)
    return np.maximum(eU, ephi)
