"""Spectral-element collocation of the steady flow: the default steady method.

The balances are integrated once from the top plate, and only R (the
integral of phi from y to 1) and U are integrated: the discretisation
differentiates nothing (``docs/steady.md``; the equations and the layout of
the unknowns are in :mod:`.problem`). The parts:

* :mod:`.element`: the reference element (Lobatto points, integration,
  barycentric interpolation) and :class:`Mesh`;
* :mod:`.problem`: the discrete :class:`Problem` on one mesh (residual, exact
  and fast Jacobians, profiles) and :func:`newton` on it;
* :mod:`.newton`: the compiled Newton march and its constants;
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
    J = problem.jacobian(z, params)             # scipy.sparse CSR (size, size)
    U, phi = problem.profiles(z, y)             # on points y in [-1, 1]
    sol = solve_z(params, settings)             # Solution: sol.problem, sol.z
    est = problem.error_estimate(z, params)     # vs. a degree + 4 re-solve
"""

from ...core.errors import CollocationError
from .adapt import element_differences, make_mesh, roundoff_estimate
from .driver import COLD_MESH, AdaptiveSolve, Solution, solve_z
from .element import Mesh, reference_element
from .interpolant import PiecewiseChebyshev
from .kernels import _root as _root  # branch's peak (the interpolant's root)
from .kernels import checked_kernel
from .problem import Problem, difference, first_guess, make_problem, newton

__all__ = [
    "Mesh",
    "Problem",
    "make_problem",
    "make_mesh",
    "solve_z",
    "AdaptiveSolve",
    "Solution",
    "CollocationError",
    "PiecewiseChebyshev",
    "newton",
    "first_guess",
    "difference",
    "element_differences",
    "roundoff_estimate",
    "reference_element",
    "checked_kernel",
    "COLD_MESH",
]
