"""The constitutive functions of the model: the one home of the physics.

Every solver (the steady boundary-value solver and the py-pde relaxation) calls
these functions. They are written with plain arithmetic and numpy ufuncs so that
they work on numpy arrays *and* compile unchanged with numba: ``register_jitable``
leaves each a plain Python function and lets compiled kernels call it. Arguments
are the local shear rate ``w = U'``, the volume fraction ``phi`` and the
parameters as scalars, never a :class:`~granpde.core.params.Params` object, for the
same reason.

Notation (dimensionless, see ``docs/model.md``)::

    Pi(g)   = (1 + ln(1 + k g)) / (1 + k g),          g = |U'|
    tau     = 2 (phi + phi^2) (B31 + B32 Pi(|U'|)) U'  shear stress T_xy
    Tyy     = Bp phi + Br h(phi) phi^2 + c (phi + phi^2) U'^2,   c = 2 M1 + M2
    h(phi)  = 1 / (1 + exp(-2 S (phi - phi_c)))  = (1 + tanh(S (phi - phi_c))) / 2
    N1      = -2 M1 (phi + phi^2) U'^2,   N2 = c (phi + phi^2) U'^2    (eq. 26)

Functions ending in ``_derivs`` return a value with its first (and where a
solver needs them, second) partial derivatives, so that Jacobians are exact.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

__all__ = [
    "COEFFICIENT_NAMES",
    "N_COEFFICIENTS",
    "coefficients",
    "Pi",
    "h",
    "h_derivs",
    "shear_function",
    "viscosity",
    "tau",
    "tau_derivs",
    "Tyy",
    "Tyy_derivs",
    "N1",
    "N2",
    "stresses",
    "material",
]

#: The model's coefficients, in the order of the float array that every compiled
#: kernel takes (:func:`coefficients`). Kernels read an entry by its index name
#: below (``coef[I_S]``), never by a bare number.
COEFFICIENT_NAMES = (
    "B31",
    "B32",
    "k",
    "Bp",
    "Br",
    "c_normal",
    "S",
    "phi_c",
    "g_x",
    "g_y",
)
I_B31, I_B32, I_K, I_BP, I_BR, I_C, I_S, I_PHI_C, I_GX, I_GY = range(
    len(COEFFICIENT_NAMES)
)
#: the index of a solver's first own entry, appended by :func:`coefficients`
N_COEFFICIENTS = len(COEFFICIENT_NAMES)


@register_jitable
def material(coef):
    """The constitutive coefficients of a coefficient array (:func:`coefficients`),
    in the order of :func:`stresses`: (B31, B32, k, Bp, Br, c, S, phi_c)."""
    return (
        coef[I_B31],
        coef[I_B32],
        coef[I_K],
        coef[I_BP],
        coef[I_BR],
        coef[I_C],
        coef[I_S],
        coef[I_PHI_C],
    )


def coefficients(params, *extra: float) -> np.ndarray:
    """The model's coefficients as the float array every compiled kernel takes.

    Args:
        params: a :class:`~granpde.core.params.Params` (read by attribute).
        *extra: a solver's own entries, appended from index
            :data:`N_COEFFICIENTS` on (the relaxation's mobility and G).

    Returns:
        ``[B31, B32, k, Bp, Br, c_normal, S, phi_c, g_x, g_y, *extra]`` as float64,
        read in kernels as ``coef[I_B31]``, ... ``coef[I_GY]``.
    """
    values = [float(getattr(params, name)) for name in COEFFICIENT_NAMES]
    return np.array(values + [float(x) for x in extra])


@register_jitable
def Pi(g, k):
    """Shear-thinning factor Pi(g) = (1 + ln(1 + k g)) / (1 + k g), g >= 0.

    Pi(0) = 1 (viscosity mu_0) and Pi -> 0 as g -> infinity (viscosity mu_inf).
    """
    kg = k * g
    return (1.0 + np.log1p(kg)) / (1.0 + kg)


@register_jitable
def h(phi, S, phi_c):
    """Smooth step of eq. (17), in the overflow-free tanh form."""
    return 0.5 * (1.0 + np.tanh(S * (phi - phi_c)))


@register_jitable
def h_derivs(phi, S, phi_c):
    """h, dh/dphi and d2h/dphi2."""
    hv = 0.5 * (1.0 + np.tanh(S * (phi - phi_c)))
    h1 = 2.0 * S * hv * (1.0 - hv)
    h2 = 2.0 * S * h1 * (1.0 - 2.0 * hv)
    return hv, h1, h2


@register_jitable
def shear_function(w, B31, B32, k):
    """F(w) = (B31 + B32 Pi(|w|)) w with F'(w) and F''(w).

    F is odd and smooth through w = 0 (F'' vanishes there); tau = 2 (phi+phi^2) F.
    With q(g) = g Pi(g): q' = (1 + L + k g)/(1 + k g)^2 > 0 and
    q'' = -k (k g + 2 L)/(1 + k g)^3, where L = ln(1 + k g).
    """
    g = np.abs(w)
    kg = k * g
    L = np.log1p(kg)
    a = 1.0 / (1.0 + kg)
    F = (B31 + B32 * (1.0 + L) * a) * w
    F1 = B31 + B32 * (1.0 + L + kg) * a * a
    F2 = -B32 * np.sign(w) * k * (kg + 2.0 * L) * a * a * a
    return F, F1, F2


@register_jitable
def viscosity(w, phi, B31, B32, k):
    """Apparent viscosity tau / U' = 2 (phi + phi^2) (B31 + B32 Pi(|U'|))."""
    return 2.0 * (phi + phi * phi) * (B31 + B32 * Pi(np.abs(w), k))


@register_jitable
def tau(w, phi, B31, B32, k):
    """Shear stress T_xy = 2 (phi + phi^2) (B31 + B32 Pi(|U'|)) U'."""
    return viscosity(w, phi, B31, B32, k) * w


@register_jitable
def tau_derivs(w, phi, B31, B32, k):
    """tau and its partial derivatives.

    Returns:
        tau, tau_w, tau_phi, tau_ww, tau_wphi, tau_phiphi
    """
    F, F1, F2 = shear_function(w, B31, B32, k)
    m = phi + phi * phi
    dm = 1.0 + 2.0 * phi
    return 2 * m * F, 2 * m * F1, 2 * dm * F, 2 * m * F2, 2 * dm * F1, 4.0 * F


@register_jitable
def Tyy(w, phi, Bp, Br, c, S, phi_c):
    """Normal stress T_yy = Bp phi + Br h(phi) phi^2 + c (phi + phi^2) U'^2."""
    return Bp * phi + Br * h(phi, S, phi_c) * phi * phi + c * (phi + phi * phi) * w * w


@register_jitable
def Tyy_derivs(w, phi, Bp, Br, c, S, phi_c):
    """Tyy and its partial derivatives.

    Returns:
        Tyy, Tyy_w, Tyy_phi, Tyy_ww, Tyy_wphi, Tyy_phiphi
    """
    hv, h1, h2 = h_derivs(phi, S, phi_c)
    m = phi + phi * phi
    dm = 1.0 + 2.0 * phi
    w2 = w * w
    T = Bp * phi + Br * hv * phi * phi + c * m * w2
    T_w = 2.0 * c * m * w
    T_phi = Bp + Br * (2.0 * hv * phi + h1 * phi * phi) + c * dm * w2
    T_ww = 2.0 * c * m
    T_wphi = 2.0 * c * dm * w
    T_phiphi = Br * (2.0 * hv + 4.0 * h1 * phi + h2 * phi * phi) + 2.0 * c * w2
    return T, T_w, T_phi, T_ww, T_wphi, T_phiphi


@register_jitable
def N1(w, phi, M1):
    """First normal-stress difference Txx - Tyy = -2 M1 (phi + phi^2) U'^2."""
    return -2.0 * M1 * (phi + phi * phi) * w * w


@register_jitable
def N2(w, phi, c):
    """Second normal-stress difference Tyy - Tzz = (2 M1 + M2)(phi + phi^2) U'^2."""
    return c * (phi + phi * phi) * w * w


@register_jitable
def stresses(w, phi, B31, B32, k, Bp, Br, c, S, phi_c):
    """tau and Tyy together, skipping the terms whose coefficient is zero.

    The same values as :func:`tau` and :func:`Tyy` (to round-off); the skips
    make the relaxation's rate kernel about 3x cheaper on cases with B32 = 0,
    Br = 0 or c = 0.
    """
    F = shear_function(w, B31, B32, k)[0] if B32 != 0.0 else B31 * w
    m = phi + phi * phi
    T = Bp * phi
    if Br != 0.0:
        T += Br * h(phi, S, phi_c) * phi * phi
    if c != 0.0:
        T += c * m * w * w
    return 2.0 * m * F, T
