"""Spectral-element collocation of the steady flow: the default steady method.

The balances are integrated once from the top plate, and only R (the
integral of phi from y to 1) and U are integrated: the discretisation
differentiates nothing (``docs/steady.md``; the equations and the layout of
the unknowns are in :mod:`.problem`). The parts:

* :mod:`.element`: the reference element (Lobatto points, integration,
  barycentric interpolation) and :class:`Mesh`;
* :mod:`.problem`: the discrete :class:`Problem` on one mesh (residual, exact
  Jacobian, profiles) and :func:`newton` on it;
* :mod:`.march`: the compiled Newton march and its constants;
* :mod:`.kernels`: the compiled node-local kernels (local solve, reduced
  Newton step, residual, velocity, slopes, roots);
* :mod:`.adapt`: meshes fitted to the solution, the error estimate's parts;
* :mod:`.driver`: the adaptive solve :func:`solve_z`;
* :mod:`.interpolant`: :class:`PiecewiseChebyshev`, the polynomial of a result.

API for code built on this discretisation (e.g. continuation)::

    mesh = Mesh(edges, degree)                  # one fixed mesh
    problem = make_problem(params, mesh)        # residual and Jacobian on it
    problem.size                                # unknowns: 3 M + 2 (M nodes)
    F = problem.residual(z, params)             # ndarray (size,)
    J = problem.jacobian(z, params)             # scipy.sparse CSC (size, size)
    lu = factorize(J)                           # its sparse LU (lu.solve(b))
    U, phi = problem.profiles(z, y)             # on points y in [-1, 1]
    sol = solve_z(params, settings)             # Solution: sol.problem, sol.z
    est = problem.error_estimate(z, params)     # vs. a degree + 4 re-solve
"""

from ...core.lazy import attach

#: the names offered here (the old ``collocation.py``'s, which code, tests,
#: benchmarks and docs import from ``granpde.steady.collocation``) and the
#: module of each, loaded on first use
_EXPORTS = {
    "Mesh": "element",
    "reference_element": "element",
    "Problem": "problem",
    "make_problem": "problem",
    "newton": "problem",
    "first_guess": "problem",
    "difference": "problem",
    "factorize": "problem",
    "CollocationError": "problem",  # granpde.core.errors's, raised there
    "checked_kernel": "kernels",
    "_root": "kernels",  # branch's peak: the interpolant's root
    "make_mesh": "adapt",
    "element_differences": "adapt",
    "roundoff_estimate": "adapt",
    "COLD_MESH": "driver",
    "AdaptiveSolve": "driver",
    "Solution": "driver",
    "solve_z": "driver",
    "PiecewiseChebyshev": "interpolant",
}

__getattr__, __dir__ = attach(__name__, _EXPORTS)
