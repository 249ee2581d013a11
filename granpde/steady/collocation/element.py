"""The reference element and the mesh of the collocation solver.

Chebyshev-Lobatto points of degree p with their integration matrix and
barycentric weights (:func:`reference_element`), the differentiation and
Chebyshev-coefficient matrices, barycentric interpolation (compiled
:func:`_evaluate`), a :class:`Mesh` of elements on [-1, 1] and the
resampling of node values between degrees (:func:`_resampling`,
:func:`_on_elements`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.sparse as sp

__all__ = ["Mesh", "reference_element"]


_REF_CACHE: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def reference_element(p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lobatto points x (ascending, on [-1, 1]), integration matrix and
    barycentric weights of degree p.

    ``I[j, k] = integral from -1 to x_j of the k-th Lagrange polynomial``, so
    ``I @ f`` integrates the interpolant of f exactly; ``I[-1]`` are the
    Clenshaw-Curtis weights.
    """
    if p not in _REF_CACHE:
        x = -np.cos(np.pi * np.arange(p + 1) / p)
        V = np.polynomial.chebyshev.chebvander(x, p)
        # integral of T_n from -1 to x, evaluated at the nodes
        Vint = np.empty_like(V)
        for n in range(p + 1):
            c = np.zeros(p + 1)
            c[n] = 1.0
            Vint[:, n] = np.polynomial.chebyshev.chebval(
                x, np.polynomial.chebyshev.chebint(c, lbnd=-1.0)
            )
        integ = np.linalg.solve(V.T, Vint.T).T
        integ[0] = 0.0
        bw = (-1.0) ** np.arange(p + 1)
        bw[0] *= 0.5
        bw[-1] *= 0.5
        _REF_CACHE[p] = (x, integ, bw)
    return _REF_CACHE[p]


@functools.lru_cache(maxsize=64)
def _to_chebyshev(p: int) -> np.ndarray:
    """The matrix from values at the Lobatto points to Chebyshev coefficients."""
    V = np.polynomial.chebyshev.chebvander(reference_element(p)[0], p)
    C = np.linalg.inv(V)
    C.flags.writeable = False  # shared through the cache
    return C


