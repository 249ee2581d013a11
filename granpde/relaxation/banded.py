"""Banded matrices: the storage, an in-place LU with partial pivoting, the solve.

The interleaved unknowns of :mod:`granpde.relaxation.grid` make the
relaxation's Jacobian banded with :data:`KL` sub- and :data:`KU` super-diagonals. A
banded matrix of order m is stored by rows, LAPACK-like: entry (r, c) sits at
``band[r, c - r + KL]`` of an ``(m, 2 KL + KU + 1)`` array, whose extra KL columns
hold the fill-in of pivoting. The factorisation follows LAPACK's ``gbtrf``; the
functions are compiled with numba (and cached on disk), O(m).

:func:`band_lu` and :func:`band_solve` are the relaxation's, inside its time
step. :func:`bordered_lu` and its solves (:class:`BorderedBandLU`) factor a
banded matrix with a dense last row and column, the bordering of a mean
constraint and its multiplier: the finite-volume steady system of
:mod:`granpde.relaxation.fv_steady`. At m = 511 a factorisation and a solve take tens of
microseconds, a sparse LU of the same matrix milliseconds
(``benchmarks/banded.py``).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "KL",
    "KU",
    "band_lu",
    "band_solve",
    "bordered_lu",
    "bordered_solve",
    "bordered_solve_transposed",
    "band_matvec",
    "BorderedBandLU",
]

KL = KU = 3  # lower / upper bandwidth of the interleaved Jacobian

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


#: the steps the two factorisations share, inlined into them by numba (measured
#: same-run against the loops written out in each: benchmarks/banded.py)
_step = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")


@_step
def _pivot_row(a, k, rows):
    """Partial pivoting at step ``k``: the row among k .. min(rows, k + KL + 1) - 1
    with the largest ``|a[i, k]|`` (the first of equal ones), and that value."""
    p = k
    amax = abs(a[k, KL])
    for i in range(k + 1, min(rows, k + KL + 1)):
        v = abs(a[i, k - i + KL])
        if v > amax:
            amax = v
            p = i
    return p, amax


@_step
def _swap_rows(a, k, p, jmax):
    """Interchange rows ``k`` and ``p`` over columns k .. jmax (row storage)."""
    for j in range(k, jmax + 1):
        tmp = a[k, j - k + KL]
        a[k, j - k + KL] = a[p, j - p + KL]
        a[p, j - p + KL] = tmp


@_step
def _eliminate(a, k, i, jmax, pivot):
    """Row ``i`` (below ``k``, at most KL) minus its multiplier (over
    ``pivot``, ``a[k, k]``) times row ``k`` over columns k + 1 .. jmax; the
    multiplier is stored in its place and returned."""
    lik = a[i, k - i + KL] / pivot
    a[i, k - i + KL] = lik
    if lik != 0.0:
        for j in range(k + 1, jmax + 1):
            a[i, j - i + KL] -= lik * a[k, j - k + KL]
    return lik


@_jit
def band_lu(a, piv):
    """In-place LU with partial pivoting of a banded matrix (LAPACK gbtrf scheme).

    Returns False if the matrix is singular.
    """
    n = a.shape[0]
    for k in range(n):
        p, amax = _pivot_row(a, k, n)
        piv[k] = p
        if amax == 0.0:
            return False
        jmax = min(n - 1, k + KU + KL)
        if p != k:
            _swap_rows(a, k, p, jmax)
        pivot = a[k, KL]
        for i in range(k + 1, min(n, k + KL + 1)):
            _eliminate(a, k, i, jmax, pivot)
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
def bordered_lu(a, col, last, piv, mult):
    """In-place LU with partial pivoting of a banded matrix with a dense border.

    The matrix, of order N: rows 0..N-2 banded in columns 0..N-2 (``a``, the
    row storage; its row N-1 and any entry in column N-1 are not used), its
    last column ``col`` (length N: ``col[i]`` is entry (i, N-1)) and its last
    row ``last`` (length N), both dense: a mean constraint and its Lagrange
    multiplier beside a banded operator. :func:`band_lu`'s elimination on
    the banded rows, pivoting among them only, carries the border along: the
    column as one more entry of each row (no fill-in), the row eliminated
    alongside (its multipliers go to ``mult``, its last entry ends as the
    last pivot). This is the LU of the whole matrix, in O(N) like the banded
    one, and backward stable as long as the border's entries are not the
    largest of their columns (a constraint scaled like its neighbours).

    Returns False if the matrix is singular or not finite.
    """
    n = a.shape[0]
    for k in range(n - 1):
        p, amax = _pivot_row(a, k, n - 1)
        piv[k] = p
        if amax == 0.0 or not amax < np.inf:
            return False
        jmax = min(n - 2, k + KU + KL)
        if p != k:
            _swap_rows(a, k, p, jmax)
            tmp = col[k]
            col[k] = col[p]
            col[p] = tmp
        pivot = a[k, KL]
        for i in range(k + 1, min(n - 1, k + KL + 1)):
            lik = _eliminate(a, k, i, jmax, pivot)
            if lik != 0.0:
                col[i] -= lik * col[k]
        lik = last[k] / pivot
        mult[k] = lik
        if lik != 0.0:
            for j in range(k + 1, jmax + 1):
                last[j] -= lik * a[k, j - k + KL]
            last[n - 1] -= lik * col[k]
    piv[n - 1] = n - 1
    return last[n - 1] != 0.0 and abs(last[n - 1]) < np.inf


@_jit
def bordered_solve(a, col, last, piv, mult, b):
    """Solve with the factors of :func:`bordered_lu`, overwriting ``b``."""
    n = a.shape[0]
    for k in range(n - 1):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
        for i in range(k + 1, min(n - 1, k + KL + 1)):
            b[i] -= a[i, k - i + KL] * b[k]
        b[n - 1] -= mult[k] * b[k]
    b[n - 1] /= last[n - 1]
    for i in range(n - 2, -1, -1):
        s = b[i] - col[i] * b[n - 1]
        for j in range(i + 1, min(n - 1, i + KU + KL + 1)):
            s -= a[i, j - i + KL] * b[j]
        b[i] = s / a[i, KL]


@_jit
def bordered_solve_transposed(a, col, last, piv, mult, b):
    """Solve the transposed system with the factors of :func:`bordered_lu`.

    The elimination's steps make ``E_{N-2} ... E_0 A = U`` (``E_k``: the row
    interchange of step k, then its multipliers, the border's among them),
    so ``A^-T = E_0^T ... E_{N-2}^T U^-T``: a forward substitution with
    ``U^T``, then the steps transposed in reverse order.
    """
    n = a.shape[0]
    for i in range(n - 1):
        s = b[i]
        for j in range(max(0, i - KU - KL), i):
            s -= a[j, i - j + KL] * b[j]
        b[i] = s / a[i, KL]
    s = b[n - 1]
    for j in range(n - 1):
        s -= col[j] * b[j]
    b[n - 1] = s / last[n - 1]
    for k in range(n - 2, -1, -1):
        s = b[k] - mult[k] * b[n - 1]
        for i in range(k + 1, min(n - 1, k + KL + 1)):
            s -= a[i, k - i + KL] * b[i]
        b[k] = s
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp


def band_matvec(band: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A x`` for a banded matrix in the row storage (before factorisation)."""
    m = band.shape[0]
    out = band[:, KL] * x
    for off in range(1, KL + 1):  # sub-diagonals: out[r] += A[r, r - off] x[r - off]
        out[off:] += band[off:, KL - off] * x[: m - off]
    for off in range(1, KU + 1):
        out[: m - off] += band[: m - off, KL + off] * x[off:]
    return out


