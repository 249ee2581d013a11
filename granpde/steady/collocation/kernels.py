"""The compiled node-local kernels of the collocation solver.

The local (algebraic) solve of the two stress equations for (w, phi) at each
node (:func:`_local_solve`: a joint Newton iteration, then a bracketed one),
the reduced Newton correction of (R, c1, c2) by a forward march over the
elements (:func:`_reduced_step`), the residual rows, the velocity, the
balances' slopes and a root of the interpolant. Every kernel reads the
model's coefficients from the array of :func:`granpde.core.model.coefficients`
by their index names.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

from ...core import model
from ...core.errors import CollocationError
from ...core.model import I_GX, I_GY
from .element import _evaluate

__all__ = ["INLINE", "checked_kernel"]

#: numba's ``inline`` option of the helpers with one caller (``"always"``:
#: their numba IR is inlined into the caller's before typing, so they are not
#: compiled, wrapped, optimised and cached on their own). Measured on a cold
#: ``granpde steady`` (2 shared cores, load 6-7, three runs alternated):
#: compilation 8.28-8.52 s CPU called, 7.52-7.84 s inlined; helpers with
#: several call sites stay called (their bodies would be typed once per site)
INLINE = "always"


def checked_kernel(kernel):
    """kernel, with an ArithmeticError (numba's ZeroDivisionError on a
    singular system) raised as a CollocationError with status 2."""

    def run(*args):
        try:
            return kernel(*args)
        except ArithmeticError as err:
            msg = f"singular Newton system ({type(err).__name__}: {err})"
            raise CollocationError(msg, 2) from err

    return run


@numba.njit(cache=True)
def _shear_rate(f, w0, B31, B32, k):
    """w with F(w) = f (F odd and strictly increasing): safeguarded Newton.

    F(w) lies between (B31 + B32 Pi(|w|)) w >= B31 w and (B31 + B32) w, which
    brackets the root.
    """
    if f == 0.0:
        return 0.0
    s = 1.0 if f > 0 else -1.0
    f = abs(f)
    lo = f / (B31 + B32)
    hi = f / B31 if B31 > 0 else math.inf
    w = abs(w0)
    if not lo <= w <= hi:
        w = lo
    for _ in range(100):
        F, F1, _F2 = model.shear_function(w, B31, B32, k)
        r = F - f
        if r > 0:
            hi = w
        else:
            lo = w
        wn = w - r / F1
        if abs(wn - w) <= 1e-14 * w or hi - lo <= 4e-16 * w:
            return s * wn
        if not lo < wn < hi:
            wn = 0.5 * (lo + hi) if hi < math.inf else 2.0 * lo
        w = wn
    return s * w


@numba.njit(cache=True)
def _local_solve(R, c1, c2, coef, w, phi):
    """Solve tau(w, phi) = c1 + gx R and Tyy(w, phi) = c2 - gy R at each node.

    A joint Newton iteration in (w, phi) (:func:`_joint`) from the node's
    given values first (warm values converge in one to three steps), then
    from the solution of the node before it (the equations change smoothly
    from node to node: a cold first guess is far off at most nodes), and
    where both fail the bracketed solve of :func:`_bracketed_solve`. ``w``
    and ``phi`` hold the first guesses and are overwritten. Returns False if
    some node has no solution with 0 < phi < 1e6.
    """
    B31, B32, k = model.material(coef)[:3]
    gx, gy = coef[I_GX], coef[I_GY]
    for i in range(R.size):
        tt = c1 + gx * R[i]
        TT = c2 - gy * R[i]
        ok, wi, ph = _joint(tt, TT, coef, w[i], phi[i])
        if not ok and i > 0:
            ok, wi, ph = _joint(tt, TT, coef, w[i - 1], phi[i - 1])
        if ok:
            # w exact for this phi, as the bracketed solve returns it
            w[i] = _shear_rate(tt / (2.0 * (ph + ph * ph)), wi, B31, B32, k)
            phi[i] = ph
        elif not _bracketed_solve(tt, TT, coef, w, phi, i):
            return False
    return True


@numba.njit(cache=True)
def _joint(tt, TT, coef, wi, ph):
    """Newton's iteration on tau(w, phi) = tt, Tyy(w, phi) = TT from (wi, ph):
    (converged, w, phi). It gives up at once on steps that do not contract
    (far from the root: Tyy is not monotone in phi at fixed w)."""
    B31, B32, k, Bp, Br, c, S, phi_c = model.material(coef)
    if not (ph > 0 and math.isfinite(wi)):
        return False, wi, ph
    last = math.inf
    for _ in range(_JOINT_ITERATIONS):
        t = model.tau_derivs(wi, ph, B31, B32, k)
        T = model.Tyy_derivs(wi, ph, Bp, Br, c, S, phi_c)
        det = t[1] * T[2] - t[2] * T[1]
        r1, r2 = t[0] - tt, T[0] - TT
        dw = (T[2] * r1 - t[2] * r2) / det
        dp = (t[1] * r2 - T[1] * r1) / det
        if not (math.isfinite(dw) and math.isfinite(dp)):
            return False, wi, ph
        if dp >= 0.5 * ph:
            # phi stays positive: at most halved
            scale = 0.5 * ph / dp
            dw *= scale
            dp *= scale
        wi -= dw
        ph -= dp
        # quadratic convergence: the error after this step is ~ its square
        if abs(dp) <= _JOINT_TOL * ph and abs(dw) <= _JOINT_TOL * abs(wi):
            return True, wi, ph
        step = abs(dp) / ph
        if step > 0.5 * last:
            return False, wi, ph
        last = step
    return False, wi, ph


_local_solve_checked = checked_kernel(_local_solve)

#: steps of the joint (w, phi) Newton iteration before the bracketed solve
_JOINT_ITERATIONS = 8
#: relative step of the joint iteration that ends it (then at round-off)
_JOINT_TOL = 1e-8


# inlined into its one caller (numba IR): not compiled on its own, see INLINE
@numba.njit(cache=True, inline=INLINE)
def _bracketed_solve(tt, TT, coef, w, phi, i):
    """The local solve at node i by a bracketed Newton iteration in phi.

    Along tau = const, Tyy is strictly decreasing in phi (its derivative is
    det / tau_w < 0, ``docs/steady.md``), so phi is found by a bracketed
    Newton iteration with bisection, w by :func:`_shear_rate` for each trial
    phi. Returns False if there is no solution with 0 < phi < 1e6.
    """
    B31, B32, k, Bp, Br, c, S, phi_c = model.material(coef)
    lo, hi = 0.0, math.inf
    ph = phi[i] if phi[i] > 0 else 0.5
    wi = w[i] if math.isfinite(w[i]) else 0.0
    for _ in range(200):
        m = ph + ph * ph
        wi = _shear_rate(tt / (2.0 * m), wi, B31, B32, k)
        t = model.tau_derivs(wi, ph, B31, B32, k)
        T = model.Tyy_derivs(wi, ph, Bp, Br, c, S, phi_c)
        g = T[0] - TT
        if g > 0:
            lo = ph
        else:
            hi = ph
        dg = (t[1] * T[2] - t[2] * T[1]) / t[1]
        pn = ph - g / dg
        # converged: a step at round-off, or the bracket down to a few ulp
        if abs(pn - ph) <= 1e-14 * ph or hi - lo <= 4e-16 * ph:
            # quadratic convergence: the step just taken is at round-off
            m = pn + pn * pn
            w[i] = _shear_rate(tt / (2.0 * m), wi, B31, B32, k)
            phi[i] = pn
            return True
        if not lo < pn < hi:
            pn = 0.5 * (lo + hi) if hi < math.inf else 2.0 * ph + 1.0
        if pn > 1e6:
            return False
        ph = pn
    return False


@numba.njit(cache=True)
def _reduced_step(R, w, phi, c1, c2, coef, N, H, weights, p, dz):
    """Newton correction of (R, c1, c2) for the reduced equations, into dz.

    With w and phi the local solution for (R, c1, c2), the unknowns left are
    R at the nodes and c1, c2; the residual rows are the element integrals
    and U(1) = 0 (R(-1) = 2N is kept exactly). Element by element the p new
    values of R follow from the left edge value and (c1, c2): a forward march
    with one p x p solve per element, for the right-hand side and the two
    constants' columns; the 2x2 system of R(1) = 0 and U(1) = 0 gives
    (dc1, dc2). ``H[e]`` is the element's scaled integration matrix
    (p x (p + 1)). Returns the max residual.
    """
    B31, B32, k, Bp, Br, c, S, phi_c = model.material(coef)
    gx, gy = coef[I_GX], coef[I_GY]
    M = R.size
    m = H.shape[0]
    bw = np.empty(M)
    bp = np.empty(M)
    i00 = np.empty(M)
    i01 = np.empty(M)
    i10 = np.empty(M)
    i11 = np.empty(M)
    for i in range(M):
        t = model.tau_derivs(w[i], phi[i], B31, B32, k)
        T = model.Tyy_derivs(w[i], phi[i], Bp, Br, c, S, phi_c)
        det = t[1] * T[2] - t[2] * T[1]
        i00[i], i01[i] = T[2] / det, -t[2] / det
        i10[i], i11[i] = -T[1] / det, t[1] / det
        # d(w, phi)/dR at fixed c1, c2: A^-1 [gx, -gy]
        bw[i] = i00[i] * gx - i01[i] * gy
        bp[i] = i10[i] * gx - i11[i] * gy
    # x[0]: the march for the residual, x[1], x[2]: for unit dc1, dc2
    x = np.empty((3, M))
    x[0, 0] = x[1, 0] = x[2, 0] = 0.0  # the rest is written before it is read
    res = 0.0
    B = np.empty((p, p))
    rhs = np.empty((p, 3))
    for e in range(m):
        s = e * p
        for a in range(p):
            r = R[s + a + 1] - R[s]
            for b in range(p + 1):
                r += H[e, a, b] * phi[s + b]
            # max(res, |r|), as numba's max (no compiled overload: issue 25)
            res = abs(r) if abs(r) > res else res
            for b in range(p):
                B[a, b] = H[e, a, b + 1] * bp[s + b + 1]
            B[a, a] += 1.0
            # coupling to the left edge value, which is already known
            left = 1.0 - H[e, a, 0] * bp[s]
            c1col = 0.0
            c2col = 0.0
            for b in range(p + 1):
                c1col -= H[e, a, b] * i10[s + b]
                c2col -= H[e, a, b] * i11[s + b]
            rhs[a, 0] = -r + left * x[0, s]
            rhs[a, 1] = c1col + left * x[1, s]
            rhs[a, 2] = c2col + left * x[2, s]
        _solve_small(B, rhs)
        for a in range(p):
            x[0, s + a + 1] = rhs[a, 0]
            x[1, s + a + 1] = rhs[a, 1]
            x[2, s + a + 1] = rhs[a, 2]
    ru = 0.0
    for i in range(M):
        ru += weights[i] * w[i]
    rb = R[M - 1]
    res = abs(rb) if abs(rb) > res else res
    # dR_{M-1} = -rb and W . dw = -ru, with dR = x0 + x1 dc1 + x2 dc2 and
    # dw = bw dR + i00 dc1 + i01 dc2
    a11, a12, b1 = x[1, M - 1], x[2, M - 1], -rb - x[0, M - 1]
    a21, a22, b2 = 0.0, 0.0, -ru
    for i in range(M):
        wi = weights[i]
        a21 += wi * (bw[i] * x[1, i] + i00[i])
        a22 += wi * (bw[i] * x[2, i] + i01[i])
        b2 -= wi * bw[i] * x[0, i]
    det2 = a11 * a22 - a12 * a21
    dc1 = (b1 * a22 - a12 * b2) / det2
    dc2 = (a11 * b2 - a21 * b1) / det2
    for i in range(M):
        dR = x[0, i] + x[1, i] * dc1 + x[2, i] * dc2
        dz[i] = dR
        dz[M + i] = bw[i] * dR + i00[i] * dc1 + i01[i] * dc2
        dz[2 * M + i] = bp[i] * dR + i10[i] * dc1 + i11[i] * dc2
    dz[3 * M] = dc1
    dz[3 * M + 1] = dc2
    return abs(ru) if abs(ru) > res else res


_reduced_step_checked = checked_kernel(_reduced_step)


# inlined into its one caller (numba IR): not compiled on its own, see INLINE
@numba.njit(cache=True, inline=INLINE)
def _solve_small(B, rhs):
    """B x = rhs by Gaussian elimination with partial pivoting, in place
    (rhs becomes x; B is overwritten). For the p x p element blocks of
    :func:`_reduced_step`, where LAPACK's call and copies cost more than the
    elimination itself."""
    n = B.shape[0]
    r = rhs.shape[1]
    for j in range(n):
        piv = j
        big = abs(B[j, j])
        for i in range(j + 1, n):
            if abs(B[i, j]) > big:
                big, piv = abs(B[i, j]), i
        if piv != j:
            for c in range(n):
                B[j, c], B[piv, c] = B[piv, c], B[j, c]
            for c in range(r):
                rhs[j, c], rhs[piv, c] = rhs[piv, c], rhs[j, c]
        d = B[j, j]
        for i in range(j + 1, n):
            f = B[i, j] / d
            if f != 0.0:
                for c in range(j + 1, n):
                    B[i, c] -= f * B[j, c]
                for c in range(r):
                    rhs[i, c] -= f * rhs[j, c]
    for j in range(n - 1, -1, -1):
        for c in range(r):
            v = rhs[j, c]
            for k in range(j + 1, n):
                v -= B[j, k] * rhs[k, c]
            rhs[j, c] = v / B[j, j]


@numba.njit(cache=True)
def _residual_kernel(z, M, coef, N, H, weights, p, out):
    """The rows of :meth:`Problem.residual` into out."""
    B31, B32, k, Bp, Br, c, S, phi_c = model.material(coef)
    gx, gy = coef[I_GX], coef[I_GY]
    R, w, phi = z[:M], z[M : 2 * M], z[2 * M : 3 * M]
    c1, c2 = z[3 * M], z[3 * M + 1]
    for i in range(M):
        out[i] = model.tau_derivs(w[i], phi[i], B31, B32, k)[0] - c1 - gx * R[i]
        T = model.Tyy_derivs(w[i], phi[i], Bp, Br, c, S, phi_c)[0]
        out[M + i] = T - c2 + gy * R[i]
    out[2 * M] = R[0] - 2.0 * N
    for e in range(H.shape[0]):
        s = e * p
        for a in range(p):
            r = R[s + a + 1] - R[s]
            for b in range(p + 1):
                r += H[e, a, b] * phi[s + b]
            out[2 * M + 1 + s + a] = r
    out[3 * M] = R[M - 1]
    u = 0.0
    for i in range(M):
        u += weights[i] * w[i]
    out[3 * M + 1] = u


@numba.njit(cache=True)
def _velocity_kernel(w, H, out):
    """U at the nodes into out: element by element, the integral of w's
    interpolant from the element's start (``H``, as in
    :func:`_reduced_step`) added to U there."""
    m, p = H.shape[0], H.shape[1]
    out[0] = 0.0
    for e in range(m):
        s = e * p
        for a in range(p):
            v = 0.0
            for b in range(p + 1):
                v += H[e, a, b] * w[s + b]
            out[s + a + 1] = out[s] + v


@register_jitable
def _slope_at(w, phi, coef):
    """The numerators of (U'', phi') and their denominator det A at one state,
    from A [U'', phi'] = [-phi gx, phi gy]."""
    B31, B32, k, Bp, Br, c, S, phi_c = model.material(coef)
    gx, gy = coef[I_GX], coef[I_GY]
    t = model.tau_derivs(w, phi, B31, B32, k)
    T = model.Tyy_derivs(w, phi, Bp, Br, c, S, phi_c)
    det = t[1] * T[2] - t[2] * T[1]
    rx, ry = -phi * gx, phi * gy
    return T[2] * rx - t[2] * ry, t[1] * ry - T[1] * rx, det


@numba.njit(cache=True)
def _slopes(w, phi, coef, out):
    """(U'', phi') from A [U'', phi'] = [-phi gx, phi gy] at each node."""
    for i in range(w.size):
        a, b, det = _slope_at(w[i], phi[i], coef)
        out[0, i] = a / det
        out[1, i] = b / det


@numba.njit(cache=True)
def _curvature_kernel(w, phi, coef, step, out):
    """out = (U'', phi', phi'') at each state (w, phi): the slopes, and phi''
    as their directional difference along (U'', phi') with the relative step
    ``step`` (the derivative of phi' along the solution); all three 0 where
    a local system is singular, phi'' 0 where it is not finite."""
    for i in range(w.size):
        a, b, det = _slope_at(w[i], phi[i], coef)
        out[0, i], out[1, i], out[2, i] = 0.0, 0.0, 0.0
        if det == 0.0:
            continue
        u2, p1 = a / det, b / det
        out[0, i], out[1, i] = u2, p1
        a1, b1, d1 = _slope_at(w[i] + step * u2, phi[i] + step * p1, coef)
        a2, b2, d2 = _slope_at(w[i] - step * u2, phi[i] - step * p1, coef)
        if d1 != 0.0 and d2 != 0.0:
            cv = (b1 / d1 - b2 / d2) / (2.0 * step)
            if math.isfinite(cv):
                out[2, i] = cv


@numba.njit(cache=True)
def _root(edges, p, x, bw, values, a, b):
    """A sign change of the interpolant of values in [a, b]: Illinois regula falsi."""
    out = np.empty((1, 1))
    pt = np.empty(1)
    pt[0] = a
    _evaluate(edges, p, x, bw, values, pt, out)
    fa = out[0, 0]
    pt[0] = b
    _evaluate(edges, p, x, bw, values, pt, out)
    fb = out[0, 0]
    side = 0
    m = 0.5 * (a + b)
    for _ in range(100):
        if fb == fa:
            m = 0.5 * (a + b)
        else:
            m = b - fb * (b - a) / (fb - fa)
        if not a < m < b:
            m = 0.5 * (a + b)
        pt[0] = m
        _evaluate(edges, p, x, bw, values, pt, out)
        fm = out[0, 0]
        if fm == 0.0 or b - a < 1e-15:
            break
        if (fm > 0) == (fa > 0):
            a, fa = m, fm
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = m, fm
            if side == 1:
                fa *= 0.5
            side = 1
    return m
