"""The staggered finite-volume operator and its Jacobians, compiled with numba.

Grid: ``n`` cells of width ``dy = 2/n`` on [-1, 1]. The volume fraction lives at
cell centres ``y_j`` (j = 0..n-1), the velocity at cell faces ``y_face_i``
(i = 0..n, plates at i = 0 and i = n where U = 0). Shear rate, shear stress and
normal stress are evaluated at cell centres from the two neighbouring face
velocities; the balances are then taken at interior faces::

    dU_i/dt   = [ (tau_i - tau_{i-1}) / dy + phi_f G sin(alpha) ] / phi_f
    J_i       = m(phi_f) [ (Tyy_i - Tyy_{i-1}) / dy - phi_f G cos(alpha) ]
    dphi_j/dt = -(J_{j+1} - J_j) / dy,        J_0 = J_n = 0

with ``phi_f`` the average of the two cells beside face i. This arrangement lets
the shear stress *see* an odd-even mode of phi, which the collocated scheme hides
(a checkerboard instability, see ``docs/numerics.md``). The flux form keeps the
sum of phi, hence the mean N, constant to round-off.

The unknowns are interleaved, ``z = [phi_0, U_1, phi_1, U_2, ..., U_{n-1},
phi_{n-1}]`` (length 2n - 1, :mod:`granpde.relaxation.grid`), which makes the Jacobian
banded with three sub- and three super-diagonals (stored as
:mod:`granpde.relaxation.banded` expects). Everything here is compiled once
per process (and cached on disk); parameters are passed as data
(:func:`coefficients`), so a sweep over parameters never recompiles. The time
integrators built on this operator are in :mod:`granpde.relaxation.integrators`.
"""

from __future__ import annotations

import numba
import numpy as np

from ..core import model
from ..core.model import (
    I_GX,
    I_GY,
)
from ..core.params import Params
from .banded import KL, KU

__all__ = [
    "I_G",
    "I_MOBILITY",
    "coefficients",
    "evaluate",
    "ROUNDOFF",
    "relative_residual",
    "jacobian_banded",
    "jacobian_analytic",
]

_NCOLORS = KL + KU + 1

# error_model="numpy": a division by zero gives inf/nan (caught as a failure by
# the callers), not a ZeroDivisionError from inside a kernel
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_tau_derivs = model.tau_derivs
_Tyy_derivs = model.Tyy_derivs


#: the relaxation's own entries of the coefficient array, after the model's
#: (:func:`granpde.core.model.coefficients`): the mobility of the phi
#: relaxation and G, the weight of :func:`relative_residual`. numba reads
#: these module-level ints as compile-time constants.
I_MOBILITY = model.N_COEFFICIENTS
I_G = model.N_COEFFICIENTS + 1


def coefficients(p: Params, mobility: float = 1.0) -> np.ndarray:
    """Parameters as the float array every kernel takes: the model's
    (:func:`granpde.core.model.coefficients`), then ``coef[I_MOBILITY]`` and
    ``coef[I_G]``."""
    return model.coefficients(p, mobility, p.G)


@_jit
def _stresses(w, phi, coef):
    """tau and Tyy at a cell centre from the coefficient array."""
    return model.stresses(w, phi, *model.material(coef))


@_jit
def evaluate(z, coef, f, R):
    """Evolution rate ``f = dz/dt`` and the balance residuals.

    ``R[0, i-1]`` is the x-balance d(tau)/dy + phi G sin(alpha) and ``R[1, i-1]``
    the y-balance d(Tyy)/dy - phi G cos(alpha), both at interior face i. If R has
    four rows, ``R[2]`` and ``R[3]`` receive the magnitudes of the terms of each
    balance (their round-off scale), for :func:`relative_residual`.
    """
    scales = R.shape[0] >= 4
    n = (z.size + 1) // 2
    dy = 2.0 / n
    gx, gy, mob = coef[I_GX], coef[I_GY], coef[I_MOBILITY]
    tau_prev = 0.0
    T_prev = 0.0
    J_prev = 0.0  # no flux through the bottom plate
    for j in range(n):
        U_lo = z[2 * j - 1] if j > 0 else 0.0
        U_hi = z[2 * j + 1] if j < n - 1 else 0.0
        phi = z[2 * j]
        tau, T = _stresses((U_hi - U_lo) / dy, phi, coef)
        if j > 0:
            phi_f = 0.5 * (z[2 * j - 2] + phi)
            rx = (tau - tau_prev) / dy + phi_f * gx
            ry = (T - T_prev) / dy - phi_f * gy
            R[0, j - 1] = rx
            R[1, j - 1] = ry
            if scales:
                R[2, j - 1] = (abs(tau) + abs(tau_prev)) / dy + phi_f * abs(gx)
                R[3, j - 1] = (abs(T) + abs(T_prev)) / dy + phi_f * abs(gy)
            f[2 * j - 1] = rx / phi_f
            J = mob * phi_f * ry
            f[2 * j - 2] = -(J - J_prev) / dy
            J_prev = J
        tau_prev = tau
        T_prev = T
    f[2 * n - 2] = J_prev / dy  # no flux through the top plate


