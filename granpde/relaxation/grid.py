"""The staggered grid: coordinates and how the state is stored, in one place.

``n`` cells of width ``dy = 2/n`` on [-1, 1]. The volume fraction phi lives at
the cell centres ``y_j = -1 + (j + 1/2) dy``, the velocity U at the faces
``y_i = -1 + i dy`` (i = 0..n; the plates are i = 0 and i = n, where U = 0).

py-pde collections need one grid for all fields, so the state is a
:class:`pde.FieldCollection` of two fields on ``CartesianGrid([[-1, 1]], n)``:
``phi`` at the cells, and ``U`` stored as each cell's *lower-face* value
(value j is U at face j). The bottom plate is value 0 (always 0); the top
plate's U = 0 is implied. Every conversion between this storage, the n + 1 face
values and the interleaved unknowns of the kernels lives here. The conversions
the compiled kernels call (:func:`state_to_z`, :func:`z_to_state`) are compiled
with numba themselves, so that Python and the kernels share one definition.
:func:`prolong` carries a state from one number of cells to another (the warm
starts of the finite-volume steady Newton, the 2n check of the stability).
"""

from __future__ import annotations

import numba
import numpy as np
from pde import CartesianGrid, FieldCollection, ScalarField

__all__ = [
    "cell_centres",
    "faces",
    "face_position",
    "make_grid",
    "make_state",
    "face_velocity",
    "face_values",
    "state_to_z",
    "interleave",
    "z_to_state",
    "unknown_position",
    "prolong",
    "cubic_spline",
]


def cell_centres(n: int) -> np.ndarray:
    """The n cell centres, where phi lives."""
    return -1.0 + (np.arange(n) + 0.5) * (2.0 / n)


def faces(n: int) -> np.ndarray:
    """The n + 1 cell faces, where U lives (plates included)."""
    return np.linspace(-1.0, 1.0, n + 1)


def face_position(index: int, n: int) -> float:
    """Position of face ``index`` (0..n) of ``n`` cells: ``-1 + index dy``."""
    return -1.0 + index * 2.0 / n


