"""Banded LUs (granpde.relaxation.banded): the bordered one against dense solves."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg

from granpde.relaxation import banded
from granpde.relaxation.banded import KL, KU, BorderedBandLU, band_matvec

WIDTH = 2 * KL + KU + 1


def _random_bordered(m: int, seed: int):
    """A random well-conditioned banded matrix with a dense last row and
    column: its row storage, border and dense form."""
    rng = np.random.default_rng(seed)
    band = np.zeros((m, WIDTH))
    A = np.zeros((m, m))
    for r in range(m - 1):
        for off in range(KL + KU + 1):
            c = r + off - KL
            if 0 <= c < m - 1:
                v = rng.standard_normal() + (4.0 if c == r else 0.0)
                band[r, off] = A[r, c] = v
    col, last = rng.standard_normal(m), rng.standard_normal(m)
    last[-1] += 4.0
    A[: m - 1, m - 1] = col[: m - 1]
    A[m - 1] = last
    return band, col, last, A


@pytest.mark.parametrize("m", [2, 5, 40, 160])
def test_bordered_lu_matches_a_dense_solve(m):
    band, col, last, A = _random_bordered(m, seed=m)
    lu = BorderedBandLU(band, col, last)
    rng = np.random.default_rng(1)
    b = rng.standard_normal(m)
    B = rng.standard_normal((m, 3))

    def rel(x, ref):
        return np.max(np.abs(x - ref)) / np.max(np.abs(ref))

    # these matrices have condition numbers of 2 to 90; a backward-stable LU
    # is then within 1e-16 * cond (measured 0 to 8e-16, relative)
    assert rel(lu.solve(b), np.linalg.solve(A, b)) < 1e-12
    assert rel(lu.solve(B), np.linalg.solve(A, B)) < 1e-12
    assert rel(lu.solve(b, transposed=True), np.linalg.solve(A.T, b)) < 1e-12
    # the factors are reused: the inputs are not modified
    np.testing.assert_array_equal(BorderedBandLU(band, col, last).solve(b), lu.solve(b))


def test_a_pivot_among_the_banded_rows_is_taken():
    # a zero on the diagonal: partial pivoting must swap two banded rows
    band, col, last, A = _random_bordered(30, seed=3)
    band[0, KL] = A[0, 0] = 0.0
    lu = BorderedBandLU(band, col, last)
    assert lu.piv[0] != 0
    b = np.arange(30.0)
    np.testing.assert_allclose(lu.solve(b), np.linalg.solve(A, b), rtol=1e-10)


def test_a_singular_matrix_is_refused():
    band, col, last, _ = _random_bordered(20, seed=4)
    band[:, :] = 0.0
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        BorderedBandLU(band, col, last)
    band, col, last, _ = _random_bordered(20, seed=4)
    last[3] = np.nan
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        BorderedBandLU(band, col, last)


def test_band_matvec_is_the_dense_product():
    band, _, _, _ = _random_bordered(25, seed=5)
    A = np.zeros((25, 25))
    for r in range(25):
        for off in range(KL + KU + 1):
            c = r + off - KL
            if 0 <= c < 25:
                A[r, c] = band[r, off]
    x = np.linspace(-1.0, 2.0, 25)
    np.testing.assert_allclose(band_matvec(band, x), A @ x, rtol=1e-14, atol=1e-14)


# --- moved from test_relax.py ---


def random_banded(m, rng, diagonal):
    """Dense m x m matrix with granpde's bandwidths (KL below, KU above the
    diagonal), normal random entries and the given diagonal."""
    KL, KU = banded.KL, banded.KU
    rows, cols = np.indices((m, m))
    A = np.where((cols - rows <= KU) & (rows - cols <= KL), rng.normal(size=(m, m)), 0)
    A[np.diag_indices(m)] = diagonal
    return A


def granpde_band(A):
    """granpde's row storage: ``band[r, c - r + KL] = A[r, c]``; the KL extra
    columns on the right receive the fill-in of row interchanges."""
    KL, KU = banded.KL, banded.KU
    m = A.shape[0]
    band = np.zeros((m, 2 * KL + KU + 1))
    for r in range(m):
        for c in range(max(0, r - KL), min(m, r + KU + 1)):
            band[r, c - r + KL] = A[r, c]
    return band


def scipy_band(A):
    """LAPACK/scipy column storage: ``ab[KU + r - c, c] = A[r, c]``."""
    KL, KU = banded.KL, banded.KU
    m = A.shape[0]
    ab = np.zeros((KL + KU + 1, m))
    for r in range(m):
        for c in range(max(0, r - KL), min(m, r + KU + 1)):
            ab[KU + r - c, c] = A[r, c]
    return ab


DIAGONALS = {
    # dominant diagonal: no row interchange is needed
    "dominant": lambda m, rng: 8.0 + rng.uniform(0, 1, m),
    # tiny or zero diagonal: elimination without row interchanges is unstable
    # or impossible, so the comparison exercises the pivoting and its fill-in
    "small": lambda m, rng: 1e-3 * rng.normal(size=m),
    "zero": lambda m, rng: np.zeros(m),
}


@pytest.mark.parametrize("m", [2, 3, 7, 25, 101])
@pytest.mark.parametrize("kind", list(DIAGONALS))
def test_banded_lu_solves_like_scipy_solve_banded(kind, m):
    rng = np.random.default_rng(m)
    A = random_banded(m, rng, DIAGONALS[kind](m, rng))
    B = rng.normal(size=(m, 2))
    band = granpde_band(A)
    piv = np.empty(m, dtype=np.int64)
    assert banded.band_lu(band, piv)
    if kind != "dominant":
        assert np.any(piv != np.arange(m))  # rows were interchanged
    cond = np.linalg.cond(A)
    for b in B.T:  # the factors are reused for a second right-hand side
        ref = linalg.solve_banded((banded.KL, banded.KU), scipy_band(A), b)
        x = b.copy()
        banded.band_solve(band, piv, x)
        # both are backward-stable partial-pivoting LUs: they agree to the
        # forward error bound, a few eps times the condition number
        # (observed: at most 0.05 eps cond)
        assert (
            np.abs(x - ref).max() <= 10 * np.finfo(float).eps * cond * np.abs(ref).max()
        )


def test_banded_lu_reports_a_singular_matrix():
    A = random_banded(9, np.random.default_rng(0), 1.0)
    A[:, 4] = 0.0  # a zero column: no pivot can be found in it
    assert not banded.band_lu(granpde_band(A), np.empty(9, dtype=np.int64))