def _interp_matrix(x: np.ndarray, bw: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Barycentric interpolation from nodes x to points t (same interval)."""
    d = t[:, None] - x[None, :]
    exact = d == 0.0
    d[exact] = 1.0
    m = bw[None, :] / d
    m /= m.sum(axis=1, keepdims=True)
    rows = np.any(exact, axis=1)
    m[rows] = exact[rows].astype(float)
    return m


@numba.njit(cache=True)
def _evaluate(edges, p, x, bw, values, y, out):
    """Barycentric evaluation of piecewise node values at points y.

    ``values`` is (k, M) for k fields on the M global nodes; ``out`` is (k, n).
    """
    m = edges.size - 1
    k = values.shape[0]
    e = 0
    for j in range(y.size):
        t = y[j]
        # the element of t (points are usually sorted: walk from the last one)
        if t < edges[e] or t > edges[e + 1]:
            lo, hi = 0, m
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if edges[mid] <= t:
                    lo = mid
                else:
                    hi = mid
            e = lo
        a, b = edges[e], edges[e + 1]
        s = (2.0 * t - a - b) / (b - a)
        base = e * p
        hit = -1
        for i in range(p + 1):
            if s == x[i]:
                hit = i
                break
        if hit >= 0:
            for f in range(k):
                out[f, j] = values[f, base + hit]
            continue
        den = 0.0
        for f in range(k):
            out[f, j] = 0.0
        for i in range(p + 1):
            c = bw[i] / (s - x[i])
            den += c
            for f in range(k):
                out[f, j] += c * values[f, base + i]
        for f in range(k):
            out[f, j] /= den


@dataclass(frozen=True)
class Mesh:
    """Element edges on [-1, 1] (walls included) and one polynomial degree.

    Attributes:
        edges: increasing element edges, ``edges[0] = -1``, ``edges[-1] = 1``.
        degree: polynomial degree p of every element (p + 1 Lobatto points).
    """

    edges: np.ndarray
    degree: int
    nodes: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        e = np.asarray(self.edges, dtype=float)
        if e.ndim != 1 or e.size < 2 or e[0] != -1.0 or e[-1] != 1.0:
            msg = f"mesh edges must run from -1 to 1, got {e!r}"
            raise ValueError(msg)
        if np.any(np.diff(e) <= 0):
            msg = "mesh edges must be strictly increasing"
            raise ValueError(msg)
        if not 2 <= int(self.degree) <= 200:
            msg = f"mesh degree={self.degree!r} must be in [2, 200]"
            raise ValueError(msg)
        object.__setattr__(self, "edges", e)
        object.__setattr__(self, "degree", int(self.degree))
        x = reference_element(self.degree)[0]
        a, b = e[:-1, None], e[1:, None]
        pts = 0.5 * (a + b) + 0.5 * (b - a) * x[None, :]
        nodes = np.concatenate([pts[:, :-1].ravel(), [1.0]])
        # the edges exactly, not as a + (b - a) (1 + x) / 2 in round-off
        nodes[:: self.degree] = e
        object.__setattr__(self, "nodes", nodes)

    @property
    def elements(self) -> int:
        return self.edges.size - 1

    @property
    def size(self) -> int:
        """Number of global nodes M = elements * degree + 1."""
        return self.nodes.size

    def element_of(self, y: np.ndarray) -> np.ndarray:
        """Element index of each point (the right one at an inner edge)."""
        i = np.searchsorted(self.edges, y, side="right") - 1
        return np.clip(i, 0, self.elements - 1)

    def evaluate(self, values: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The piecewise interpolant of node values (M,) or (k, M) at points y."""
        v = np.asarray(values, dtype=float)
        v2 = np.ascontiguousarray(v.reshape(-1, self.size))
        y = np.ascontiguousarray(y, dtype=float).ravel()
        out = np.empty((v2.shape[0], y.size))
        x, _, bw = reference_element(self.degree)
        _evaluate(self.edges, self.degree, x, bw, v2, y, out)
        return out.reshape(v.shape[:-1] + (y.size,))

    def interpolation(self, y: np.ndarray) -> sp.csr_matrix:
        """Sparse matrix evaluating the piecewise interpolant of node values at y."""
        y = np.asarray(y, dtype=float)
        p = self.degree
        x, _, bw = reference_element(p)
        el = self.element_of(y)
        rows, cols, vals = [], [], []
        for e in np.unique(el):
            sel = np.flatnonzero(el == e)
            a, b = self.edges[e], self.edges[e + 1]
            t = (2.0 * y[sel] - a - b) / (b - a)
            m = _interp_matrix(x, bw, t)
            rows.append(np.repeat(sel, p + 1))
            cols.append(np.tile(np.arange(e * p, e * p + p + 1), sel.size))
            vals.append(m.ravel())
        return sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(y.size, self.size),
        )

    def weights(self) -> np.ndarray:
        """Clenshaw-Curtis weights of the global nodes: integral over [-1, 1]."""
        p = self.degree
        cc = reference_element(p)[1][-1]
        local = 0.5 * np.diff(self.edges)[:, None] * cc[None, :]
        w = np.zeros(self.size)
        w[:-1].reshape(self.elements, p)[:] = local[:, :-1]
        w[p::p] += local[:, -1]
        return w


@functools.lru_cache(maxsize=64)
def _resampling(p: int, q: int, midpoints: bool) -> np.ndarray:
    """The matrix from values at the Lobatto points of degree p to those of
    degree q (and the midpoints between them), on the reference element."""
    x, _, bw = reference_element(p)
    t = reference_element(q)[0]
    m = _interp_matrix(x, bw, _with_midpoints(t) if midpoints else t)
    m.flags.writeable = False  # shared through the cache
    return m


def _on_elements(mesh: Mesh, values: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(k, elements, points) of k fields' node values (k, M) mapped on each
    element by a reference matrix (points, p + 1)."""
    p, m = mesh.degree, mesh.elements
    idx = (np.arange(m) * p)[:, None] + np.arange(p + 1)[None, :]
    return values[:, idx] @ matrix.T


def _with_midpoints(y: np.ndarray) -> np.ndarray:
    """Sorted points y and the midpoints between them, interleaved."""
    out = np.empty(2 * y.size - 1)
    out[0::2] = y
    out[1::2] = 0.5 * (y[1:] + y[:-1])
    return out