class BorderedBandLU:
    """The LU of a banded matrix with a dense last row and column.

    :func:`bordered_lu` factors it once, O(N); each solve, plain or
    transposed (:func:`bordered_solve`, :func:`bordered_solve_transposed`),
    is O(N) too, for one right-hand side or the columns of a 2-D one.

    Args:
        band: the banded part in row storage, shape (N, 2 KL + KU + 1) (the
            last KL columns: room for the fill-in); its row N-1 and its
            entries in column N-1 are not used. Not modified.
        col: the last column, length N (its last entry is not used:
            ``last[N-1]`` is the corner).
        last: the last row, length N.

    Raises:
        numpy.linalg.LinAlgError: the matrix is singular or not finite.
    """

    def __init__(self, band: np.ndarray, col: np.ndarray, last: np.ndarray):
        self.N = band.shape[0]
        self.lu = np.array(band, dtype=float)
        self.col = np.array(col, dtype=float)
        self.last = np.array(last, dtype=float)
        self.piv = np.empty(self.N, dtype=np.int64)
        self.mult = np.zeros(self.N)
        finite = np.all(np.isfinite(self.col)) and np.all(np.isfinite(self.last))
        if not (
            finite and bordered_lu(self.lu, self.col, self.last, self.piv, self.mult)
        ):
            msg = f"the bordered banded matrix (order {self.N}) is singular"
            raise np.linalg.LinAlgError(msg)
        pivots = np.abs(np.append(self.lu[:-1, KL], self.last[-1]))
        #: smallest over largest pivot: a cheap sign of near-singularity
        self.pivot_ratio = float(pivots.min() / pivots.max())

    def solve(self, b: np.ndarray, transposed: bool = False) -> np.ndarray:
        """``A^-1 b`` (``A^-T b`` with ``transposed``), b of shape (N,) or (N, r)."""
        kernel = bordered_solve_transposed if transposed else bordered_solve
        x = np.array(b, dtype=float)
        factors = (self.lu, self.col, self.last, self.piv, self.mult)
        if x.ndim == 1:
            kernel(*factors, x)
            return x
        for j in range(x.shape[1]):
            c = np.ascontiguousarray(x[:, j])
            kernel(*factors, c)
            x[:, j] = c
        return x