#: round-off allowance of a balance, in units of machine epsilon times the
#: magnitude of its terms
ROUNDOFF = 64.0 * 2.220446049250313e-16


@_jit
def relative_residual(z, R, G):
    """Steady-state measure of both balances, and the face where it peaks.

    Each balance at face i, less its round-off allowance ``ROUNDOFF * |terms|``,
    is divided by the local weight ``G phi_f``: a residual per unit mass
    relative to gravity. Local weighting matters where phi is tiny (dilute
    layers at high G): there the shear rate follows tau / phi, so a residual
    small against the *largest* weight can still leave U wrong by percents. R
    must have the four rows written by :func:`evaluate`.
    """
    worst = 0.0
    where = 0
    for i in range(R.shape[1]):
        weight = G * 0.5 * (z[2 * i] + z[2 * i + 2])
        for b in range(2):
            v = max(abs(R[b, i]) - ROUNDOFF * R[b + 2, i], 0.0) / weight
            if not v <= worst:  # also catches NaN
                worst = v
                where = i + 1
    return worst, where


@_jit
def jacobian_banded(z, f0, coef, band, work_z, work_f, R):
    """Banded Jacobian df/dz by finite differences, 7 colours (one per diagonal).

    ``band`` has LAPACK-like row storage for :func:`band_lu`: entry (r, c) sits
    at ``band[r, c - r + KL]``; the extra KL columns hold fill-in of pivoting.
    """
    m = z.size
    band[:, :] = 0.0
    for color in range(_NCOLORS):
        for i in range(m):
            work_z[i] = z[i]
        for c in range(color, m, _NCOLORS):
            work_z[c] = z[c] + 1.5e-8 * (1.0 + abs(z[c]))
        evaluate(work_z, coef, work_f, R)
        for c in range(color, m, _NCOLORS):
            e = work_z[c] - z[c]
            for r in range(max(0, c - KU), min(m, c + KL + 1)):
                band[r, c - r + KL] = (work_f[r] - f0[r]) / e


@_jit
def jacobian_analytic(z, coef, band, cell):
    """Exact banded Jacobian df/dz from the constitutive derivatives.

    Storage as in :func:`jacobian_banded`; ``cell`` is (4, n) scratch space.
    About 5x cheaper than the finite-difference version, which is kept to check it.
    """
    m = z.size
    n = (m + 1) // 2
    dy = 2.0 / n
    dy2 = dy * dy
    B31, B32, k, Bp, Br, c, S, phi_c = model.material(coef)
    gx, gy, mob = coef[I_GX], coef[I_GY], coef[I_MOBILITY]
    band[:, :] = 0.0
    tau = np.empty(n)
    T = np.empty(n)
    for j in range(n):
        U_lo = z[2 * j - 1] if j > 0 else 0.0
        U_hi = z[2 * j + 1] if j < n - 1 else 0.0
        w = (U_hi - U_lo) / dy
        d = _tau_derivs(w, z[2 * j], B31, B32, k)
        e = _Tyy_derivs(w, z[2 * j], Bp, Br, c, S, phi_c)
        tau[j], cell[0, j], cell[1, j] = d[0], d[1], d[2]
        T[j], cell[2, j], cell[3, j] = e[0], e[1], e[2]
    for i in range(1, n):
        pf = 0.5 * (z[2 * i - 2] + z[2 * i])
        rx = (tau[i] - tau[i - 1]) / dy + pf * gx
        ry = (T[i] - T[i - 1]) / dy - pf * gy
        tw0, tw1, tp0, tp1 = cell[0, i - 1], cell[0, i], cell[1, i - 1], cell[1, i]
        Tw0, Tw1, Tp0, Tp1 = cell[2, i - 1], cell[2, i], cell[3, i - 1], cell[3, i]
        # derivatives of (rx, J_i) w.r.t. U_{i-1}, U_i, U_{i+1}, phi_{i-1}, phi_i
        cols = (2 * i - 3, 2 * i - 1, 2 * i + 1, 2 * i - 2, 2 * i)
        drx = (
            tw0 / dy2,
            -(tw0 + tw1) / dy2,
            tw1 / dy2,
            -tp0 / dy + 0.5 * gx,
            tp1 / dy + 0.5 * gx,
        )
        dJ = (
            mob * pf * Tw0 / dy2,
            -mob * pf * (Tw0 + Tw1) / dy2,
            mob * pf * Tw1 / dy2,
            mob * (pf * (-Tp0 / dy - 0.5 * gy) + 0.5 * ry),
            mob * (pf * (Tp1 / dy - 0.5 * gy) + 0.5 * ry),
        )
        rU = 2 * i - 1
        for q in range(5):
            col = cols[q]
            if col < 0 or col >= m:
                continue  # plate velocities are fixed
            v = drx[q] / pf
            if q >= 3:
                v -= 0.5 * rx / (pf * pf)
            band[rU, col - rU + KL] += v
            # J_i leaves cell i-1 and enters cell i
            band[2 * i - 2, col - (2 * i - 2) + KL] -= dJ[q] / dy
            band[2 * i, col - 2 * i + KL] += dJ[q] / dy
