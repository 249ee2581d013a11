"""The relaxation as a py-pde PDE.

:class:`GranularFlowPDE` is the transient x-momentum equation plus the
pseudo-time relaxation of the y-balance (the operator is
:mod:`granpde.relaxation.discretization`). Its state is a
:class:`pde.FieldCollection` of two scalar fields on ``CartesianGrid([[-1, 1]],
n)``, ``phi`` at the cell centres and ``U`` at each cell's lower face (the storage
of :mod:`granpde.relaxation.grid`).

The PDE provides ``evolution_rate`` and ``make_evolution_rate``, so that
py-pde's own solvers (explicit Runge-Kutta, ``ScipySolver``) run it; granpde's
compiled solvers ``"ros2"`` and ``"ptc"`` are in :mod:`granpde.relaxation.solvers`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from pde import FieldCollection, PDEBase

from ..core.params import Params
from .discretization import coefficients, evaluate, relative_residual
from .grid import face_position, state_to_z, z_to_state

__all__ = ["GranularFlowPDE", "rate_data"]


@numba.njit(cache=True, error_model="numpy")
def rate_data(data, coef):
    """The evolution rate of state data of shape (2, n), in the same storage."""
    z = state_to_z(data)
    f = np.empty_like(z)
    R = np.empty((2, data.shape[1] - 1))
    evaluate(z, coef, f, R)
    out = np.empty_like(data)
    z_to_state(f, out)
    return out


class GranularFlowPDE(PDEBase):
    """Transient x-momentum and pseudo-time y-relaxation on a staggered grid.

    Args:
        params: the model parameters.
        mobility: scale of the particle mobility m(phi) = mobility * phi. It sets
            the pseudo-time of the phi relaxation, not the steady state.
    """

    def __init__(self, params: Params, mobility: float = 1.0):
        super().__init__()
        if not (math.isfinite(mobility) and mobility > 0):
            msg = f"mobility={mobility!r} must be a positive number"
            raise ValueError(msg)
        self.params = params
        self.mobility = float(mobility)
        self.coef = coefficients(params, self.mobility)

    def evolution_rate(self, state: FieldCollection, t: float = 0) -> FieldCollection:
        rate = state.copy()
        rate.data[...] = rate_data(np.ascontiguousarray(state.data), self.coef)
        return rate

    def make_evolution_rate(self, state, backend) -> Callable:
        coef = self.coef

        @numba.njit(error_model="numpy")
        def pde_rhs(state_data, t=0.0):
            return rate_data(state_data, coef)

        return pde_rhs

    def residual(self, state: FieldCollection) -> tuple[float, float]:
        """Relative residual of both balances and the face position where it peaks."""
        z = state_to_z(state.data)
        f = np.empty_like(z)
        R = np.empty((4, state.grid.shape[0] - 1))
        evaluate(z, self.coef, f, R)
        res, where = relative_residual(z, R, self.params.G)
        return float(res), face_position(where, state.grid.shape[0])
