"""The discrete collocation problem on one mesh, and Newton's method on it.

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

``z = [R_0..R_{M-1}, w_0..w_{M-1}, phi_0..phi_{M-1}, c1, c2]`` at the M global
nodes ``mesh.nodes`` (element edges shared). Rows of the residual: the
tau equation ``tau - c1 - gx R`` at each node (M), the Tyy equation
``Tyy - c2 + gy R`` at each node (M), ``R_0 - 2N`` (1), the element integrals
``R_j - R_start + integral of phi`` (M - 1), ``R_{M-1}`` (1) and the
Clenshaw-Curtis integral of w, i.e. U(1) (1). The residual's parameters are
an argument so that a continuation can vary them on a fixed mesh.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import SuperLU, splu

from ...core import model
from ...core.errors import CollocationError
from ...core.norms import combined_error
from ...core.params import Params
from .element import Mesh, _on_elements, _resampling, _with_midpoints, reference_element
from .kernels import (
    _local_solve_checked,
    _reduced_step_checked,
    _residual_kernel,
    _slopes,
    _velocity_kernel,
    checked_kernel,
)
from .march import MIN_DAMPING, NEWTON_ITERATIONS, NEWTON_TOL, _newton_kernel

__all__ = [
    "Problem",
    "make_problem",
    "newton",
    "first_guess",
    "difference",
    "factorize",
]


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
        self._pattern = None  # the Jacobian's CSC structure (_jacobian_pattern)
        self.weights = mesh.weights()

    # -- pieces -----------------------------------------------------------------
    def split(self, z: np.ndarray):
        """(R, w, phi, c1, c2) views of z."""
        M = self.M
        return z[:M], z[M : 2 * M], z[2 * M : 3 * M], z[3 * M], z[3 * M + 1]

    def _local(self, z, params):
        B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = model.coefficients(params).tolist()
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
            model.coefficients(params),
            params.N,
            self._H,
            self.weights,
            self.mesh.degree,
            out,
        )
        return out

    def jacobian(self, z: np.ndarray, params: Params | None = None) -> sp.csc_matrix:
        """The exact Jacobian d(residual)/dz as a sparse CSC matrix, assembled
        from its nonzeros directly (rows as in the module docstring).

        The one exact Jacobian of the collocation residual (also
        :func:`granpde.analysis.sensitivity.collocation_jacobian`'s): 0.15 ms
        on the figure cases (M = 209-281) with its CSC structure kept
        (:meth:`_jacobian_pattern`; 0.32 ms converting (row, col) pairs each
        call, 8 ms with the dense-block assembly before).
        """
        params = self.params if params is None else params
        R, w, phi, c1, c2, t, T, gx, gy = self._local(z, params)
        M, deg = self.M, self.mesh.degree
        m = self.mesh.elements
        vals = [
            np.full(M, -gx),
            t[1],
            t[2],
            -np.ones(M),
            np.full(M, gy),
            T[1],
            T[2],
            -np.ones(M),
            [1.0],
            np.ones(m * deg),
            -np.ones(m * deg),
            self._H.reshape(m * deg, deg + 1).ravel(),
            [1.0],
            self.weights,
        ]
        data = np.concatenate([np.asarray(v, dtype=float) for v in vals])
        order, indices, indptr = self._jacobian_pattern()
        return sp.csc_matrix((data[order], indices, indptr), shape=(self.size,) * 2)

    def _jacobian_pattern(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The CSC structure of :meth:`jacobian`, fixed by the mesh: (the order
        of the nonzeros, in the order they are listed there, in CSC; indices;
        indptr), built once (the conversion from (row, col) pairs was most of
        a Jacobian's time)."""
        if self._pattern is not None:
            return self._pattern
        M, deg = self.M, self.mesh.degree
        i = np.arange(M)
        m = self.mesh.elements
        # integral rows 2M + 1 + s + a (s = e deg, a < deg): R[s + a + 1] - R[s]
        # + sum_b H[e, a, b] phi[s + b]
        e, a = np.divmod(np.arange(m * deg), deg)
        start = e * deg
        row_int = 2 * M + 1 + start + a
        b = np.arange(deg + 1)
        rows = [
            i,
            i,
            i,
            i,
            M + i,
            M + i,
            M + i,
            M + i,
            [2 * M],
            row_int,
            row_int,
            np.repeat(row_int, deg + 1),
            [3 * M],
            np.full(M, 3 * M + 1),
        ]
        cols = [
            i,
            M + i,
            2 * M + i,
            np.full(M, 3 * M),
            i,
            M + i,
            2 * M + i,
            np.full(M, 3 * M + 1),
            [0],
            start + a + 1,
            start,
            (2 * M + start[:, None] + b[None, :]).ravel(),
            [M - 1],
            M + i,
        ]
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        # no (row, col) pair twice: the CSC data are the listed values reordered
        order = np.lexsort((rows, cols))
        indptr = np.zeros(self.size + 1, dtype=np.int32)
        np.cumsum(np.bincount(cols, minlength=self.size), out=indptr[1:])
        self._pattern = (order, rows[order].astype(np.int32), indptr)
        return self._pattern

    def fast_jacobian(
        self, z: np.ndarray, params: Params | None = None
    ) -> sp.csr_matrix:
        """Deprecated: :meth:`jacobian` (as CSR), now the cheaper one.

        This was branch's Jacobian by node-local central differences
        (0.4-0.5 ms at the base case's M = 225, 4e-9 to 5.5e-9 of the
        largest entry off the exact one); since the exact one fills a kept
        CSC structure it costs 0.15 ms, so there is one Jacobian. Removed in
        the next release.
        """
        msg = (
            "Problem.fast_jacobian is deprecated and will be removed in the "
            "next release: use Problem.jacobian (exact, and now the cheaper)"
        )
        warnings.warn(msg, DeprecationWarning, stacklevel=2)
        return sp.csr_matrix(self.jacobian(z, params))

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
        coef = model.coefficients(params)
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
            model.coefficients(params),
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


def factorize(matrix) -> SuperLU:
    """The sparse LU of a collocation Jacobian (:meth:`Problem.jacobian`),
    or of one bordered by a row and a column
    (a continuation's corrector and tangent): the one factorisation of these
    matrices, in their natural column order with SuperLU's partial pivoting.

    The layout (node rows, then the element integrals, the few dense rows and
    columns of c1, c2 and U(1) last, a border after them) already is an order
    of little fill; COLAMD's own ordering costs more than the factorisation it
    saves. Measured on the dilute corner (M2 = 94, alpha = 90, G = 10; medians
    of 15, load 11): 1.41 ms against COLAMD's 6.69 ms at N = 0.12 (1205
    unknowns, fill 35337 against 37817, residual 1.4e-12 against 1.3e-11),
    1.46 against 5.32 ms at N = 0.4 (1805 unknowns); MMD orderings 12-29 ms,
    LAPACK's banded dgbtrf of the interleaved core (bandwidths 62 and 57,
    the border left to a Schur step) 5.7 and 11.2 ms; Fig. 5's 1261 unknowns
    1.1 ms against 3.0 (sensitivity, where this order was chosen first).

    Raises:
        RuntimeError: the matrix is exactly singular (SuperLU's "Factor is
            exactly singular").
    """
    return splu(sp.csc_matrix(matrix), permc_spec="NATURAL")


def make_problem(params: Params, mesh: Mesh) -> Problem:
    """The collocation problem of ``params`` on ``mesh``."""
    return Problem(params, mesh)


def newton(
    problem: Problem,
    z: np.ndarray,
    params: Params | None = None,
    *,
    tol: float = NEWTON_TOL,
    max_iterations: int = NEWTON_ITERATIONS,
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
            solution along the way (status 4), with the last correction's
            size in ``correction``.
    """
    params = problem.params if params is None else params
    coef = model.coefficients(params)
    z = np.array(z, dtype=float)
    z[0] = 2.0 * params.N  # R(-1) = 2N is kept exactly
    # compiled kernels raise Python's errors on a division by zero (a
    # singular 2x2 local or bordered system, a zero pivot of an element
    # block): a failed solve like the others, with its reason (looked up
    # at the call, so that a test may replace the kernel)
    with np.errstate(all="ignore"):
        status, its, norm = checked_kernel(_newton_kernel)(
            z,
            problem.M,
            coef,
            params.N,
            problem._H,
            problem.weights,
            problem.mesh.degree,
            tol,
            max_iterations,
            MIN_DAMPING,
        )
    if stats is not None:
        stats["newton"] = stats.get("newton", 0) + its
        if status == 5:
            stats["stalled"] = stats.get("stalled", 0) + 1
    if status in (0, 5):
        return z
    msg = {
        1: "no local solution at the first guess",
        2: "non-finite Newton correction",
        3: f"Newton damping fell below {MIN_DAMPING} (correction {norm:.1e})",
        4: f"Newton did not converge in {max_iterations} iterations",
    }[status]
    raise CollocationError(msg, 3 if status in (3, 4) else 4, correction=norm)


def difference(a: Problem, za: np.ndarray, b: Problem, zb: np.ndarray) -> float:
    """max(|U_a - U_b| / max|U_b|, |phi_a - phi_b|) at the nodes of b and
    at the midpoints between them (:func:`granpde.core.norms.combined_error`,
    its convention at zero velocity)."""
    y = _with_midpoints(b.mesh.nodes)
    Ua, pa = a.profiles(za, y)
    Ub, pb = b.profiles(zb, y)
    return combined_error(Ua, pa, Ub, pb)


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
