"""The time integrators of the relaxation: ROS2 and pseudo-transient continuation.

Both advance the interleaved unknowns z (:mod:`granpde.relaxation.grid`) of the
discretisation :mod:`granpde.relaxation.discretization` with one banded LU
(:mod:`granpde.relaxation.banded`) of ``I - gamma h J`` per step, compiled with numba:

* :func:`ros2_advance`: the L-stable Rosenbrock method ROS2, time-accurate to
  ``rtol``/``atol``;
* :func:`ptc_advance`: linearly implicit Euler with a line search and switched
  evolution relaxation of the pseudo-time step, fastest to the steady state.

They return a status code (:data:`REACHED_T_END`, :data:`STEADY`,
:data:`FAIL_STEP`, :data:`FAIL_NONFINITE`, :data:`FAIL_MAX_STEPS`) with the time
reached, the next step, the step counts and the residual; the py-pde solvers of
:mod:`granpde.relaxation.solvers` turn them into results and exceptions.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .banded import KL, KU, band_lu, band_solve
from .discretization import I_G, evaluate, jacobian_analytic, relative_residual

__all__ = [
    "REACHED_T_END",
    "STEADY",
    "FAIL_STEP",
    "FAIL_NONFINITE",
    "FAIL_MAX_STEPS",
    "DECAY_PER_STEP",
    "factor_step_matrix",
    "ros2_advance",
    "ptc_advance",
]

# error_model="numpy": a division by zero gives inf/nan (caught as a failure by
# the callers), not a ZeroDivisionError from inside a kernel
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _start(z, coef):
    """What both implicit solvers begin with: their arrays (rate ``f0``,
    residual rows ``R`` (4, for :func:`relative_residual`), band storage with
    pivots, Jacobian scratch), the rate and balances of ``z`` in ``f0`` and
    ``R``, and its relative residual and worst face."""
    m = z.size
    f0 = np.empty(m)
    R = np.empty((4, (m - 1) // 2))
    band = np.empty((m, 2 * KL + KU + 1))
    piv = np.empty(m, dtype=np.int64)
    cell = np.empty((4, (m + 1) // 2))
    evaluate(z, coef, f0, R)
    res, where = relative_residual(z, R, coef[I_G])
    return f0, R, band, piv, cell, res, where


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

#: ROS2's cap on the residual's fall per step, ln(residual before / after):
#: 0.3 keeps the tail's decay within 5.4 % of the model's and the stop within
#: 7 % of the crossing of ``tol`` (measured: docs/numerics.md, "When is it
#: steady?"); 0.5 left it 11-14 % late, 0.25 cost 2 % more steps than 0.3
DECAY_PER_STEP = 0.3


@_jit
def ros2_advance(
    z,
    t,
    t_end,
    dt,
    coef,
    rtol,
    atol,
    steady_tol,
    dt_min,
    dt_max,
    max_steps,
    decay=DECAY_PER_STEP,
):
    """Advance z from t towards t_end with the L-stable Rosenbrock method ROS2.

    ROS2 (Verwer et al. 1999, gamma = 1 + 1/sqrt 2) is second order with an
    embedded first-order solution for step control; each step costs one banded
    Jacobian, one banded LU and two solves, all O(n). As dt grows near steady
    state it turns into Newton's method (R(inf) = 0), so the relaxation ends in
    quadratic convergence instead of a long exponential tail.

    Near steady state the deviation from it falls below ``atol + rtol |z|``, the
    error control no longer limits the step, and dt grows 5x a step: ROS2's
    decay per step of the slowest mode, R(-h / tau), then lags exp(-h / tau)
    (24 % slower at h = tau), and the step in which the residual passes
    ``steady_tol`` ends far past the crossing (base case, n = 64: at 1.2-6.5
    times its time). So the step is also capped by the residual's decay: if
    the last step of size h lowered the residual by the factor q > 1, the next
    is at most ``max(0.2, decay / ln q) h``, i.e. the residual falls by about
    ``exp(decay)`` a step at most (``decay = 0``: no cap). With the default
    :data:`DECAY_PER_STEP` the tail decays about 5 % slower than the model
    (11-14 % without the cap) and the run stops 5-7 % past the crossing,
    whatever cuts the steps (frame times or none).

    Returns:
        status, t, dt (next proposal), steps taken, steps rejected, relative
        residual, index of the worst face, index of the offending unknown.
    """
    m = z.size
    f0, R, band, piv, cell, res, where = _start(z, coef)
    f1 = np.empty(m)
    k1 = np.empty(m)
    k2 = np.empty(m)
    z1 = np.empty(m)
    steps = 0
    rejected = 0
    bad = -1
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
            res_old = res
            evaluate(z, coef, f0, R)
            res, where = relative_residual(z, R, coef[I_G])
            fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 / math.sqrt(err)))
            if not last or fac < 1.0:
                dt = min(dt_max, h * fac)
            if decay > 0.0 and res < res_old:
                dt = min(dt, h * max(0.2, decay / math.log(res_old / res)))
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


@_jit
def _ptc_line_search(
    z, dz, zn, coef, f, R, norm, dz_scale, log_phi, mass, accept, halvings
):
    """Try z + lam dz for lam = 1, 1/2, ... (``halvings`` times) until phi > 0,
    the state is finite and the balance norm has grown by less than ``accept``.

    With ``log_phi`` a decrease of phi is taken in ln(phi), phi exp(lam dz /
    phi) (the same to first order, but never <= 0), and phi is then rescaled
    to the sum ``mass``.
    Returns (accepted, lam, new norm, index of an offending unknown or -1); on
    acceptance ``zn``, ``f`` and ``R`` hold the new state and its rate/balances.
    """
    m = z.size
    lam = 1.0
    bad = -1
    for _ in range(halvings + 1):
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
            if new_norm < accept * norm:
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
    z,
    t,
    t_end,
    dt,
    coef,
    steady_tol,
    dt_min,
    dt_max,
    max_steps,
    log_phi,
    growth,
    accept,
    halvings,
):
    """Pseudo-transient continuation with a line search, until steady or t_end.

    Each step solves (I - dt J) dz = dt f (linearly implicit Euler; Newton's
    method as dt -> infinity), then backtracks along dz (lam = 1, 1/2, ...,
    ``halvings`` times; no new factorisation) until phi > 0 and the
    root-mean-square balance norm has grown by less than the factor ``accept``.
    If no lam passes, the step is rejected and retried with dt / 2. The
    pseudo-time step follows switched evolution relaxation with an increment,
    dt <- growth * dt * norm_old / norm_new (ratio clipped to [0.5, 10]),
    up to ``dt_max``, so the last steps are Newton steps. Steps are not clipped
    to ``t_end`` (the pseudo-time is not physical): the returned t may pass it.
    The stop test is :func:`relative_residual` < ``steady_tol``. ``growth``,
    ``accept`` and ``halvings`` are the settings ``ser_growth``, ``ptc_accept``
    and ``ptc_halvings``, ``log_phi`` the setting of that name.

    Same return values as :func:`ros2_advance`; every factorisation counts as
    a step or a rejected step.
    """
    m = z.size
    f0, R, band, piv, cell, res, where = _start(z, coef)
    dz = np.empty(m)
    zn = np.empty(m)
    steps = 0
    rejected = 0
    bad = -1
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
                z, dz, zn, coef, f0, R, norm, h, log_phi, mass, accept, halvings
            )
        if ok:
            for i in range(m):
                z[i] = zn[i]
            t += h
            steps += 1
            ratio = norm / new_norm if new_norm > 0.0 else 10.0
            dt = min(dt_max, growth * h * min(10.0, max(0.5, ratio)))
            norm = new_norm
            res, where = relative_residual(z, R, coef[I_G])
        else:
            rejected += 1
            dt = 0.5 * h
            evaluate(z, coef, f0, R)  # restore f0 and R of the current state
            if dt < dt_min:
                return FAIL_STEP, t, dt, steps, rejected, res, where, bad
    return STEADY, t, dt, steps, rejected, res, where, bad
