"""The compiled Newton march of the collocation solver on one mesh.

:func:`_newton_kernel` is the loop of :func:`granpde.steady.collocation.problem.newton`:
the reduced Newton correction of (R, c1, c2) (:func:`~.kernels._reduced_step`),
a line search on the max residual with the multiplicative trial step of a
dilute layer (:func:`_trial_step`), and the stopping rules of the quadratic
phase (round-off stalls). Its constants are the Newton iteration's defaults.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernels import INLINE, _local_solve, _reduced_step

__all__ = ["NEWTON_TOL", "NEWTON_ITERATIONS", "MIN_DAMPING"]

#: Newton stops when the scaled correction is below this (then one more step
#: has been taken, so the iterate is at round-off for a quadratic iteration)
NEWTON_TOL = 1e-11
NEWTON_ITERATIONS = 40
#: a correction below this is in Newton's quadratic phase: full steps
_QUADRATIC = 1e-6
#: full steps in the quadratic phase after which a correction still above
#: the tolerance is taken as round-off (converged: the estimate judges)
_STALL_STEPS = 4
#: a correction below this that no damped step can reduce the residual of is
#: round-off too (w near the velocity peak with k = 1000: 2.5e-6 of max|w|)
_STALL_NORM = 1e-4
MIN_DAMPING = 1.0 / 256


@numba.njit(cache=True)
def _step_norm_kernel(dz, z, M):
    """Max of |dR|, |dphi| and |dw| / max|w|: the error measure's scale."""
    out = 0.0
    ws = 0.0
    dw = 0.0
    # max(a, b) written out as numba's (b if b > a else a): the builtin's
    # overloads are compiled per signature, a cold start's seconds (issue 25)
    for i in range(M):
        v = abs(dz[i])
        out = v if v > out else out
        v = abs(dz[2 * M + i])
        out = v if v > out else out
        v = abs(z[M + i])
        ws = v if v > ws else ws
        v = abs(dz[M + i])
        dw = v if v > dw else dw
    v = dw / ws if ws > 0 else dw
    return v if v > out else out


#: below this relative change lam dR / R, a Newton step of R is taken
#: multiplicatively (see :func:`_trial_step`)
_CURVED = -0.5


# inlined into its one caller (numba IR): not compiled on its own, see INLINE
@numba.njit(cache=True, inline=INLINE)
def _trial_step(z, dz, lam, M, trial):
    """trial = z + lam dz, except where a step would shrink R by more than
    half: there R is scaled, R * 0.5 exp(2 (x + 1/2)) with x = lam dR / R
    (the same value and slope at x = -1/2, positive for every x).

    In an exponentially dilute top layer (weak compaction pressure, strong
    gravity: phi ~ 1e-15 at Bp = -0.2, G = 10) R, c1 and c2 there are tiny and
    scale together; Newton's linear step overshoots them (R < 0: no local
    solution) and the line search took damping below 1/256. The scaled step
    is tangent to Newton's, so the quadratic phase is unchanged (x is near 0
    there and the branch not taken). Where the node below the top is scaled,
    c1 and c2 keep their ratio to its R, updated linearly in that ratio.
    """
    for i in range(z.size):
        trial[i] = z[i] + lam * dz[i]
    for i in range(1, M - 1):
        r = z[i]
        if r > 0.0:
            x = lam * dz[i] / r
            if x < _CURVED:
                trial[i] = r * 0.5 * math.exp(2.0 * (x - _CURVED))
    ref = z[M - 2]
    if M > 2 and ref > 0.0 and lam * dz[M - 2] < _CURVED * ref:
        f = trial[M - 2] / ref
        for j in (3 * M, 3 * M + 1):
            q = z[j] / ref
            dq = (dz[j] - q * dz[M - 2]) / ref
            trial[j] = (q + lam * dq) * ref * f


@numba.njit(cache=True)
def _newton_kernel(z, M, coef, N, H, W, p, tol, max_iterations, min_damping):
    """The loop of :func:`newton`; z is updated in place.

    Returns (status, iterations, last correction): status 0 converged, 1 no
    local solution at the first guess, 2 a non-finite correction, 3 damping
    below ``min_damping``, 4 the iteration limit, 5 converged to round-off
    (the correction stalled above ``tol`` in the quadratic phase, or below
    ``_STALL_NORM`` where no damped step reduces the residual).
    """
    R, w, phi = z[:M], z[M : 2 * M], z[2 * M : 3 * M]
    if not _local_solve(R, z[3 * M], z[3 * M + 1], coef, w, phi):
        return 1, 0, math.inf
    # np.empty(n) only, as every kernel allocates (one compiled overload)
    dz = np.empty(z.size)
    res = _reduced_step(R, w, phi, z[3 * M], z[3 * M + 1], coef, N, H, W, p, dz)
    norm = _step_norm_kernel(dz, z, M)
    lam = 1.0
    trial = np.empty(z.size)
    dtrial = np.empty(z.size)
    quadratic = 0  # steps taken with the correction below _QUADRATIC
    for it in range(max_iterations):
        if not math.isfinite(norm):
            return 2, it, norm
        if norm < tol:
            for i in range(z.size):
                z[i] += dz[i]
            _local_solve(R, z[3 * M], z[3 * M + 1], coef, w, phi)
            return 0, it + 1, norm
        if norm < _QUADRATIC:
            quadratic += 1
            if quadratic > _STALL_STEPS:
                # a quadratic iteration goes from _QUADRATIC to below tol in
                # two steps: a correction that stays above it is round-off
                # amplified by the conditioning (a dilute layer, or the
                # velocity peak with strong shear thinning: dw/dR changes
                # sign there); the error estimate judges the iterate
                return 5, it, norm
        lam = 2.0 * lam if 2.0 * lam < 1.0 else 1.0  # min(1, 2 lam)
        while True:
            _trial_step(z, dz, lam, M, trial)
            tR, tw, tphi = trial[:M], trial[M : 2 * M], trial[2 * M : 3 * M]
            if _local_solve(tR, trial[3 * M], trial[3 * M + 1], coef, tw, tphi):
                rt = _reduced_step(
                    tR,
                    tw,
                    tphi,
                    trial[3 * M],
                    trial[3 * M + 1],
                    coef,
                    N,
                    H,
                    W,
                    p,
                    dtrial,
                )
                if math.isfinite(rt):
                    if rt <= (1.0 - 0.25 * lam) * res:
                        break
                    if lam == 1.0 and norm < _QUADRATIC:
                        break  # the quadratic phase: the residual is at round-off
            lam *= 0.5
            if lam < min_damping:
                # deep in the quadratic basin, a residual that no step
                # reduces is round-off (as the stall above)
                return (5 if norm < _STALL_NORM else 3), it + 1, norm
        # element by element: a slice assignment from an array compiles numba's
        # shape-mismatch message (str, repr, f-strings), 3-4 s of a cold start
        for i in range(z.size):
            z[i] = trial[i]
            dz[i] = dtrial[i]
        res = rt
        norm = _step_norm_kernel(dz, z, M)
    return 4, max_iterations, norm
