"""The piecewise polynomial of a collocation result, for interpolation,
roots and integrals (the interface of scipy's piecewise polynomials)."""

from __future__ import annotations

import numpy as np

from .element import reference_element

__all__ = ["PiecewiseChebyshev"]


class PiecewiseChebyshev:
    """A piecewise polynomial given by its values at each element's Lobatto
    points, with the interface of scipy's piecewise polynomials that granpde
    uses (call, ``derivative``, ``antiderivative``, ``integrate``, ``roots``).

    Args:
        edges: element edges.
        pieces: one :class:`numpy.polynomial.Chebyshev` per element, on the
            element's interval.
    """

    def __init__(self, edges: np.ndarray, pieces: list):
        self.edges = np.asarray(edges, dtype=float)
        self.pieces = pieces

    @classmethod
    def from_nodes(cls, edges: np.ndarray, degree: int, values: np.ndarray):
        """From the values at the global nodes of ``Mesh(edges, degree)``."""
        p = degree
        x = reference_element(p)[0]
        V = np.polynomial.chebyshev.chebvander(x, p)
        values = np.asarray(values, dtype=float)
        m = len(edges) - 1
        if values.size != m * p + 1:
            msg = (
                f"{values.size} values do not fit {m} elements of degree {p} "
                f"({m * p + 1} nodes)"
            )
            raise ValueError(msg)
        coef = np.linalg.solve(
            V, np.lib.stride_tricks.sliding_window_view(values, p + 1)[::p].T
        )
        pieces = [
            np.polynomial.Chebyshev(coef[:, e], domain=[edges[e], edges[e + 1]])
            for e in range(m)
        ]
        return cls(edges, pieces)

    def __call__(self, y) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        flat = y.ravel()
        el = np.clip(
            np.searchsorted(self.edges, flat, side="right") - 1, 0, len(self.pieces) - 1
        )
        out = np.empty_like(flat)
        for e in np.unique(el):
            sel = el == e
            out[sel] = self.pieces[e](flat[sel])
        return out.reshape(y.shape)

    def derivative(self) -> PiecewiseChebyshev:
        return PiecewiseChebyshev(self.edges, [c.deriv() for c in self.pieces])

    def antiderivative(self) -> PiecewiseChebyshev:
        """The integral from the first edge (continuous across the edges)."""
        out, start = [], 0.0
        for e, c in enumerate(self.pieces):
            a, b = self.edges[e], self.edges[e + 1]
            ci = c.integ(lbnd=a, k=start)
            out.append(ci)
            start = float(ci(b))
        return PiecewiseChebyshev(self.edges, out)

    def integrate(self, a: float, b: float) -> float:
        anti = self.antiderivative()
        return float(anti(np.array([b]))[0] - anti(np.array([a]))[0])

    def roots(self, extrapolate: bool = False) -> np.ndarray:
        """Real roots inside the edges (``extrapolate`` is accepted and ignored)."""
        out = []
        for e, c in enumerate(self.pieces):
            a, b = self.edges[e], self.edges[e + 1]
            if np.all(c.coef == 0):
                continue
            r = c.roots()
            r = r[np.abs(r.imag) <= 1e-12 * (b - a)].real
            out.append(r[(r >= a) & (r <= b)])
        return np.sort(np.concatenate(out)) if out else np.array([])
