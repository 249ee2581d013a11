"""What the two sensitivities share: the derivatives of the model's stresses
by its coefficients, and the arrays of a sensitivity.

tau is linear in B31 and B32, Tyy in Bp, Br and c = 2 M1 + M2: the derivative
is the model function itself with that coefficient 1 and the others 0; k, S
and phi_c enter nonlinearly: their derivatives are taken by the complex step
``Im f(p + i h) / h`` (h = 1e-30) through the same :mod:`granpde.core.model`
functions, exact to round-off (:func:`stress_derivative`). The finite-volume
sensitivity (:mod:`granpde.analysis.sensitivity`) evaluates them at the cell
centres, the collocation one (:mod:`granpde.analysis.sensitivity.collocation`)
at its nodes.
"""

from __future__ import annotations

import numpy as np

from ...core import model
from ...core.params import Params
from ...relaxation.grid import face_values

__all__ = [
    "COMPLEX_STEP",
    "STRESS_COEFFICIENTS",
    "SteadySensitivity",
    "check_names",
    "stress_derivative",
]

#: the step h of the complex-step derivatives
COMPLEX_STEP = 1e-30
#: the coefficients of :func:`stress_derivative`
STRESS_COEFFICIENTS = ("B31", "B32", "k", "Bp", "Br", "c", "S", "phi_c")


def stress_derivative(q: str, w, phi, p: Params) -> tuple:
    """(d(tau)/dq, d(Tyy)/dq) at shear rates w and volume fractions phi; None
    for a stress that does not depend on q.

    Args:
        q: one of :data:`STRESS_COEFFICIENTS` (``"c"``: c = 2 M1 + M2).
        w, phi: arrays of the shear rate and the volume fraction.
        p: the parameters.
    """
    h, c = COMPLEX_STEP, p.c_normal
    if q == "B31":
        return model.tau(w, phi, 1.0, 0.0, p.k), None
    if q == "B32":
        return model.tau(w, phi, 0.0, 1.0, p.k), None
    if q == "k":
        return model.tau(w, phi, p.B31, p.B32, p.k + 1j * h).imag / h, None
    if q == "Bp":
        return None, model.Tyy(w, phi, 1.0, 0.0, 0.0, p.S, p.phi_c)
    if q == "Br":
        return None, model.Tyy(w, phi, 0.0, 1.0, 0.0, p.S, p.phi_c)
    if q == "c":
        return None, model.Tyy(w, phi, 0.0, 0.0, 1.0, p.S, p.phi_c)
    if q == "S":
        return None, model.Tyy(w, phi, p.Bp, p.Br, c, p.S + 1j * h, p.phi_c).imag / h
    if q == "phi_c":
        return None, model.Tyy(w, phi, p.Bp, p.Br, c, p.S, p.phi_c + 1j * h).imag / h
    msg = f"stress_derivative: {q!r} is not one of {', '.join(STRESS_COEFFICIENTS)}"
    raise ValueError(msg)


def check_names(names) -> tuple[str, ...]:
    """The parameter names to differentiate by: all of :meth:`Params.names`
    for None, else :meth:`Params.parse_names` of them."""
    return Params.names() if names is None else Params.parse_names(names)


class SteadySensitivity:
    """Steady state of the discrete system and its parameter derivatives.

    Attributes:
        params: the parameters.
        n: number of cells.
        z: the steady interleaved state (see :mod:`granpde.relaxation.discretization`).
        phi: volume fraction at the n cell centres.
        U: velocity at the n + 1 faces (plates included, 0 there).
        dphi: array (len(names), n) of dphi/dp.
        dU: array (len(names), n + 1) of dU/dp (0 at the plates).
        names: the parameter names of the rows.
        residual: max-norm of the bordered steady system at ``z``.
        initial: ``z``, the warm start of a neighbouring steady state
            (:func:`granpde.analysis.sensitivity.finite_volume.steady_state`'s
            ``initial``).
    """

    def __init__(self, params, n, z, names, dz, residual):
        self.params, self.n, self.z, self.names = params, n, z, tuple(names)
        self.initial = z
        self.residual = residual
        self.phi = z[0::2].copy()
        self.U = face_values(z)
        self.dphi = dz[:, 0::2]
        self.dU = np.zeros((len(names), n + 1))
        self.dU[:, 1:-1] = dz[:, 1::2]
