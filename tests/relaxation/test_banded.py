"""Banded LUs (granpde.relaxation.banded): the bordered one against dense solves."""

from __future__ import annotations

import numpy as np
import pytest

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
