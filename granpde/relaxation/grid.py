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
    "state_to_z",
    "interleave",
    "z_to_state",
    "unknown_position",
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
