"""The finite-volume steady problem of a branch: :class:`FiniteVolumeSteady`,
the relaxation's staggered finite-volume steady system on ``n`` cells
(``f(z) = 0`` with ``mean(phi) = N``, second order in 1/n).
"""

from __future__ import annotations

import math

import numpy as np

from ...core.checks import SettingsError
from ...core.params import (
    Params,
)
from ...relaxation import discretization as disc
from ...relaxation import fv_steady as fv
from ...relaxation.grid import cell_centres, face_values, faces
from ...settings.relax import RelaxSettings

__all__ = [
    "FiniteVolumeSteady",
]

#: below this smallest/largest pivot of B's banded LU a finite-volume branch
#: hands B to the continuation as a sparse matrix (near a fold, where the
#: block elimination of a factored B loses accuracy); the base case at alpha
#: 20, 50 and 80 has ratios of 4e-4 to 1e-2 (n = 64-256), a fold drives one to 0
_FOLD_PIVOT_RATIO = 1e-9


class FiniteVolumeSteady:
    """The relaxation's steady system on ``n`` cells as a continuation problem.

    Unknowns: the interleaved ``z = [phi_0, U_1, ..., phi_{n-1}]`` of
    :mod:`granpde.relaxation.discretization`; residual: the rate ``f(z)`` with
    its last phi row replaced by the mean constraint
    (:func:`granpde.relaxation.fv_steady.residual`),
    Jacobian exact, factored as banded + border (:meth:`jacobian`).
    """

    name = "finite-volume"

    def __init__(self, n: int = 256):
        self.n = _grid_cells("n", n).n

    def start(self, params: Params, z0: np.ndarray | None = None) -> np.ndarray:
        """The steady state at ``params`` (ptc and Newton, or Newton from z0)."""
        return fv.steady_state(params, RelaxSettings(n=self.n), z0).z

    def residual(self, z: np.ndarray, params: Params) -> np.ndarray:
        return fv.residual(z, disc.coefficients(params), params.N)

    def jacobian(self, z: np.ndarray, params: Params):
        """B factored (banded + its mean row: an object with ``solve``, which
        :func:`~granpde.analysis.continuation.trace` borders by block elimination),
        or as a sparse matrix where it is near singular (a fold: the sparse
        LU of the whole bordered matrix there). The banded LU is 10-30 times
        cheaper than the sparse one (``benchmarks/banded.py``)."""
        coef = disc.coefficients(params)
        jac = fv.SteadyJacobian.at(z, coef)
        try:
            if jac.bordered.pivot_ratio > _FOLD_PIVOT_RATIO:
                return jac
        except fv.FiniteVolumeSteadyError:
            pass
        return fv.bordered_jacobian(z, coef)

    def profiles(self, z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """U (from the faces) and phi (from the cells, extrapolated linearly
        over the half cells at the plates) at the points y, linearly."""
        n = (z.size + 1) // 2
        U = np.interp(y, faces(n), face_values(z))
        yc, phi = cell_centres(n), z[0::2]
        out = np.interp(y, yc, phi)
        lo, hi = y < yc[0], y > yc[-1]
        out[lo] = phi[0] + (y[lo] - yc[0]) * (phi[1] - phi[0]) / (yc[1] - yc[0])
        out[hi] = phi[-1] + (y[hi] - yc[-1]) * (phi[-1] - phi[-2]) / (yc[-1] - yc[-2])
        return U, out

    def error_estimate(self, z: np.ndarray, params: Params) -> float:
        return math.nan  # not available: second order in 1/n

    def needs_remesh(self, z: np.ndarray, params: Params) -> bool:
        return False


def _grid_cells(name: str, n) -> RelaxSettings:
    """``RelaxSettings(n=n)`` for the argument ``name`` of a branch: a bad
    value is a :class:`~granpde.core.errors.SettingsError` naming that argument
    (not RelaxSettings' field ``n``).

    Raises:
        SettingsError: ``n`` is not an integer in the range RelaxSettings allows.
    """
    try:
        return RelaxSettings(n=n)
    except SettingsError as err:
        msg = (
            f"branch: {name}={n!r} is not allowed: must be {err.allowed} "
            "(cells of a finite-volume grid)"
        )
        raise type(err)(msg, name=name, value=n, allowed=err.allowed) from None