def make_grid(n: int) -> CartesianGrid:
    """The py-pde grid of ``n`` cells on [-1, 1].

    Raises:
        ValueError: ``n`` is not an integer >= 4.
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 4:
        msg = f"n={n!r} must be an integer >= 4 (number of cells)"
        raise ValueError(msg)
    return CartesianGrid([[-1.0, 1.0]], int(n))


def make_state(grid: CartesianGrid, params) -> FieldCollection:
    """The uniform start of :class:`~granpde.core.params.Params` ``params``: U = 0,
    phi = N everywhere."""
    phi = ScalarField(grid, params.N, label="phi")
    U = ScalarField(grid, 0.0, label="U")
    return FieldCollection([phi, U])


def face_velocity(data: np.ndarray) -> np.ndarray:
    """U at all n + 1 faces from state data of shape (2, n) (top plate: 0)."""
    return np.append(np.asarray(data[1], dtype=float), 0.0)


def face_values(z: np.ndarray) -> np.ndarray:
    """U at all n + 1 faces from the interleaved unknowns z (the plates' 0
    added at both ends)."""
    return np.concatenate([[0.0], z[1::2], [0.0]])


@numba.njit(cache=True)
def state_to_z(data: np.ndarray) -> np.ndarray:
    """Interleaved unknowns ``z = [phi_0, U_1, phi_1, ..., U_{n-1}, phi_{n-1}]``
    (length 2n - 1) from state data of shape (2, n)."""
    # element by element, in both kernels: a slice assignment from an array
    # compiles numba's shape-mismatch message (str, repr, f-strings), about
    # 3 s of CPU in a cold start
    n = data.shape[1]
    z = np.empty(2 * n - 1)
    for i in range(n):
        z[2 * i] = data[0, i]
    for i in range(1, n):
        z[2 * i - 1] = data[1, i]
    return z


def interleave(phi: np.ndarray, U_faces: np.ndarray) -> np.ndarray:
    """Interleaved unknowns z from phi at the n cells and U at the n + 1 faces
    (the plate values are dropped: they are 0)."""
    n = phi.size
    z = np.empty(2 * n - 1)
    z[0::2] = phi
    z[1::2] = U_faces[1:n]
    return z


@numba.njit(cache=True)
def z_to_state(z: np.ndarray, data: np.ndarray) -> None:
    """Write z back into state data (bottom-plate velocity set to 0)."""
    n = data.shape[1]
    for i in range(n):
        data[0, i] = z[2 * i]
    data[1, 0] = 0.0
    for i in range(1, n):
        data[1, i] = z[2 * i - 1]


def unknown_position(index: int, n: int) -> float:
    """Position of interleaved unknown ``index``: a cell centre (phi, even
    index) or an interior face (U, odd index)."""
    dy = 2.0 / n
    if index % 2 == 0:
        return -1.0 + (index // 2 + 0.5) * dy
    return -1.0 + (index + 1) // 2 * dy


def prolong(z: np.ndarray, n_new: int, N: float | None) -> np.ndarray:
    """z on n cells interpolated onto ``n_new`` cells, phi rescaled to mean N
    (not rescaled for None; z itself where it has ``n_new`` cells).

    Cubic splines (linear where a spline would take phi to 0 or below, next
    to a compaction front): from n = 256 to 512 the start is 3e-5 to 2e-3
    off the state there (linear: 3e-4 to 4e-3; the rest is the grids'
    discretisation difference) and Newton's method takes 0-1 step fewer.
    The splines are scipy's ``CubicSpline`` (not-a-knot ends), compiled
    (:func:`cubic_spline`: 0.02 ms against 0.6 ms for the two of them at
    n = 256).
    """
    n = (z.size + 1) // 2
    if n == n_new:
        return np.asarray(z, dtype=float)
    yc, yf = cell_centres(n), faces(n)
    U_old = face_values(z)
    if n >= 4:
        phi = cubic_spline(yc, z[0::2], cell_centres(n_new))
        U = cubic_spline(yf, U_old, faces(n_new))
    if n < 4 or (N is not None and np.any(phi <= 0)):
        phi = np.interp(cell_centres(n_new), yc, z[0::2])
        U = np.interp(faces(n_new), yf, U_old)
    if N is not None:
        phi *= N / phi.mean()
    return interleave(phi, U)


def cubic_spline(x: np.ndarray, y: np.ndarray, x_new: np.ndarray) -> np.ndarray:
    """The not-a-knot cubic spline through (x, y) at ``x_new``, extrapolated
    beyond the ends by the end pieces: ``scipy.interpolate.CubicSpline(x,
    y)(x_new)`` (its default ends; equal within round-off, 1e-15 of max |y|
    in ``tests/relaxation/test_fv_steady.py``), compiled, without scipy's checks and
    piecewise-polynomial object.

    Args:
        x: increasing abscissae, at least 4.
        y: the values there.
        x_new: where to evaluate, increasing.
    """
    x = np.ascontiguousarray(x, dtype=float)
    if x.size < 4:
        msg = f"a not-a-knot cubic spline needs at least 4 points, got {x.size}"
        raise ValueError(msg)
    x_new = np.ascontiguousarray(x_new, dtype=float)
    out = np.empty(x_new.size)
    _spline(x, np.ascontiguousarray(y, dtype=float), x_new, out)
    return out


@numba.njit(cache=True, nogil=True)
def _spline(x, y, x_new, out):
    """out := the not-a-knot spline through (x, y) at x_new (both increasing).

    The slopes s at the knots solve scipy's tridiagonal system (its end rows:
    the not-a-knot conditions), here by elimination without pivoting (the
    pivots, at least dx, stay away from 0 on these grids); each piece is
    then the cubic Hermite interpolant of its end values and slopes, written
    as scipy's polynomial coefficients."""
    n = x.size
    dx = x[1:] - x[:-1]
    slope = (y[1:] - y[:-1]) / dx
    lower, diag, upper, b = np.zeros(n), np.empty(n), np.zeros(n), np.empty(n)
    d = x[2] - x[0]
    diag[0], upper[0] = dx[1], d
    b[0] = ((dx[0] + 2.0 * d) * dx[1] * slope[0] + dx[0] ** 2 * slope[1]) / d
    for i in range(1, n - 1):
        lower[i], diag[i], upper[i] = dx[i], 2.0 * (dx[i - 1] + dx[i]), dx[i - 1]
        b[i] = 3.0 * (dx[i] * slope[i - 1] + dx[i - 1] * slope[i])
    d = x[n - 1] - x[n - 3]
    lower[n - 1], diag[n - 1] = d, dx[n - 3]
    b[n - 1] = (
        dx[n - 2] ** 2 * slope[n - 3] + (2.0 * d + dx[n - 2]) * dx[n - 3] * slope[n - 2]
    ) / d
    for i in range(1, n):  # forward elimination
        w = lower[i] / diag[i - 1]
        diag[i] -= w * upper[i - 1]
        b[i] -= w * b[i - 1]
    s = b
    s[n - 1] /= diag[n - 1]
    for i in range(n - 2, -1, -1):
        s[i] = (s[i] - upper[i] * s[i + 1]) / diag[i]
    k = 0
    for j in range(x_new.size):
        xj = x_new[j]
        while k < n - 2 and xj >= x[k + 1]:
            k += 1
        t = (s[k] + s[k + 1] - 2.0 * slope[k]) / dx[k]
        c0 = t / dx[k]
        c1 = (slope[k] - s[k]) / dx[k] - t
        h = xj - x[k]
        out[j] = ((c0 * h + c1) * h + s[k]) * h + y[k]
