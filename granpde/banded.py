"""Banded matrices: the storage, an in-place LU with partial pivoting, the solve.

The interleaved unknowns of :mod:`granpde.grid` make the relaxation's Jacobian
banded with :data:`KL` sub- and :data:`KU` super-diagonals. A banded matrix of
order m is stored by rows, LAPACK-like: entry (r, c) sits at
``band[r, c - r + KL]`` of an ``(m, 2 KL + KU + 1)`` array, whose extra KL
columns hold the fill-in of pivoting. The factorisation follows LAPACK's
``gbtrf``; both functions are compiled with numba (and cached on disk), O(m).
"""

from __future__ import annotations

import numba

__all__ = ["KL", "KU", "band_lu", "band_solve"]

KL = KU = 3  # lower / upper bandwidth of the interleaved Jacobian

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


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
