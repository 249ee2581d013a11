"""The linear algebra of the continuation: the bordered systems
``[[J, F_p], [row]]`` of the corrector and the tangent, for dense, banded
(:class:`BandedMatrix`), sparse and factorised Jacobians, by LAPACK, by
block elimination with one step of iterative refinement, or by a sparse LU
of the whole bordered matrix where J is singular (at a fold).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from scipy.sparse.linalg import splu

__all__ = [
    "BandedMatrix",
]


class BandedMatrix(NamedTuple):
    """A banded matrix in the layout of :func:`scipy.linalg.solve_banded`.

    Entry (i, j) of the matrix is ``ab[u + i - j, j]``.

    Attributes:
        lower: number of sub-diagonals.
        upper: number of super-diagonals.
        ab: array of shape (lower + upper + 1, m).
    """

    lower: int
    upper: int
    ab: np.ndarray

    def tosparse(self) -> sp.csc_matrix:
        """The same matrix as a sparse CSC matrix."""
        m = self.ab.shape[1]
        offsets = self.upper - np.arange(self.lower + self.upper + 1)
        return sp.dia_matrix((self.ab, offsets), shape=(m, m)).tocsc()


class _Failure(Exception):
    """A corrector that did not converge (internal)."""


class _Problem:
    """The residual, its derivatives and the bordered solves of :func:`trace`."""

    def __init__(
        self, residual, jacobian, dresidual_dp, m, p_scale, bounds, factorize=None
    ):
        self.residual, self.jacobian, self.dresidual_dp = (
            residual,
            jacobian,
            dresidual_dp,
        )
        # the sparse LU of J and of the bordered matrix (trace's factorize)
        self.factorize = splu if factorize is None else factorize
        self.m = m
        self.h = 1e-6 * p_scale  # central difference step of dF/dp
        self.lo, self.hi = bounds
        self.nfev = self.njev = 0

    def F(self, z, p) -> np.ndarray:
        self.nfev += 1
        return np.asarray(self.residual(z, p), dtype=float)

    def Fp(self, z, p) -> np.ndarray:
        if self.dresidual_dp is not None:
            return np.asarray(self.dresidual_dp(z, p), dtype=float)
        # second-order differences, error O(h^2): central, or one-sided where
        # p + h or p - h would leave the parameter range (a residual may be
        # undefined there, e.g. an angle beyond 90 degrees)
        h = self.h
        if p + h > self.hi:
            h = -h
        elif p - h >= self.lo:
            return (self.F(z, p + h) - self.F(z, p - h)) / (2.0 * h)
        f0, f1, f2 = self.F(z, p), self.F(z, p + h), self.F(z, p + 2 * h)
        return (-3.0 * f0 + 4.0 * f1 - f2) / (2.0 * h)

    def bordered(self, z, p, row: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """A solver of ``[[J, F_p], [row]] x = b`` at (z, p).

        Raises:
            _Failure: the bordered matrix is singular or not finite.
        """
        self.njev += 1
        J = self.jacobian(z, p)
        Fp = self.Fp(z, p)
        m = self.m
        if callable(getattr(J, "solve", None)) and not (
            sp.issparse(J) or isinstance(J, (np.ndarray, BandedMatrix))
        ):
            return _bordering(J, Fp, row, m)
        try:
            if isinstance(J, BandedMatrix):
                J = J.tosparse()
            if sp.issparse(J):
                fast = _sparse_bordering(J, Fp, row, m, self.factorize)
                if fast is not None:
                    return fast
                A = sp.bmat(
                    [
                        [sp.csc_matrix(J), sp.csc_matrix(Fp.reshape(m, 1))],
                        [
                            sp.csc_matrix(row.reshape(1, m + 1)[:, :m]),
                            sp.csc_matrix([[row[m]]]),
                        ],
                    ],
                    format="csc",
                )
                if not np.all(np.isfinite(A.data)):
                    raise _Failure("non-finite Jacobian")
                return _Solver(self.factorize(A).solve, row)
            J = np.asarray(J, dtype=float)
            if J.shape != (m, m):
                msg = f"jacobian returned shape {J.shape}, expected {(m, m)}"
                raise ValueError(msg)
            A = np.empty((m + 1, m + 1))
            A[:m, :m] = J
            A[:m, m] = Fp
            A[m] = row
            if not np.all(np.isfinite(A)):
                raise _Failure("non-finite Jacobian")
            lu = la.lu_factor(A, check_finite=False)
            if np.any(np.diag(lu[0]) == 0.0):
                raise _Failure("singular bordered matrix")
            return _Solver(lambda b: la.lu_solve(lu, b, check_finite=False), row)
        except RuntimeError as err:  # splu: "Factor is exactly singular"
            raise _Failure(str(err)) from err


def _sparse_bordering(J, Fp, row, m, factorize=splu):
    """Block elimination with a sparse LU of J alone, refined once.

    Cheaper than the LU of the bordered matrix (whose dense last row and
    column cost a sparse assembly and fill-in: 6.9 ms against 1.5 ms for a
    collocation Jacobian of 725 unknowns). Every solve is followed by one
    step of iterative refinement with the bordered matrix itself, which keeps
    it accurate as J approaches a fold. None (use the full bordered LU) if J
    is singular or the elimination's pivot is small.
    """
    J = sp.csc_matrix(J)
    if not np.all(np.isfinite(J.data)):
        raise _Failure("non-finite Jacobian")
    try:
        lu = factorize(J)
    except RuntimeError:
        return None
    c = lu.solve(Fp)
    rz, rp = row[:m], float(row[m])
    denom = rp - float(np.dot(rz, c))
    size = abs(rp) + float(np.linalg.norm(rz)) * float(np.linalg.norm(c))
    if (
        not (np.all(np.isfinite(c)) and math.isfinite(denom))
        or abs(denom) < 1e-8 * size
    ):
        return None

    def eliminate(b):
        a = lu.solve(b[:m])
        dp = (b[m] - float(np.dot(rz, a))) / denom
        return np.append(a - c * dp, dp)

    def solve(b):
        x = eliminate(b)
        r = b - np.append(J @ x[:m] + Fp * x[m], float(np.dot(row, x)))
        return x + eliminate(r)

    return _Solver(solve, row)


def _bordering(J, Fp, row, m):
    """The bordered solver by block elimination from a solver of J.

    ``J.solve(b)`` returns ``J^-1 b``. With ``J a = b_z`` and ``J c = F_p``:
    ``dp = (b_p - r_z . a) / (r_p - r_z . c)``, ``dz = a - c dp`` (Keller's
    bordering; J must be regular, i.e. not exactly at a fold).
    """
    c = np.asarray(J.solve(Fp), dtype=float)
    rz, rp = row[:m], row[m]
    denom = rp - float(np.dot(rz, c))
    if not (np.all(np.isfinite(c)) and math.isfinite(denom) and denom != 0.0):
        raise _Failure("singular bordered matrix (block elimination)")

    def solve(b):
        a = np.asarray(J.solve(b[:m]), dtype=float)
        dp = (b[m] - float(np.dot(rz, a))) / denom
        return np.append(a - c * dp, dp)

    return _Solver(solve, row)


class _Solver:
    """A factored bordered matrix: ``solver(b)`` solves, ``.row`` is its last row."""

    def __init__(self, solve, row):
        self.solve, self.row = solve, np.array(row, dtype=float)

    def __call__(self, b):
        return self.solve(b)

    def with_row(self, row: np.ndarray) -> _Solver | None:
        """The same matrix with its last row replaced by ``row``.

        ``A + e d^T`` (e the last unit vector, d = row - self.row) is solved
        by Sherman-Morrison with two solves of A. The denominator is ``row .
        A^-1 e``, the new row against A's tangent direction: far from 0 for
        consecutive tangents (None if it is not).
        """
        m1 = self.row.size
        e = np.zeros(m1)
        e[-1] = 1.0
        u = self.solve(e)
        d = np.asarray(row, dtype=float) - self.row
        denom = 1.0 + float(np.dot(d, u))
        if not (math.isfinite(denom) and abs(denom) > 1e-8):
            return None

        def solve(b):
            y = self.solve(b)
            return y - u * (float(np.dot(d, y)) / denom)

        return _Solver(solve, row)
