"""A steady result: its Dataset and the solver's own interpolant of it.

:func:`make_profile_dataset` builds the Dataset of both steady methods;
:class:`SteadyInterpolant` is the one rebuild of a result's interpolant
(resampling, comparisons, peaks, means, warm starts).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..core.params import Params
from ..io.netcdf import derived_fields, param_attrs, var_attrs
from .collocation.interpolant import PiecewiseChebyshev

__all__ = [
    "MESH_ATTRS",
    "SteadyInterpolant",
    "make_profile_dataset",
    "resample_steady",
]

#: attributes that describe the collocation mesh of a result on its own nodes
MESH_ATTRS = ("element_edges", "degree")


def make_profile_dataset(
    p: Params,
    y: np.ndarray,
    U: np.ndarray,
    phi: np.ndarray,
    dU_dy: np.ndarray,
    dphi_dy: np.ndarray | None,
    settings: dict,
) -> xr.Dataset:
    """Profiles and derived fields on one coordinate ``y`` as a CF-style Dataset."""
    data = {"U": U, "phi": phi, "dU_dy": dU_dy}
    if dphi_dy is not None:
        data["dphi_dy"] = dphi_dy
    data.update(derived_fields(p, dU_dy, phi))
    ds = xr.Dataset(
        {
            name: ("y", np.asarray(v, dtype=float), var_attrs(name))
            for name, v in data.items()
        },
        coords={"y": ("y", np.asarray(y, dtype=float), var_attrs("y"))},
    )
    ds.attrs.update(param_attrs(p))
    ds.attrs.update(settings)
    ds.attrs.setdefault("status", "converged" if settings.get("converged") else "")
    return ds


class SteadyInterpolant:
    """The steady solver's own interpolant of a :func:`solve_steady` result.

    ``solve_bvp``'s solution is the cubic Hermite spline through the nodes with
    the node values and slopes, so evaluating these splines reproduces the
    solver's interpolant without solving again. A collocation result on its
    own nodes (with ``attrs["element_edges"]``) is rebuilt as its piecewise
    polynomials of ``attrs["degree"]`` (exact to round-off); a result
    resampled at other points is treated as a cubic Hermite spline. The one
    place that rebuilds it (resampling, comparisons, peaks, means, warm
    starts).

    Args:
        ds: a :func:`solve_steady` Dataset (with ``dU_dy`` and ``dphi_dy``).

    Raises:
        ValueError: ``ds`` lacks one of U, phi, dU_dy, dphi_dy on ``y``.
    """

    def __init__(self, ds: xr.Dataset):
        from scipy.interpolate import CubicHermiteSpline

        for name in ("U", "dU_dy", "phi", "dphi_dy"):
            if name not in ds or ds[name].dims != ("y",):
                msg = f"a solve_steady Dataset with {name}(y) is needed"
                raise ValueError(msg)
        self.dataset = ds
        self.y = ds["y"].values
        if "element_edges" in ds.attrs:
            # a collocation result on its own nodes: its piecewise polynomials
            edges = np.atleast_1d(np.asarray(ds.attrs["element_edges"], dtype=float))
            degree = int(ds.attrs["degree"])
            self.U = PiecewiseChebyshev.from_nodes(edges, degree, ds["U"].values)
            self.phi = PiecewiseChebyshev.from_nodes(edges, degree, ds["phi"].values)
            return
        self.U = CubicHermiteSpline(self.y, ds["U"].values, ds["dU_dy"].values)
        self.phi = CubicHermiteSpline(self.y, ds["phi"].values, ds["dphi_dy"].values)

    def peak_U(self) -> tuple[float, float]:
        """Peak velocity and its position (roots of U', not a grid point)."""
        roots = self.U.derivative().roots(extrapolate=False)
        # an identically flat piece (U = 0 at alpha = 0) has NaN "roots"
        candidates = np.concatenate([roots[np.isfinite(roots)], self.y])
        i = int(np.argmax(self.U(candidates)))
        return float(self.U(candidates[i])), float(candidates[i])

    def mean_phi(self) -> float:
        """(1/2) * integral of phi over [-1, 1], exact for the cubic pieces."""
        return float(self.phi.integrate(-1.0, 1.0) / 2)

    def Q(self) -> np.ndarray:
        """Q(y) = integral of phi from -1 to y, at the nodes."""
        return self.phi.antiderivative()(self.y)

    def resample(self, y: np.ndarray) -> xr.Dataset:
        """The result evaluated at the points ``y`` (the same as
        ``solve_steady(params, y=...)``)."""
        y = np.asarray(y, dtype=float)
        p = Params.from_attrs(self.dataset.attrs)
        # the mesh attributes describe the nodes only, not other points
        drop = _param_attr_names() | set(MESH_ATTRS)
        settings = {k: v for k, v in self.dataset.attrs.items() if k not in drop}
        U, phi = self.U, self.phi
        return make_profile_dataset(
            p, y, U(y), phi(y), U.derivative()(y), phi.derivative()(y), settings
        )


def _param_attr_names() -> set[str]:
    return set(param_attrs(Params()))


def resample_steady(ds: xr.Dataset, y: np.ndarray) -> xr.Dataset:
    """A steady result evaluated at other points ``y`` in [-1, 1]
    (:meth:`SteadyInterpolant.resample`)."""
    return SteadyInterpolant(ds).resample(y)
