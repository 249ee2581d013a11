"""Spectral-element collocation of the steady flow: the default steady method.

The balances are integrated once from the top plate (``docs/steady.md``)::

    tau(U', phi) = c1 + G sin(alpha) R(y),     Tyy(U', phi) = c2 - G cos(alpha) R(y),
    R(y) = integral of phi from y to 1,         R(-1) = 2 N,  R(1) = 0,
    U(y) = integral of U' from -1 to y,         U(1) = 0,

with two unknown constants c1 and c2, the shear and normal stress at the top
plate. U' = w and phi are *algebraic* unknowns: at each point they solve the
two stress equations for the local R. Only R and U are integrated, so the
discretisation differentiates nothing: on each element of a mesh of [-1, 1]
the unknowns live at the p + 1 Chebyshev-Lobatto points and
``R(x_j) - R(x_0)`` is minus the exact integral of the degree-p interpolant
of phi (the element's spectral integration matrix). Summed over the elements,
``R(-1) - R(1)`` is the Clenshaw-Curtis quadrature of phi's interpolant, so
mean(phi) = N holds exactly for the piecewise polynomial that is returned.
R is counted from the top because the top is where phi can be exponentially
small (G = 10 or 20): there R and the normal stress are small numbers and
keep their relative precision.

API for code built on this discretisation (e.g. continuation)::

    mesh = Mesh(edges, degree)                  # one fixed mesh
    problem = make_problem(params, mesh)        # residual and Jacobian on it
    problem.size                                # unknowns: 3 M + 2 (M nodes)
    F = problem.residual(z, params)             # ndarray (size,)
    J = problem.jacobian(z, params)             # scipy.sparse CSR (size, size)
    U, phi = problem.profiles(z, y)             # on points y in [-1, 1]
    sol = solve_z(params, settings)             # Solution: sol.problem, sol.z
    est = problem.error_estimate(z, params)     # vs. a degree + 4 re-solve

``z = [R_0..R_{M-1}, w_0..w_{M-1}, phi_0..phi_{M-1}, c1, c2]`` at the M global
nodes ``mesh.nodes`` (element edges shared). Rows of the residual: the
tau equation ``tau - c1 - gx R`` at each node (M), the Tyy equation
``Tyy - c2 + gy R`` at each node (M), ``R_0 - 2N`` (1), the element integrals
``R_j - R_start + integral of phi`` (M - 1), ``R_{M-1}`` (1) and the
Clenshaw-Curtis integral of w, i.e. U(1) (1). The residual's parameters are
an argument so that a continuation can vary them on a fixed mesh.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.sparse as sp

from ..core import model
from ..core.params import Params
from ..settings.specs import SteadySettings
from .homotopy import EASY, easy_params, interpolate_params

__all__ = [
    "Mesh",
    "Problem",
    "make_problem",
    "make_mesh",
    "solve_z",
    "CollocationError",
    "PiecewiseChebyshev",
    "newton",
    "COLD_MESH",
]


# ----------------------------------------------------------------------------------
# one reference element: Chebyshev-Lobatto points, integration, interpolation
# ----------------------------------------------------------------------------------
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
def _differentiation(p: int) -> np.ndarray:
    """Differentiation matrix of degree p on the Lobatto points of [-1, 1]."""
    x, _, bw = reference_element(p)
    d = x[:, None] - x[None, :]
    np.fill_diagonal(d, 1.0)
    D = (bw[None, :] / bw[:, None]) / d
    np.fill_diagonal(D, 0.0)
    np.fill_diagonal(D, -D.sum(axis=1))
    D.flags.writeable = False  # shared through the cache
    return D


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


class CollocationError(RuntimeError):
    """The Newton iteration on one mesh did not converge (internal).

    Attributes:
        status: 2 singular Jacobian, 4 non-finite iterate, 3 no convergence.
    """

    def __init__(self, msg: str, status: int):
        super().__init__(msg)
        self.status = status


# ----------------------------------------------------------------------------------
# the discrete problem on one mesh
# ----------------------------------------------------------------------------------
def _coef(p: Params) -> tuple[float, ...]:
    return (p.B31, p.B32, p.k, p.Bp, p.Br, p.c_normal, p.S, p.phi_c, p.g_x, p.g_y)


class Problem:
    """The collocation equations of the steady flow on one fixed :class:`Mesh`.

    Args:
        params: the parameters (the default of :meth:`residual`'s ``params``).
        mesh: the mesh.
    """

    def __init__(self, params: Params, mesh: Mesh):
        self.params = params
        self.mesh = mesh
        M, p = mesh.size, mesh.degree
        self.M = M
        self.size = 3 * M + 2
        integ = reference_element(p)[1]
        h = np.diff(mesh.edges)
        #: per element, (h/2) * the integration matrix's rows 1..p: p x (p + 1)
        self._H = 0.5 * h[:, None, None] * integ[None, 1:, :]
        self._KD = None
        self.weights = mesh.weights()

    @property
    def _K(self) -> np.ndarray:
        return self._dense()[0]

    @property
    def _D(self) -> np.ndarray:
        return self._dense()[1]

    def _dense(self):
        """Dense integral and difference operators of the residual rows
        j = 1..M-1: Q_j - Q_{start of its element} - integral of phi from there."""
        if self._KD is None:
            M, p = self.M, self.mesh.degree
            K = np.zeros((M - 1, M))
            D = np.zeros((M - 1, M))
            for e in range(self.mesh.elements):
                r = slice(e * p, e * p + p)
                K[r, e * p : e * p + p + 1] = self._H[e]
                D[r, e * p + 1 : e * p + p + 1] = np.eye(p)
                D[r, e * p] = -1.0
            self._KD = (K, D)
        return self._KD

    # -- pieces -----------------------------------------------------------------
    def split(self, z: np.ndarray):
        """(R, w, phi, c1, c2) views of z."""
        M = self.M
        return z[:M], z[M : 2 * M], z[2 * M : 3 * M], z[3 * M], z[3 * M + 1]

    def _local(self, z, params):
        B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = _coef(params)
        R, w, phi, c1, c2 = self.split(z)
        t = model.tau_derivs(w, phi, B31, B32, k)
        T = model.Tyy_derivs(w, phi, Bp, Br, c, S, phi_c)
        return R, w, phi, c1, c2, t, T, gx, gy

    def residual(self, z: np.ndarray, params: Params | None = None) -> np.ndarray:
        """The collocation residual (rows as in the module docstring)."""
        params = self.params if params is None else params
        out = np.empty(self.size)
        _residual_kernel(
            np.ascontiguousarray(z, dtype=float),
            self.M,
            np.array(_coef(params)),
            params.N,
            self._H,
            self.weights,
            self.mesh.degree,
            out,
        )
        return out

    def jacobian(self, z: np.ndarray, params: Params | None = None) -> sp.csr_matrix:
        """The exact Jacobian d(residual)/dz as a sparse matrix."""
        params = self.params if params is None else params
        R, w, phi, c1, c2, t, T, gx, gy = self._local(z, params)
        M = self.M
        eye = sp.identity(M, format="csr")
        one = np.ones((M, 1))
        row_q0 = sp.csr_matrix(([1.0], ([0], [0])), shape=(1, M))
        row_qm = sp.csr_matrix(([1.0], ([0], [M - 1])), shape=(1, M))
        blocks = [
            [-gx * eye, sp.diags(t[1]), sp.diags(t[2]), -one, None],
            [gy * eye, sp.diags(T[1]), sp.diags(T[2]), None, -one],
            [row_q0, None, None, None, None],
            [sp.csr_matrix(self._D), None, sp.csr_matrix(self._K), None, None],
            [row_qm, None, None, None, None],
            [None, sp.csr_matrix(self.weights[None, :]), None, None, None],
        ]
        return sp.bmat(blocks, format="csr")

    def newton_step(
        self, z: np.ndarray, params: Params | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """One step of :func:`newton` without line search.

        Args:
            z: the iterate; its w and phi are only first guesses.
            params: the parameters (default: the problem's).

        Returns:
            (z0, dz): z with w and phi the local solution for its (R, c1, c2),
            and the Newton correction there, the solution of
            ``jacobian(z0) dz = -residual(z0)`` (by the compiled forward march).

        Raises:
            CollocationError: no local solution at z (status 4).
        """
        params = self.params if params is None else params
        coef = np.array(_coef(params))
        z0 = np.array(z, dtype=float)
        M = self.M
        R, w, phi = z0[:M], z0[M : 2 * M], z0[2 * M : 3 * M]
        c1, c2 = z0[3 * M], z0[3 * M + 1]
        with np.errstate(all="ignore"):
            if not _local_solve_checked(R, c1, c2, coef, w, phi):
                raise CollocationError("no local solution at z", 4)
            dz = np.empty_like(z0)
            _reduced_step_checked(
                R,
                w,
                phi,
                c1,
                c2,
                coef,
                params.N,
                self._H,
                self.weights,
                self.mesh.degree,
                dz,
            )
        return z0, dz

    def solve(
        self, z: np.ndarray, params: Params | None = None, **options
    ) -> np.ndarray:
        """The converged z from the first guess z (:func:`newton`)."""
        return newton(self, z, params, **options)

    # -- results ----------------------------------------------------------------
    def velocity(self, z: np.ndarray) -> np.ndarray:
        """U at the nodes: the element integrals of w's interpolant."""
        out = np.empty(self.M)
        _velocity_kernel(np.ascontiguousarray(self.split(z)[1]), self._H, out)
        return out

    def _element_values(self, v: np.ndarray) -> np.ndarray:
        """(m, p + 1) view-like copy of node values by element."""
        p, m = self.mesh.degree, self.mesh.elements
        return v[(np.arange(m) * p)[:, None] + np.arange(p + 1)[None, :]]

    def slopes(self, z: np.ndarray, params: Params | None = None):
        """(U'', phi') at the nodes from the differentiated balances."""
        params = self.params if params is None else params
        R, w, phi, c1, c2 = self.split(z)
        out = np.empty((2, self.M))
        _slopes(
            np.ascontiguousarray(w),
            np.ascontiguousarray(phi),
            np.array(_coef(params)),
            out,
        )
        return out[0], out[1]

    def profiles(self, z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(U, phi) of the piecewise polynomial solution at the points y."""
        v = self.mesh.evaluate(np.vstack([self.velocity(z), self.split(z)[2]]), y)
        return v[0], v[1]

    def interpolant(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Node values of U, w = U', phi and phi' (the balances' slope)."""
        R, w, phi, c1, c2 = self.split(z)
        return {
            "U": self.velocity(z),
            "dU_dy": w.copy(),
            "phi": phi.copy(),
            "dphi_dy": self.slopes(z)[1],
        }

    def transfer(self, z: np.ndarray, other: Problem) -> np.ndarray:
        """z evaluated on another problem's mesh (a first guess there)."""
        M = self.M
        values = z[: 3 * M].reshape(3, M)
        if np.array_equal(self.mesh.edges, other.mesh.edges):
            # the same elements: one reference matrix for all of them
            v = _on_elements(
                self.mesh,
                values,
                _resampling(self.mesh.degree, other.mesh.degree, False),
            )
            v = np.concatenate([v[:, :, :-1].reshape(3, -1), v[:, -1:, -1]], axis=1)
        else:
            v = self.mesh.evaluate(values, other.mesh.nodes)
        return np.concatenate([v.ravel(), z[3 * M :]])

    def error_estimate(self, z: np.ndarray, params: Params | None = None) -> float:
        """max(|U - U*| / max|U*|, |phi - phi*|) estimated against a solve of
        degree + 4 on the same edges (started from z)."""
        params = self.params if params is None else params
        fine = make_problem(params, Mesh(self.mesh.edges, self.mesh.degree + 4))
        zf = newton(fine, self.transfer(z, fine), params)
        return difference(self, z, fine, zf)


def make_problem(params: Params, mesh: Mesh) -> Problem:
    """The collocation problem of ``params`` on ``mesh``."""
    return Problem(params, mesh)


# ----------------------------------------------------------------------------------
# Newton on one mesh
# ----------------------------------------------------------------------------------
#: Newton stops when the scaled correction is below this (then one more step
#: has been taken, so the iterate is at round-off for a quadratic iteration)
_NEWTON_TOL = 1e-11
_NEWTON_ITERATIONS = 40
#: a correction below this is in Newton's quadratic phase: full steps
_QUADRATIC = 1e-6
#: full steps in the quadratic phase after which a correction still above
#: the tolerance is taken as round-off (converged: the estimate judges)
_STALL_STEPS = 4
#: a correction below this that no damped step can reduce the residual of is
#: round-off too (w near the velocity peak with k = 1000: 2.5e-6 of max|w|)
_STALL_NORM = 1e-4
_MIN_DAMPING = 1.0 / 256


def newton(
    problem: Problem,
    z: np.ndarray,
    params: Params | None = None,
    *,
    tol: float = _NEWTON_TOL,
    max_iterations: int = _NEWTON_ITERATIONS,
    stats: dict | None = None,
) -> np.ndarray:
    """Globalised Newton iteration on one mesh; returns the converged z.

    The algebraic unknowns w, phi are always the exact local solution for the
    current (R, c1, c2) (:func:`_local_solve`), so the iteration is Newton's
    method on the reduced equations in (R, c1, c2), whose Jacobian the
    compiled :func:`_reduced_step` solves by a forward march. A step
    ``lambda dz`` is accepted when the local solve succeeds there and the max
    residual (element integrals and U(1)) falls below ``(1 - lambda / 4)``
    times its value (Armijo); otherwise lambda is halved. In the quadratic
    phase (correction below 1e-6) the full step is taken; a correction that
    stays above ``tol`` for more than four full steps there is round-off
    amplified by the conditioning, and the iterate is returned (counted in
    ``stats["stalled"]``: the error estimate judges it). The loop is
    compiled (:func:`_newton_kernel`).

    Raises:
        CollocationError: no convergence (status 3) or a local solve without
            solution along the way (status 4).
    """
    params = problem.params if params is None else params
    coef = np.array(_coef(params))
    z = np.array(z, dtype=float)
    z[0] = 2.0 * params.N  # R(-1) = 2N is kept exactly
    try:
        with np.errstate(all="ignore"):
            status, its, norm = _newton_kernel(
                z,
                problem.M,
                coef,
                params.N,
                problem._H,
                problem.weights,
                problem.mesh.degree,
                tol,
                max_iterations,
                _MIN_DAMPING,
            )
    except ArithmeticError as err:
        # compiled kernels raise Python's errors on a division by zero (a
        # singular 2x2 local or bordered system, a zero pivot of an element
        # block): a failed solve like the others, with its reason
        msg = f"singular Newton system ({type(err).__name__}: {err})"
        raise CollocationError(msg, 2) from err
    if stats is not None:
        stats["newton"] = stats.get("newton", 0) + its
        if status == 5:
            stats["stalled"] = stats.get("stalled", 0) + 1
    if status in (0, 5):
        return z
    msg = {
        1: "no local solution at the first guess",
        2: "non-finite Newton correction",
        3: f"Newton damping fell below {_MIN_DAMPING} (correction {norm:.1e})",
        4: f"Newton did not converge in {max_iterations} iterations",
    }[status]
    raise CollocationError(msg, 3 if status in (3, 4) else 4)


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
def _step_norm_kernel(dz, z, M):
    """Max of |dR|, |dphi| and |dw| / max|w|: the error measure's scale."""
    out = 0.0
    ws = 0.0
    dw = 0.0
    for i in range(M):
        out = max(out, abs(dz[i]), abs(dz[2 * M + i]))
        ws = max(ws, abs(z[M + i]))
        dw = max(dw, abs(dz[M + i]))
    return max(out, dw / ws if ws > 0 else dw)


#: below this relative change lam dR / R, a Newton step of R is taken
#: multiplicatively (see :func:`_trial_step`)
_CURVED = -0.5


@numba.njit(cache=True)
def _trial_step(z, dz, lam, M, trial):
    """trial = z + lam dz, except where a step would shrink R by more than
    half: there R is scaled, R * 0.5 exp(2 (x + 1/2)) with x = lam dR / R
    (the same value and slope at x = -1/2, positive for every x).

    In an exponentially dilute top layer (weak compaction pressure, strong
    gravity: phi ~ 1e-15 at Bp = -0.2, G = 10) R, c1 and c2 there are tiny and
    scale together; Newton's linear step overshoots them (R < 0: no local
    solution) and the line search took damping below 1/256. The scaled step
    is tangent to Newton's, so the quadratic phase is unchanged (x is near 0
    there and the branch not taken). Where the node below the top is scaled,
    c1 and c2 keep their ratio to its R, updated linearly in that ratio.
    """
    for i in range(z.size):
        trial[i] = z[i] + lam * dz[i]
    for i in range(1, M - 1):
        r = z[i]
        if r > 0.0:
            x = lam * dz[i] / r
            if x < _CURVED:
                trial[i] = r * 0.5 * math.exp(2.0 * (x - _CURVED))
    ref = z[M - 2]
    if M > 2 and ref > 0.0 and lam * dz[M - 2] < _CURVED * ref:
        f = trial[M - 2] / ref
        for j in (3 * M, 3 * M + 1):
            q = z[j] / ref
            dq = (dz[j] - q * dz[M - 2]) / ref
            trial[j] = (q + lam * dq) * ref * f


@numba.njit(cache=True)
def _newton_kernel(z, M, coef, N, H, W, p, tol, max_iterations, min_damping):
    """The loop of :func:`newton`; z is updated in place.

    Returns (status, iterations, last correction): status 0 converged, 1 no
    local solution at the first guess, 2 a non-finite correction, 3 damping
    below ``min_damping``, 4 the iteration limit, 5 converged to round-off
    (the correction stalled above ``tol`` in the quadratic phase, or below
    ``_STALL_NORM`` where no damped step reduces the residual).
    """
    R, w, phi = z[:M], z[M : 2 * M], z[2 * M : 3 * M]
    if not _local_solve(R, z[3 * M], z[3 * M + 1], coef, w, phi):
        return 1, 0, math.inf
    dz = np.empty_like(z)
    res = _reduced_step(R, w, phi, z[3 * M], z[3 * M + 1], coef, N, H, W, p, dz)
    norm = _step_norm_kernel(dz, z, M)
    lam = 1.0
    trial = np.empty_like(z)
    dtrial = np.empty_like(z)
    quadratic = 0  # steps taken with the correction below _QUADRATIC
    for it in range(max_iterations):
        if not math.isfinite(norm):
            return 2, it, norm
        if norm < tol:
            for i in range(z.size):
                z[i] += dz[i]
            _local_solve(R, z[3 * M], z[3 * M + 1], coef, w, phi)
            return 0, it + 1, norm
        if norm < _QUADRATIC:
            quadratic += 1
            if quadratic > _STALL_STEPS:
                # a quadratic iteration goes from _QUADRATIC to below tol in
                # two steps: a correction that stays above it is round-off
                # amplified by the conditioning (a dilute layer, or the
                # velocity peak with strong shear thinning: dw/dR changes
                # sign there); the error estimate judges the iterate
                return 5, it, norm
        lam = min(1.0, 2.0 * lam)
        while True:
            _trial_step(z, dz, lam, M, trial)
            tR, tw, tphi = trial[:M], trial[M : 2 * M], trial[2 * M : 3 * M]
            if _local_solve(tR, trial[3 * M], trial[3 * M + 1], coef, tw, tphi):
                rt = _reduced_step(
                    tR,
                    tw,
                    tphi,
                    trial[3 * M],
                    trial[3 * M + 1],
                    coef,
                    N,
                    H,
                    W,
                    p,
                    dtrial,
                )
                if math.isfinite(rt):
                    if rt <= (1.0 - 0.25 * lam) * res:
                        break
                    if lam == 1.0 and norm < _QUADRATIC:
                        break  # the quadratic phase: the residual is at round-off
            lam *= 0.5
            if lam < min_damping:
                # deep in the quadratic basin, a residual that no step
                # reduces is round-off (as the stall above)
                return (5 if norm < _STALL_NORM else 3), it + 1, norm
        # element by element: a slice assignment from an array compiles numba's
        # shape-mismatch message (str, repr, f-strings), 3-4 s of a cold start
        for i in range(z.size):
            z[i] = trial[i]
            dz[i] = dtrial[i]
        res = rt
        norm = _step_norm_kernel(dz, z, M)
    return 4, max_iterations, norm


def difference(a: Problem, za: np.ndarray, b: Problem, zb: np.ndarray) -> float:
    """max(|U_a - U_b| / max|U_b|, |phi_a - phi_b|) at the nodes of b and
    at the midpoints between them."""
    y = _with_midpoints(b.mesh.nodes)
    Ua, pa = a.profiles(za, y)
    Ub, pb = b.profiles(zb, y)
    umax = float(np.max(np.abs(Ub)))
    dU = float(np.max(np.abs(Ua - Ub))) / umax if umax > 0 else 0.0
    return max(dU, float(np.max(np.abs(pa - pb))))


def first_guess(problem: Problem, params: Params, shape: str = "uniform") -> np.ndarray:
    """A cold first guess: R, c1 = tau at the top for a peak at y_p and
    c2 = the top's normal stress of a dilute layer; w and phi follow from the
    local solve in :func:`newton`.

    ``shape="uniform"``: R = N (1 - y) (uniform phi), y_p = 0.
    ``shape="sedimented"``: R = 2 N ((1 - y) / 2)^2 (phi falling linearly
    from 2 N at the bottom to 0 at the top), y_p = 1/2: the shape under
    strong gravity (G = 5 to 10), where the uniform guess is outside
    Newton's region of convergence.

    ``c2 = Bp N / 20`` puts a dilute layer (phi ~ N / 20) at the top and the
    packed one at the bottom: the shape of every sedimenting profile, and a
    normal stress with a local solution at every node even without
    normal-stress differences (Tyy < 0 for w = 0).
    """
    p = params
    y = problem.mesh.nodes
    if shape == "uniform":
        R = p.N * (1.0 - y)
        c1 = -p.g_x * p.N
    elif shape == "sedimented":
        R = 2.0 * p.N * (0.5 * (1.0 - y)) ** 2
        c1 = -p.g_x * 2.0 * p.N * 0.25**2
    else:
        msg = f"first guess shape={shape!r} must be 'uniform' or 'sedimented'"
        raise ValueError(msg)
    c2 = float(model.Tyy(0.0, p.N, p.Bp, p.Br, p.c_normal, p.S, p.phi_c)) + p.g_y * p.N
    c2 = min(c2, p.Bp * p.N / 20)
    return np.concatenate([R, np.zeros_like(y), np.full_like(y, p.N), [c1, c2]])


# ----------------------------------------------------------------------------------
# compiled kernels: the local (algebraic) solve and the reduced Newton system
# ----------------------------------------------------------------------------------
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
    B31, B32, k = coef[0], coef[1], coef[2]
    gx, gy = coef[8], coef[9]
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
    B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = coef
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


@numba.njit(cache=True)
def _bracketed_solve(tt, TT, coef, w, phi, i):
    """The local solve at node i by a bracketed Newton iteration in phi.

    Along tau = const, Tyy is strictly decreasing in phi (its derivative is
    det / tau_w < 0, ``docs/steady.md``), so phi is found by a bracketed
    Newton iteration with bisection, w by :func:`_shear_rate` for each trial
    phi. Returns False if there is no solution with 0 < phi < 1e6.
    """
    B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = coef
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
    B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = coef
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
    x = np.zeros((3, M))
    res = 0.0
    B = np.empty((p, p))
    rhs = np.empty((p, 3))
    for e in range(m):
        s = e * p
        for a in range(p):
            r = R[s + a + 1] - R[s]
            for b in range(p + 1):
                r += H[e, a, b] * phi[s + b]
            res = max(res, abs(r))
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
    res = max(res, abs(rb))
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
    return max(res, abs(ru))


_reduced_step_checked = checked_kernel(_reduced_step)


@numba.njit(cache=True)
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
    B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = coef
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


@numba.njit(cache=True)
def _slopes(w, phi, coef, out):
    """(U'', phi') from A [U'', phi'] = [-phi gx, phi gy] at each node."""
    B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = coef
    for i in range(w.size):
        t = model.tau_derivs(w[i], phi[i], B31, B32, k)
        T = model.Tyy_derivs(w[i], phi[i], Bp, Br, c, S, phi_c)
        det = t[1] * T[2] - t[2] * T[1]
        rx, ry = -phi[i] * gx, phi[i] * gy
        out[0, i] = (T[2] * rx - t[2] * ry) / det
        out[1, i] = (t[1] * ry - T[1] * rx) / det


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


# ----------------------------------------------------------------------------------
# meshes fitted to the solution, error estimate and the adaptive solve
# ----------------------------------------------------------------------------------
#: degree of the first (cold) solve and of the adapted meshes
#: (elements, degree) of the uniform mesh of a cold start
COLD_MESH = (8, 12)
_DEGREE = 12
#: Newton iterations of a cold start before continuation takes over
_COLD_ITERATIONS = 20
_DEGREE_STEP = 4
#: highest degree of the adaptive solve; beyond it elements are split
_MAX_DEGREE = 24
#: element sizes: at most this anywhere, graded by this ratio away from a feature
_H_MAX = 0.5
_GRADING = 3.0
#: the estimate never claims less than this (round-off of the local solves)
_ESTIMATE_FLOOR = 2e-14


def _features(
    problem: Problem, z: np.ndarray, params: Params
) -> list[tuple[float, float]]:
    """(position, width) of the places an element edge should go.

    The corner of phi (where its curvature peaks: the packed plateau meets the
    falling part, width about 4 / S) and, with shear thinning, the peak of U
    where U' = 0 and Pi(|U'|) is not smooth (width 1 / (k |U''|)).
    """
    mesh = problem.mesh
    p = mesh.degree
    x, _, bw = reference_element(p)
    d2U, dphi = problem.slopes(z, params)
    # phi'' at the nodes: spectral derivative of phi' element by element
    Dref = _differentiation(p)
    h = np.diff(mesh.edges)
    curv = (2.0 / h)[:, None] * (problem._element_values(dphi) @ Dref.T)
    slope = problem._element_values(dphi)
    out = []
    e, j = np.unravel_index(int(np.argmax(np.abs(curv))), curv.shape)
    yc, cc, sc = _peak(mesh, curv, slope, e * p + j)
    if abs(cc) > 1.0 and -1.0 < yc < 1.0:
        width = min(max(abs(sc) / abs(cc), 0.25 / params.S), 0.25)
        out.append((yc, width))
    w = problem.split(z)[1]
    if params.k > 0 and params.B32 > 0 and params.g_x > 0:
        s = np.flatnonzero(np.sign(w[1:]) != np.sign(w[:-1]))
        if s.size:
            j = int(s[0])
            yn = mesh.nodes
            ww = np.ascontiguousarray(w).reshape(1, -1)
            m = _root(mesh.edges, p, x, bw, ww, yn[j], yn[j + 1])
            curvU = abs(float(mesh.evaluate(d2U, np.array([m]))[0]))
            width = min(0.25, 1.0 / (params.k * max(curvU, 1e-300)))
            out.append((float(m), max(width, 1e-6)))
    return out


#: points per node interval at which :func:`_peak` samples the curvature
_PEAK_SAMPLES = 16


def _peak(
    mesh: Mesh, curv: np.ndarray, slope: np.ndarray, g: int
) -> tuple[float, float, float]:
    """(position, curvature, slope) of the largest |curvature| between the
    neighbours of global node g, from the elements' polynomials of curv and
    slope (both (elements, p + 1)).

    On the coarse mesh of a cold start the largest nodal value is up to half
    a node spacing from the true peak, often more than half the feature's
    width: the mesh fitted to it would be re-fitted once more.
    """
    x, _, bw = reference_element(mesh.degree)
    out = np.empty(3)
    _peak_kernel(
        mesh.edges,
        mesh.nodes,
        mesh.degree,
        x,
        bw,
        np.ascontiguousarray(curv),
        np.ascontiguousarray(slope),
        g,
        _PEAK_SAMPLES,
        out,
    )
    return float(out[0]), float(out[1]), float(out[2])


@numba.njit(cache=True)
def _peak_kernel(edges, nodes, p, x, bw, curv, slope, g, samples, out):
    """The search of :func:`_peak`: ``samples`` points per node interval on
    each element between nodes g - 1 and g + 1; out = (y, curv, slope)."""
    M = nodes.size
    e0, j0 = divmod(min(g, M - 2), p)
    if g == M - 1:
        e0, j0 = edges.size - 2, p
    out[0], out[1], out[2] = nodes[g], curv[e0, j0], slope[e0, j0]
    a, b = nodes[max(g - 1, 0)], nodes[min(g + 1, M - 1)]
    for e in range(edges.size - 1):
        if not (edges[e] < b and edges[e + 1] > a):
            continue
        lo, hi = max(a, edges[e]), min(b, edges[e + 1])
        for q in range(samples + 1):
            t = lo + (hi - lo) * q / samples
            s = (2.0 * t - edges[e] - edges[e + 1]) / (edges[e + 1] - edges[e])
            cv, sl, den, hit = 0.0, 0.0, 0.0, -1
            for i in range(p + 1):
                if s == x[i]:
                    hit = i
                    break
                c = bw[i] / (s - x[i])
                den += c
                cv += c * curv[e, i]
                sl += c * slope[e, i]
            if hit >= 0:
                cv, sl = curv[e, hit], slope[e, hit]
            else:
                cv, sl = cv / den, sl / den
            if abs(cv) > abs(out[1]):
                out[0], out[1], out[2] = t, cv, sl


def make_mesh(features: list[tuple[float, float]], degree: int) -> Mesh:
    """Edges at each feature, graded geometrically away from it; walls as edges."""
    edges = {-1.0, 1.0}
    for yc, width in features:
        edges.add(yc)
        d = width
        while d < 2.0:
            edges.update((max(-1.0, yc - d), min(1.0, yc + d)))
            d *= _GRADING
    e = sorted(edges)
    # drop edges closer than a quarter width to a wall (a sliver element)
    tiny = 0.25 * min(w for _, w in features) if features else 0.0
    keep = [e[0]]
    for v in e[1:-1]:
        if v - keep[-1] > tiny:
            keep.append(v)
    if len(keep) > 1 and 1.0 - keep[-1] < 1e-12:
        keep.pop()
    keep.append(1.0)
    # cap the element size
    out = [-1.0]
    for a, b in zip(keep[:-1], keep[1:], strict=True):
        n = math.ceil((b - a) / _H_MAX - 1e-12)
        out.extend(a + (b - a) * i / n for i in range(1, n + 1))
    out[-1] = 1.0
    return Mesh(np.array(out), degree)


#: the largest drop of ln(phi) across one element where phi is small (below)
_LOG_DROP = 6.0
#: phi below this (relative to its maximum) counts as the dilute layer
_DILUTE = 1e-4


def _split_dilute(mesh: Mesh, problem: Problem, z: np.ndarray) -> Mesh:
    """mesh with the elements of an exponentially dilute layer split so that
    ln(phi) falls by at most _LOG_DROP across each.

    With weak compaction pressure and strong gravity (Bp = -0.1, G = 10,
    N = 0.5: phi ~ 1e-18 at the top, falling e-fold in 0.01) R there is the
    difference of the element's left edge value and phi's integral: over an
    element where R falls by e^40, all its digits cancel, the top's tiny
    stresses c1, c2 (which set U' there, O(1)) were noise, and Newton stalled.
    Elements over which R falls by at most e^6 lose at most 3 digits.
    """
    phi = problem.split(z)[2]
    top = float(np.max(phi))
    if not top > 0 or float(np.min(phi)) > _DILUTE * top:
        return mesh
    edges = [float(mesh.edges[0])]
    for a, b in zip(mesh.edges[:-1], mesh.edges[1:], strict=True):
        y = np.linspace(a, b, 33)
        v = problem.mesh.evaluate(phi[None, :], y)[0]
        v = np.maximum(v, 1e-300 * top)
        lo = float(np.min(v))
        if lo < _DILUTE * top:
            drop = float(np.max(np.log(v)) - np.log(lo))
            n = min(math.ceil(drop / _LOG_DROP - 1e-12), 64)
            edges.extend(a + (b - a) * i / n for i in range(1, n))
        edges.append(float(b))
    if len(edges) == mesh.edges.size:
        return mesh
    return Mesh(np.array(edges), mesh.degree)


def _tails(problem: Problem, z: np.ndarray) -> np.ndarray:
    """Per element, the size of the last two Chebyshev coefficients of phi and
    of h w / max|U| (w's share of U's error): how well the element resolves
    its own part of the solution."""
    p = problem.mesh.degree
    C = _to_chebyshev(p)
    R, w, phi, c1, c2 = problem.split(z)
    umax = float(np.max(np.abs(problem.velocity(z))))
    h = np.diff(problem.mesh.edges)
    cphi = C @ problem._element_values(phi).T
    cw = C @ problem._element_values(w).T
    tail = np.max(np.abs(cphi[-2:]), axis=0)
    if umax > 0:
        tail = np.maximum(tail, h * np.max(np.abs(cw[-2:]), axis=0) / umax)
    return tail


def _needed_degree(problem: Problem, z: np.ndarray, tol: float) -> np.ndarray:
    """Per element, the degree at which the Chebyshev coefficients of phi and
    h w / max|U| (as in :func:`_tails`) fall below tol / 10, extrapolated
    geometrically from their envelope between degree p / 2 and p - 1 (the
    last one is excluded: at odd/even alternation it can be near zero).
    """
    p = problem.mesh.degree
    C = _to_chebyshev(p)
    R, w, phi, c1, c2 = problem.split(z)
    umax = float(np.max(np.abs(problem.velocity(z))))
    h = np.diff(problem.mesh.edges)
    coef = np.abs(C @ problem._element_values(phi).T)
    if umax > 0:
        coef = np.maximum(coef, h * np.abs(C @ problem._element_values(w).T) / umax)
    # envelope: the largest coefficient from degree n on
    env = np.maximum.accumulate(coef[::-1], axis=0)[::-1]
    lo, hi = p // 2, p - 1
    target = 0.1 * tol
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.log(env[hi] / env[lo]) / (hi - lo)
        need = hi + np.log(target / env[hi]) / rate
    need = np.where(env[hi] <= target, p, need)
    # no decay (rate >= 0) or no information: as slow as it gets
    need = np.where((env[hi] > target) & ~(rate < 0), np.inf, need)
    return need


def element_differences(
    a: Problem, za: np.ndarray, b: Problem, zb: np.ndarray
) -> np.ndarray:
    """Per element of a (a and b share edges): max(|dU| / max|U_b|, |dphi|) at
    b's nodes and the midpoints between them."""
    # every element maps the same reference points: b's Lobatto points and
    # the midpoints between them, (2 q + 1) per element, edges included
    pa, pb = a.mesh.degree, b.mesh.degree
    va = _on_elements(
        a.mesh,
        np.vstack([a.velocity(za), a.split(za)[2]]),
        _resampling(pa, pb, True),
    )
    vb = _on_elements(
        b.mesh,
        np.vstack([b.velocity(zb), b.split(zb)[2]]),
        _resampling(pb, pb, True),
    )
    umax = float(np.max(np.abs(vb[0])))
    dU = np.max(np.abs(va[0] - vb[0]), axis=1)
    dphi = np.max(np.abs(va[1] - vb[1]), axis=1)
    return np.maximum(dU / umax, dphi) if umax > 0 else dphi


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


def _at_peak(problem: Problem, z: np.ndarray, params: Params, edges: np.ndarray):
    """Edges with the one nearest the velocity peak moved onto it (where
    Pi(|U'|) is not smooth), if that keeps every element at least half as
    long as before."""
    feats = _features(problem, z, params)
    if not (params.k > 0 and params.B32 > 0 and params.g_x > 0) or not feats:
        return edges
    yp = feats[-1][0]
    i = int(np.argmin(np.abs(edges - yp)))
    if 0 < i < edges.size - 1:
        left, right = edges[i] - edges[i - 1], edges[i + 1] - edges[i]
        shift = yp - edges[i]
        if abs(shift) <= 0.5 * (right if shift > 0 else left):
            edges = edges.copy()
            edges[i] = yp
    return edges


@dataclass
class Solution:
    """A converged collocation solve: its problem, z and how it was reached.

    Attributes:
        problem: the :class:`Problem` (mesh, parameters) of ``z``.
        z: the converged unknowns.
        error_estimate: estimate of max(|U - U*| / max|U*|, |phi - phi*|).
        newton_iterations: Newton iterations of every solve together.
        continuation_steps: continuation solves (0 if the direct solve worked).
        levels: meshes solved on (the error estimate's included).
        reached: whether ``error_estimate`` is below the tolerance (False:
            Newton's corrections stalled at round-off and the estimate
            stopped falling above it).
    """

    problem: Problem
    z: np.ndarray
    error_estimate: float
    newton_iterations: int = 0
    continuation_steps: int = 0
    levels: int = 0
    reached: bool = True


def _adapted(problem: Problem, z: np.ndarray, params: Params, degree: int, stats):
    """Re-solve on meshes fitted to the solution's features (twice at most,
    until the features stop moving)."""
    feats = _features(problem, z, params)
    for _ in range(3):
        mesh = _split_dilute(make_mesh(feats, degree), problem, z)
        new = make_problem(params, mesh)
        z = newton(new, problem.transfer(z, new), params, stats=stats)
        problem = new
        stats["levels"] = stats.get("levels", 0) + 1
        moved = _features(problem, z, params)
        same = len(moved) == len(feats) and all(
            abs(a[0] - b[0]) < 0.5 * b[1] and 1 / 3 < a[1] / b[1] < 3.0
            for a, b in zip(moved, feats, strict=True)
        )
        feats = moved
        if same:
            break
    return problem, z


def _direct(params: Params, stats, degree: int = _DEGREE) -> tuple[Problem, np.ndarray]:
    """Cold Newton solves on the uniform mesh from the two first guesses of
    :func:`first_guess` (the sedimented one first where gravity exceeds the
    homotopy's easy value, since there the uniform one fails), then the
    meshes fitted to the solution."""
    mesh = Mesh(np.linspace(-1.0, 1.0, COLD_MESH[0] + 1), COLD_MESH[1])
    problem = make_problem(params, mesh)
    shapes = ["uniform", "sedimented"]
    if params.G > EASY["G"]:
        shapes.reverse()
    for shape in shapes:
        try:
            # a cold start that needs more than this is cheaper by continuation
            z = newton(
                problem,
                first_guess(problem, params, shape),
                params,
                # to round-off, as every level: the features, and so the
                # meshes, must be smooth functions of the parameters (a cold
                # solve stopped at a correction of 1e-4 put noise into the
                # finite differences of solve_steady in the parameters)
                max_iterations=_COLD_ITERATIONS,
                stats=stats,
            )
            break
        except CollocationError:
            if shape == shapes[-1]:
                raise
    stats["levels"] = stats.get("levels", 0) + 1
    return _adapted(problem, z, params, degree, stats)


def _continued(
    params: Params,
    stats,
    degree: int = _DEGREE,
    max_steps: int = 120,
    min_step: float = 1 / 256,
):
    """From easier parameters (:func:`granpde.steady.homotopy.easy_params`) to params,
    re-fitting the mesh at every step."""
    easy = easy_params(params, pressure=True)
    if easy == params:
        return None
    problem, z = _direct(easy, stats, degree)
    s, step = 0.0, 0.25
    # (s, min phi, max phi) where the path's last solution has phi outside
    # [0, 1], else None
    outside = None
    while s < 1.0:
        s_try = min(1.0, s + step)
        trial = interpolate_params(easy, params, s_try)
        stats["continuation"] = stats.get("continuation", 0) + 1
        if stats["continuation"] > max_steps:
            return _gave_up(outside)
        try:
            new = make_problem(trial, problem.mesh)
            zt = newton(new, z.copy(), trial, stats=stats)
            new, zt = _adapted(new, zt, trial, degree, stats)
        except CollocationError:
            step /= 2
            # a step clipped at the target fails again (Newton is
            # deterministic): halve until the trial point moves
            while s + step >= 1.0 and step >= min_step:
                step /= 2
            if step < min_step:
                return _gave_up(outside)
            continue
        problem, z, s, step = new, zt, s_try, min(2 * step, 1.0)
        phi = new.split(zt)[2]
        lo, hi = float(np.min(phi)), float(np.max(phi))
        outside = (s, lo, hi) if lo < 0.0 or hi > 1.0 else None
    return problem, z


def _gave_up(outside: tuple[float, float, float] | None) -> None:
    """The end of a continuation that did not reach its target: None (the
    last resort is tried next), or, where phi had left [0, 1] on the way,
    the early stop (status 5): the path has left the model's physical range,
    and solve_bvp's last resort, which costs up to its budget, finds at best
    the same unphysical branch (stress: S = 3000, 2M1 + M2 = 30, alpha = 45,
    G = 10, N = 0.4, Br = -0.1, k = 1000 found max phi = 5.6 after 4.9-7.7 s
    in all; now 0.3 s)."""
    if outside is None:
        return None
    s, lo, hi = outside
    msg = (
        f"phi leaves [0, 1] along the continuation (phi from {lo:.3g} to "
        f"{hi:.3g} at s = {s:.3g} of the path from the easy parameters), "
        "which then stopped: no physical solution on this path"
    )
    raise CollocationError(msg, 5)


def solve_z(
    params: Params,
    settings: SteadySettings | float | None = None,
    *,
    initial: tuple[Problem, np.ndarray] | None = None,
    first_guess: Callable[[Params, dict, int, int], tuple[Problem, np.ndarray]]
    | None = None,
    **overrides,
) -> Solution:
    """The adaptive collocation solve of ``params`` to the error ``settings.tol``.

    A cold Newton solve on a uniform mesh (or ``initial``'s solution) locates
    the features; meshes fitted to them are solved next; then the degree is
    raised by 4 (on the same edges) until the difference to the next degree,
    which is the error estimate of the lower one, is below ``tol``. Elements
    that still dominate after degree 24 are split instead.

    Args:
        params: the parameters.
        settings: the :class:`~granpde.SteadySettings` (``tol``, ``max_nodes``,
            ``continuation``; default ``SteadySettings()``); a number is a
            shorthand for ``SteadySettings(tol=number)``.
        initial: (problem, z) of a neighbouring solution, tried first.
        first_guess: the last resort, ``first_guess(params, stats, degree,
            max_nodes) -> (problem, z)`` (solve_steady passes solve_bvp's
            solution at a loose tolerance).
        **overrides: fields of :class:`~granpde.SteadySettings`.

    Returns:
        The :class:`Solution`; ``reached`` is False where Newton's corrections
        stalled at round-off and the estimate stopped falling above ``tol``
        (it is then the estimate of the best level).

    Raises:
        CollocationError: with ``status`` 1 (node limit), 2, 3, 4 or 5 (see
            :class:`granpde.steady.solve.SteadyStateError`), ``nodes`` and
            ``continuation_steps`` attributes.
        SettingsError: a bad setting; TypeError: ``settings`` of another type.
    """
    s = _collocation_settings(settings, overrides)
    stats: dict = {}
    degree = _DEGREE if s.tol >= 1e-8 else _DEGREE + _DEGREE_STEP
    problem, z = _start(params, s, stats, degree, initial, first_guess)
    try:
        return _refine(params, s, stats, problem, z)
    except CollocationError as err:
        # a Newton failure on a refined mesh: the nodes of that mesh
        if not hasattr(err, "nodes"):
            err.nodes = stats.get("nodes", problem.M)
            err.continuation_steps = stats.get("continuation", 0)
        raise


def _collocation_settings(settings, overrides: dict) -> SteadySettings:
    """The SteadySettings of :func:`solve_z` (method collocation)."""
    if isinstance(settings, int | float) and not isinstance(settings, bool):
        settings = SteadySettings(tol=float(settings))  # a bare tol
    elif settings is not None and not isinstance(settings, SteadySettings):
        msg = (
            f"solve_z: settings must be a granpde.SteadySettings or a tol, "
            f"got {type(settings).__name__}"
        )
        raise TypeError(msg)
    s = SteadySettings.resolve(settings, "solve_z", **overrides)
    return s if s.method == "collocation" else s.replace(method="collocation")


def _start(params, s: SteadySettings, stats, degree, initial, first_guess):
    """(problem, z) on meshes fitted to the features: from ``initial``, cold,
    by continuation, or from ``first_guess``, the first that converges."""
    failure = None
    if initial is not None:
        try:
            old, zo = initial
            problem = make_problem(params, old.mesh)
            z = newton(problem, zo.copy(), params, stats=stats)
            return _adapted(problem, z, params, old.mesh.degree, stats)
        except CollocationError:
            pass
    try:
        return _direct(params, stats, degree)
    except CollocationError as err:
        failure = err
    if s.continuation:
        try:
            out = _continued(params, stats, degree)
        except CollocationError as err:
            if err.status == 5:
                # the early stop: no last resort (see _gave_up)
                err.nodes = 0
                err.continuation_steps = stats.get("continuation", 0)
                raise
            out, failure = None, err
        if out is not None:
            return out
        if first_guess is not None:
            try:
                return first_guess(params, stats, degree, s.max_nodes)
            except CollocationError as err:
                # the last resort's reason, and the cold solve's before it
                if failure is not None:
                    msg = f"{err}; the cold solve before it: {failure}"
                    err = CollocationError(msg, err.status)
                failure = err
    err = failure or CollocationError("continuation did not reach the target", 3)
    err.nodes = 0
    err.continuation_steps = stats.get("continuation", 0)
    raise err


#: refinement levels without halving the estimate after which, once Newton's
#: corrections have stalled at round-off, the estimate is taken as its floor
_STAGNANT_LEVELS = 4
#: the largest estimate accepted as a round-off floor (above: refine on, up
#: to the node limit)
_FLOOR = 1e-6
#: an estimate below this that does not halve over this many levels is the
#: round-off plateau of the differences themselves (evaluation and
#: summation, which the Newton correction does not see)
_PLATEAU = 1e-12
_PLATEAU_LEVELS = 2


def _refine(params, s: SteadySettings, stats, problem, z) -> Solution:
    """Degree raised, then elements split, until the estimate is below tol.

    The estimate is the truncation part (the difference to degree + 4 on
    the same edges) plus the round-off part (:func:`roundoff_estimate`). An
    estimate that stops halving at round-off (below ``_PLATEAU`` for two
    levels, or below ``_FLOOR`` for four where Newton stalled) ends the
    solve at the best level with ``reached`` False (a ToleranceWarning in
    solve_steady): a finer mesh cannot lower it (tol = 1e-16 refined the
    base case to the node limit).
    """
    best, stale = None, 0
    while True:
        mesh = problem.mesh
        if mesh.elements * (mesh.degree + _DEGREE_STEP) + 1 > s.max_nodes:
            _node_limit(
                s, stats, mesh, mesh.elements * (mesh.degree + _DEGREE_STEP) + 1
            )
        fine = make_problem(params, Mesh(mesh.edges, mesh.degree + _DEGREE_STEP))
        stats["nodes"] = fine.M
        zf = newton(fine, problem.transfer(z, fine), params, stats=stats)
        stats["levels"] = stats.get("levels", 0) + 1
        trunc = float(np.max(element_differences(problem, z, fine, zf)))
        noise = max(
            roundoff_estimate(problem, z, params), roundoff_estimate(fine, zf, params)
        )
        est = max(trunc + noise, _ESTIMATE_FLOOR)
        if est <= s.tol:
            return _solution(problem, z, est, stats)
        if best is None or est < 0.5 * best[0]:
            best, stale = (est, problem, z), 0
        else:
            stale += 1
        if stale >= _PLATEAU_LEVELS and best[0] <= _PLATEAU:
            # the differences at their round-off plateau (base case at
            # tol = 1e-16: 3.7e-14 from 545 to 139425 nodes, then the node
            # limit): the best level, reached=False
            return _solution(best[1], best[2], best[0], stats, reached=False)
        if stats.get("stalled") and stale >= _STAGNANT_LEVELS and best[0] <= _FLOOR:
            # round-off amplified by the conditioning bounds the error: the
            # best level, honestly estimated, is as good as it gets
            return _solution(best[1], best[2], best[0], stats, reached=False)
        problem, z = _next_mesh(params, s, stats, problem, z, fine, zf)


def _node_limit(s: SteadySettings, stats, mesh: Mesh, needed: int):
    """The CollocationError (status 1) of a next mesh above max_nodes; its
    nodes are those of the last mesh solved (never more than max_nodes)."""
    msg = (
        f"the error estimate needs more than max_nodes={s.max_nodes} nodes "
        f"(the next mesh has {needed}; the last one solved {mesh.size})"
    )
    err = CollocationError(msg, 1)
    err.nodes, err.continuation_steps = mesh.size, stats.get("continuation", 0)
    raise err


def roundoff_estimate(problem: Problem, z: np.ndarray, params: Params) -> float:
    """The round-off part of the error of a converged z: the effect on U and
    phi of one more Newton correction, max(|U(dz)| / max|U|, |dphi|).

    At a converged z the correction is J^-1 times the residual at machine
    precision, which is the round-off amplified by the conditioning of the
    final Newton system. Where the velocity peak lies in an exponentially
    dilute layer (S = 3000, 2M1+M2 = 30, alpha = 90, G = 10, N = 0.05,
    Br = -1000, k = 1000: phi ~ 2e-10 there) it is 2.7e-9 while solves on
    other meshes differ by 4.4e-9, and the difference to degree + 4 (started
    from z, Newton stalling at once) only 5.6e-10; on the catalogue cases it
    is 1e-16 to 7e-16.
    """
    try:
        z0, dz = problem.newton_step(z, params)
    except CollocationError:
        return math.inf
    M = problem.M
    U = problem.velocity(z0)
    umax = float(np.max(np.abs(U)))
    dU = problem.velocity(dz)
    eU = float(np.max(np.abs(dU))) / umax if umax > 0 else 0.0
    out = max(eU, float(np.max(np.abs(dz[2 * M : 3 * M]))))
    return out if math.isfinite(out) else math.inf


def _next_mesh(params, s: SteadySettings, stats, problem, z, fine, zf):
    """The next level: the finer degree, or elements split (those that decay
    too slowly to reach tol below the maximum degree at once)."""
    mesh = problem.mesh
    # elements whose coefficients decay too slowly to reach tol below the
    # maximum degree (an unresolved corner inside them) are split now:
    # raising the degree of every element first would cost a level per
    # step and not resolve them
    tol = s.tol
    slow = np.flatnonzero(_needed_degree(fine, zf, tol) > _MAX_DEGREE)
    if mesh.degree + _DEGREE_STEP <= _MAX_DEGREE and slow.size == 0:
        return fine, zf
    if slow.size:
        bad = slow
    else:
        # split the elements that do not resolve their own part: the
        # errors of U and R (so phi) are cumulative, integrals of local
        # errors, and would mark every element downstream of a bad one;
        # the Chebyshev tail of each element's phi and w is local
        local = _tails(problem, z)
        # the elements above tol / 10 and, in any case, the worst ones
        bad = np.flatnonzero(local > min(0.1 * tol, 0.3 * float(np.max(local))))
    mids = 0.5 * (mesh.edges[bad] + mesh.edges[bad + 1])
    edges = _at_peak(problem, z, params, np.sort(np.concatenate([mesh.edges, mids])))
    if (edges.size - 1) * mesh.degree + 1 > s.max_nodes:
        _node_limit(s, stats, mesh, (edges.size - 1) * mesh.degree + 1)
    new = make_problem(params, Mesh(edges, mesh.degree))
    return new, newton(new, problem.transfer(z, new), params, stats=stats)


def _solution(problem, z, est, stats, reached: bool = True) -> Solution:
    return Solution(
        problem,
        z,
        max(est, _ESTIMATE_FLOOR),
        stats.get("newton", 0),
        stats.get("continuation", 0),
        stats.get("levels", 0),
        reached,
    )


# ----------------------------------------------------------------------------------
# the piecewise polynomial of a result, for interpolation, roots and integrals
# ----------------------------------------------------------------------------------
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
