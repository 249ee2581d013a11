"""Staggered finite-volume discretisation and its numba kernels.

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
phi_{n-1}]`` (length 2n - 1), which makes the Jacobian banded with three
sub- and three super-diagonals. Everything here is compiled once per process (and
cached on disk); parameters are passed as data (:func:`coefficients`), so a sweep
over parameters never recompiles.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import model
from .params import Params

__all__ = [
    "coefficients",
    "KL",
    "KU",
    "evaluate",
    "jacobian_banded",
    "band_lu",
    "band_solve",
    "ros2_advance",
]

KL = KU = 3  # lower / upper bandwidth of the interleaved Jacobian
_NCOLORS = KL + KU + 1

# error_model="numpy": a division by zero gives inf/nan (caught as a failure by
# the callers), not a ZeroDivisionError from inside a kernel
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_tau_derivs = model.tau_derivs
_Tyy_derivs = model.Tyy_derivs


def coefficients(p: Params, mobility: float = 1.0) -> np.ndarray:
    """Parameters as the float array every kernel takes."""
    return np.array(
        [
            p.B31,
            p.B32,
            p.k,
            p.Bp,
            p.Br,
            p.c_normal,
            p.S,
            p.phi_c,
            p.g_x,
            p.g_y,
            mobility,
            p.G,
        ]
    )


@_jit
def _stresses(w, phi, coef):
    """tau and Tyy at a cell centre from the coefficient array."""
    return model.stresses(
        w, phi, coef[0], coef[1], coef[2], coef[3], coef[4], coef[5], coef[6], coef[7]
    )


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
    gx, gy, mob = coef[8], coef[9], coef[10]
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
    B31, B32, k, Bp, Br, c, S, phi_c = (
        coef[0],
        coef[1],
        coef[2],
        coef[3],
        coef[4],
        coef[5],
        coef[6],
        coef[7],
    )
    gx, gy, mob = coef[8], coef[9], coef[10]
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


@_jit
def band_lu(a, piv):
    """In-place LU with partial pivoting of a banded matrix (LAPACK gbtrf scheme).

    Returns False if the matrix is singular.
    """
    n = a.shape[0]
    for k in range(n):
        p = k
        amax = abs(a[k, KL])
        for i in range(k + 1, min(n, k + KL + 1)):
            v = abs(a[i, k - i + KL])
            if v > amax:
                amax = v
                p = i
        piv[k] = p
        if amax == 0.0:
            return False
        jmax = min(n - 1, k + KU + KL)
        if p != k:
            for j in range(k, jmax + 1):
                tmp = a[k, j - k + KL]
                a[k, j - k + KL] = a[p, j - p + KL]
                a[p, j - p + KL] = tmp
        pivot = a[k, KL]
        for i in range(k + 1, min(n, k + KL + 1)):
            lik = a[i, k - i + KL] / pivot
            a[i, k - i + KL] = lik
            if lik != 0.0:
                for j in range(k + 1, jmax + 1):
                    a[i, j - i + KL] -= lik * a[k, j - k + KL]
    return True


@_jit
def band_solve(a, piv, b):
    """Solve with the factors of :func:`band_lu`, overwriting ``b``."""
    n = a.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
        for i in range(k + 1, min(n, k + KL + 1)):
            b[i] -= a[i, k - i + KL] * b[k]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, min(n, i + KU + KL + 1)):
            s -= a[i, j - i + KL] * b[j]
        b[i] = s / a[i, KL]


@_jit
def _workspace(m):
    """Arrays both implicit solvers need: rate, residual rows (4, for
    :func:`relative_residual`), band storage with pivots, Jacobian scratch."""
    f0 = np.empty(m)
    R = np.empty((4, (m - 1) // 2))
    band = np.empty((m, 2 * KL + KU + 1))
    piv = np.empty(m, dtype=np.int64)
    cell = np.empty((4, (m + 1) // 2))
    return f0, R, band, piv, cell


@_jit
def factor_step_matrix(z, coef, gh, band, piv, cell):
    """LU factors of I - gh J(z) in ``band``/``piv`` (both implicit solvers).

    Returns False if the matrix is singular.
    """
    jacobian_analytic(z, coef, band, cell)
    for r in range(band.shape[0]):
        for c in range(band.shape[1]):
            band[r, c] *= -gh
        band[r, KL] += 1.0
    return band_lu(band, piv)


# status codes of ros2_advance
REACHED_T_END = 0
STEADY = 1
FAIL_STEP = 2  # time step collapsed (blow-up or phi <= 0 that no step avoids)
FAIL_NONFINITE = 3
FAIL_MAX_STEPS = 4

_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


@_jit
def ros2_advance(
    z, t, t_end, dt, coef, rtol, atol, steady_tol, dt_min, dt_max, max_steps
):
    """Advance z from t towards t_end with the L-stable Rosenbrock method ROS2.

    ROS2 (Verwer et al. 1999, gamma = 1 + 1/sqrt 2) is second order with an
    embedded first-order solution for step control; each step costs one banded
    Jacobian, one banded LU and two solves, all O(n). As dt grows near steady
    state it turns into Newton's method (R(inf) = 0), so the relaxation ends in
    quadratic convergence instead of a long exponential tail.

    Returns:
        status, t, dt (next proposal), steps taken, steps rejected, relative
        residual, index of the worst face, index of the offending unknown.
    """
    m = z.size
    f0, R, band, piv, cell = _workspace(m)
    f1 = np.empty(m)
    k1 = np.empty(m)
    k2 = np.empty(m)
    z1 = np.empty(m)
    steps = 0
    rejected = 0
    bad = -1
    evaluate(z, coef, f0, R)
    res, where = relative_residual(z, R, coef[11])
    if res < steady_tol:
        return STEADY, t, dt, steps, rejected, res, where, bad
    while t < t_end:
        if steps + rejected >= max_steps:
            return FAIL_MAX_STEPS, t, dt, steps, rejected, res, where, bad
        h = min(dt, t_end - t)
        last = h >= t_end - t
        ok = factor_step_matrix(z, coef, _GAMMA * h, band, piv, cell)
        err = np.inf
        if ok:
            for i in range(m):
                k1[i] = f0[i]
            band_solve(band, piv, k1)
            for i in range(m):
                z1[i] = z[i] + h * k1[i]
            evaluate(z1, coef, f1, R)
            for i in range(m):
                k2[i] = f1[i] - 2.0 * k1[i]
            band_solve(band, piv, k2)
            err = 0.0
            for i in range(m):
                zn = z[i] + h * (1.5 * k1[i] + 0.5 * k2[i])
                z1[i] = zn
                if not math.isfinite(zn) or (i % 2 == 0 and zn <= 0.0):
                    err = np.inf
                    bad = i
                    break
                sc = atol + rtol * max(abs(z[i]), abs(zn))
                e = abs(0.5 * h * (k1[i] + k2[i])) / sc
                if e > err:
                    err = e
        if err <= 1.0:
            for i in range(m):
                z[i] = z1[i]
            t = t_end if last else t + h
            steps += 1
            evaluate(z, coef, f0, R)
            res, where = relative_residual(z, R, coef[11])
            fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 / math.sqrt(err)))
            if not last or fac < 1.0:
                dt = min(dt_max, h * fac)
            if res < steady_tol:
                return STEADY, t, dt, steps, rejected, res, where, bad
            if not math.isfinite(res):
                return FAIL_NONFINITE, t, dt, steps, rejected, res, where, bad
        else:
            rejected += 1
            if math.isfinite(err):
                dt = h * max(0.2, 0.9 / math.sqrt(err))
            else:
                dt = 0.25 * h
            if dt < dt_min:
                return FAIL_STEP, t, dt, steps, rejected, res, where, bad
    return REACHED_T_END, t, dt, steps, rejected, res, where, bad


@_jit
def _balance_norm(R):
    """Root mean square of both balances: the smooth norm of the ptc step rule."""
    nf = R.shape[1]
    acc = 0.0
    for i in range(nf):
        acc += R[0, i] * R[0, i] + R[1, i] * R[1, i]
    return math.sqrt(acc / (2 * nf))


#: ptc: growth of the pseudo-time step per accepted step (times the SER ratio)
PTC_GROWTH = 2.0
#: ptc: a step (after the line search) is accepted if the balance norm grows by
#: at most this factor
PTC_ACCEPT = 1.5
#: ptc: halvings of the line search before the step is rejected
PTC_HALVINGS = 8


@_jit
def _ptc_line_search(z, dz, zn, coef, f, R, norm, dz_scale, log_phi, mass):
    """Try z + lam dz for lam = 1, 1/2, ... (phi > 0, finite, norm not grown much).

    With ``log_phi`` a decrease of phi is taken in ln(phi), phi exp(lam dz /
    phi) (the same to first order, but never <= 0), and phi is then rescaled
    to the sum ``mass``.
    Returns (accepted, lam, new norm, index of an offending unknown or -1); on
    acceptance ``zn``, ``f`` and ``R`` hold the new state and its rate/balances.
    """
    m = z.size
    lam = 1.0
    bad = -1
    for _ in range(PTC_HALVINGS + 1):
        ok = True
        total = 0.0
        for i in range(m):
            step = lam * dz_scale * dz[i]
            if log_phi and i % 2 == 0 and step < 0.0:
                zn[i] = z[i] * math.exp(step / z[i])
            else:
                zn[i] = z[i] + step
            if i % 2 == 0:
                total += zn[i]
            if not math.isfinite(zn[i]) or (i % 2 == 0 and zn[i] <= 0.0):
                ok = False
                bad = i
                break
        if ok and log_phi:
            scale = mass / total
            for i in range(0, m, 2):
                zn[i] *= scale
        if ok:
            evaluate(zn, coef, f, R)
            new_norm = _balance_norm(R)
            if new_norm < PTC_ACCEPT * norm:
                return True, lam, new_norm, -1
        lam *= 0.5
    return False, lam, np.inf, bad


@_jit
def _conserve_mass(band, piv, dz, x, mass):
    """Remove the round-off drift of sum(phi) from the step ``dz``.

    The flux form makes the phi entries of dz sum to zero exactly, but for a
    large dt the matrix I - dt J is nearly singular along the direction the
    mean of phi selects, and round-off grows along it by about dt. That
    direction is x = (I - dt J)^-1 e (e = 1 at every phi, 0 at U, whose phi
    entries sum to n exactly); subtracting the right multiple of x makes the
    phi entries of dz sum to zero again. The extra banded solve is done only
    if the drift exceeds 1e-15 of ``mass`` (the sum of phi); ``x`` is scratch.
    """
    m = dz.size
    sum_dz = 0.0
    for i in range(0, m, 2):
        sum_dz += dz[i]
    if not abs(sum_dz) > 1e-15 * mass:
        return
    for i in range(m):
        x[i] = 1.0 if i % 2 == 0 else 0.0
    band_solve(band, piv, x)
    sum_x = 0.0
    for i in range(0, m, 2):
        sum_x += x[i]
    if sum_x != 0.0 and math.isfinite(sum_x):
        c = sum_dz / sum_x
        for i in range(m):
            dz[i] -= c * x[i]


@_jit
def ptc_advance(
    z, t, t_end, dt, coef, steady_tol, dt_min, dt_max, max_steps, log_phi=True
):
    """Pseudo-transient continuation with a line search, until steady or t_end.

    Each step solves (I - dt J) dz = dt f (linearly implicit Euler; Newton's
    method as dt -> infinity), then backtracks along dz (lam = 1, 1/2, ...,
    :data:`PTC_HALVINGS` times; no new factorisation) until phi > 0 and the
    root-mean-square balance norm has grown by at most :data:`PTC_ACCEPT`.
    If no lam passes, the step is rejected and retried with dt / 2. The
    pseudo-time step follows switched evolution relaxation with an increment,
    dt <- PTC_GROWTH * dt * norm_old / norm_new (ratio clipped to [0.5, 10]),
    up to ``dt_max``, so the last steps are Newton steps. Steps are not clipped
    to ``t_end`` (the pseudo-time is not physical): the returned t may pass it.
    The stop test is :func:`relative_residual` < ``steady_tol``.

    Same return values as :func:`ros2_advance`; every factorisation counts as
    a step or a rejected step.
    """
    m = z.size
    f0, R, band, piv, cell = _workspace(m)
    dz = np.empty(m)
    zn = np.empty(m)
    steps = 0
    rejected = 0
    bad = -1
    evaluate(z, coef, f0, R)
    res, where = relative_residual(z, R, coef[11])
    norm = _balance_norm(R)
    mass = 0.0
    for i in range(0, m, 2):
        mass += z[i]
    while res >= steady_tol:
        if not math.isfinite(res):
            return FAIL_NONFINITE, t, dt, steps, rejected, res, where, bad
        if t >= t_end:
            return REACHED_T_END, t, dt, steps, rejected, res, where, bad
        if steps + rejected >= max_steps:
            return FAIL_MAX_STEPS, t, dt, steps, rejected, res, where, bad
        h = dt
        ok = factor_step_matrix(z, coef, h, band, piv, cell)
        new_norm = np.inf
        if ok:
            for i in range(m):
                dz[i] = f0[i]
            band_solve(band, piv, dz)
            _conserve_mass(band, piv, dz, zn, mass / h)
            ok, _, new_norm, bad = _ptc_line_search(
                z, dz, zn, coef, f0, R, norm, h, log_phi, mass
            )
        if ok:
            for i in range(m):
                z[i] = zn[i]
            t += h
            steps += 1
            ratio = norm / new_norm if new_norm > 0.0 else 10.0
            dt = min(dt_max, PTC_GROWTH * h * min(10.0, max(0.5, ratio)))
            norm = new_norm
            res, where = relative_residual(z, R, coef[11])
        else:
            rejected += 1
            dt = 0.5 * h
            evaluate(z, coef, f0, R)  # restore f0 and R of the current state
            if dt < dt_min:
                return FAIL_STEP, t, dt, steps, rejected, res, where, bad
    return STEADY, t, dt, steps, rejected, res, where, bad
