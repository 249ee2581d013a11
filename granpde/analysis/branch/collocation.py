"""The collocation steady problem of a branch: :class:`CollocationSteady`,
the steady solver's accurate discretisation (``granpde.steady.collocation``)
on a mesh fixed along a segment, with its own reduced Newton at a predicted
parameter value (:meth:`CollocationSteady.solve_near`) and its error estimate.
"""

from __future__ import annotations

import math

import numpy as np

from ...core.errors import NumericalError
from ...core.params import (
    Params,
)
from ...settings.steady import SteadySettings
from ...steady import collocation
from ..sensitivity.collocation import check_collocation_settings

__all__ = [
    "CollocationSteady",
    "NEAR_NEWTON_TOL",
    "REMESH_TOL_FRACTION",
]

#: Newton's tolerance on a branch's fixed mesh: the collocation Newton's own
#: threshold of its quadratic phase (full steps below it). Its last correction
#: is applied, and the corrections contract as e_{k+1} = C e_k^2 with C about
#: 0.05 here (3.3e-3, 5.7e-7, 1.7e-14 at alpha = 30), so the error left is
#: about C tol^2 = 5e-14; the degree + 4 solve of the error estimate starts
#: from the result and so sees any rest. Measured on the base case's branch
#: in alpha from 20 to 80: the points agree with those at the solver's 1e-11
#: to 2.2e-13 (U / max U) and 8e-15 (phi), one iteration less than at 1e-9.
NEAR_NEWTON_TOL = 1e-6
#: a branch's new meshes are fitted to this fraction of ``remesh_tol``
REMESH_TOL_FRACTION = 1 / 3


class CollocationSteady:
    """The collocation steady solver's discretisation (``granpde.steady.collocation``).

    A segment of a branch keeps one mesh (the one of :meth:`start`'s adaptive
    solve at its parameter value). The error estimate of a point is the
    difference to a solve of degree + 4 on the same mesh; where it exceeds
    ``remesh_tol`` the branch is re-solved there on a new mesh.

    Args:
        settings: the collocation settings of the start solves (``tol``,
            ``max_nodes``, ``continuation``; default ``SteadySettings()``);
            one of another method is a ValueError.
        remesh_tol: largest error estimate on a segment's mesh (default 30
            times ``settings.tol``: 3e-9 at the default tol).
    """

    name = "collocation"

    def __init__(
        self, settings: SteadySettings | None = None, remesh_tol: float | None = None
    ):
        self._col = collocation
        s = SteadySettings() if settings is None else settings
        check_collocation_settings(
            s,
            "branch",
            why="the branch continues the collocation discretisation",
            others="",
        )
        self.settings = s
        self.remesh_tol = 30 * s.tol if remesh_tol is None else float(remesh_tol)
        self.problem = None
        # the meshes are fitted to the larger of tol and remesh_tol / 3
        self.mesh_tol = max(s.tol, REMESH_TOL_FRACTION * self.remesh_tol)
        self.estimate = math.nan  # of the last start or solve_near
        self.remeshed = False  # whether the last solve_near re-meshed
        self._estimates: dict = {}
        self._fine_of = None  # (problem, its error estimate's problem)

    def start(self, params: Params, z0: np.ndarray | None = None) -> np.ndarray:
        s = self.settings.replace(tol=self.mesh_tol)
        initial = None if z0 is None or self.problem is None else (self.problem, z0)
        return self._adaptive(params, s, initial)

    def _adaptive(
        self, params: Params, settings: SteadySettings, initial
    ) -> np.ndarray:
        """z of an adaptive solve (from ``initial``, see :meth:`_initial`),
        its problem and estimate kept; a CollocationError a NumericalError."""
        initial = self._initial(params, settings, initial)
        try:
            sol = self._col.solve_z(params, settings, initial=initial)
        except self._col.CollocationError as err:
            raise NumericalError(str(err)) from err
        self.problem = sol.problem
        self.estimate = sol.error_estimate
        return sol.z

    def solve_near(self, params: Params, z_guess: np.ndarray) -> np.ndarray:
        """The steady state at ``params`` from ``z_guess`` (on the current mesh).

        First the collocation's reduced Newton on the current mesh (a compiled
        block march) and the error estimate there; where that fails or the
        estimate exceeds ``remesh_tol``, the adaptive solve from there (the
        solver's own re-meshing, to :attr:`mesh_tol`), without homotopy. Where
        Newton fails from ``z_guess`` the adaptive solve starts cold, which
        may land on another branch: the caller checks the distance to its
        predictor. :attr:`estimate` is the error estimate of the result.

        Raises:
            NumericalError: no solution.
        """
        z = None
        col, P = self._col, self.problem
        try:
            z = col.newton(P, z_guess, params, tol=NEAR_NEWTON_TOL)
            # the error estimate of solve_z (the largest of its element
            # differences against degree + 4 on the same edges: the same
            # points as Problem.error_estimate's), the same Newton tolerance
            fine = self._fine(P)
            zf = col.newton(fine, P.transfer(z, fine), params, tol=NEAR_NEWTON_TOL)
            est = float(np.max(col.element_differences(P, z, fine, zf)))
        except (col.CollocationError, ArithmeticError):
            # ArithmeticError: the compiled Newton divided by zero (far out on
            # a branch: G = 1e6); the adaptive solve below is the fallback
            est = math.inf
        self.remeshed = not est <= self.remesh_tol
        if not self.remeshed:
            self.estimate = est
            return z
        s = self.settings.replace(tol=self.mesh_tol, continuation=False)
        return self._adaptive(params, s, (P, z_guess if z is None else z))

    def _initial(self, params: Params, settings: SteadySettings, initial):
        """``initial`` (problem, z) of an adaptive re-solve, on its mesh's
        edges at the degree a cold solve's fitted meshes start from
        (``AdaptiveSolve(params, settings).degree``, 16 at the default
        ``mesh_tol``).

        ``solve_z`` fits its meshes from ``initial`` at the degree of
        ``initial``'s mesh; from a refined mesh at the highest degree (24)
        the refinement can only split elements, and did so far beyond need:
        the dilute corner (M2 = 94, alpha = 90, G = 10) went from 16 elements
        of degree 24 (1157 unknowns) to 448 (32261 unknowns) at N = 0.0933,
        where a cold solve has 1085 and this start 917 (estimate 3e-10 below
        ``mesh_tol`` 1e-9), and each bordered LU then took 0.94 s.
        """
        if initial is None:
            return None
        P, z = initial
        degree = self._col.AdaptiveSolve(params, settings).degree
        if P.mesh.degree <= degree:
            return initial
        low = self._col.make_problem(params, self._col.Mesh(P.mesh.edges, degree))
        return low, P.transfer(z, low)

    def _fine(self, P):
        """The problem of degree + 4 on the edges of ``P`` (the error
        estimate's), kept per mesh: a problem depends on its mesh alone (every
        solve is given its parameters), and a mesh serves several points."""
        if self._fine_of is None or self._fine_of[0] is not P:
            mesh = self._col.Mesh(P.mesh.edges, P.mesh.degree + 4)
            self._fine_of = (P, self._col.make_problem(P.params, mesh))
        return self._fine_of[1]

    def residual(self, z: np.ndarray, params: Params) -> np.ndarray:
        return self.problem.residual(z, params)

    def jacobian(self, z: np.ndarray, params: Params):
        """The exact Jacobian of the collocation residual
        (:meth:`granpde.steady.collocation.Problem.jacobian`)."""
        return self.problem.jacobian(z, params)

    def factorize(self, matrix):
        """The sparse LU of a Jacobian of :meth:`jacobian` or of one bordered
        by a row and a column (:func:`granpde.steady.collocation.problem.factorize`,
        the natural order: 1.4 ms against COLAMD's 5.3-6.7 ms at the dilute
        corner's 1205-1805 unknowns); the continuation's factorisations."""
        return self._col.factorize(matrix)

    def profiles(self, z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.problem.profiles(z, y)

    def peak(self, z: np.ndarray, y: np.ndarray, U: np.ndarray) -> tuple[float, float]:
        """Peak U and its position: the largest of U at the points y and at
        the roots of w = U' between nodes where w falls through 0 (the
        interpolant's own root, like ``solve_steady``'s peak)."""
        P = self.problem
        mesh, M = P.mesh, P.M
        w = np.ascontiguousarray(z[M : 2 * M]).reshape(1, -1)
        s = np.flatnonzero((w[0, :-1] > 0.0) & (w[0, 1:] <= 0.0))
        i = int(np.argmax(U))
        best = (float(U[i]), float(y[i]))
        if s.size:
            x, _, bw = self._col.reference_element(mesh.degree)
            yn = mesh.nodes
            roots = np.array(
                [
                    self._col._root(mesh.edges, mesh.degree, x, bw, w, yn[j], yn[j + 1])
                    for j in s
                ]
            )
            Ur = P.profiles(z, roots)[0]
            k = int(np.argmax(Ur))
            if Ur[k] >= best[0]:
                best = (float(Ur[k]), float(roots[k]))
        return best

    def error_estimate(self, z: np.ndarray, params: Params) -> float:
        key = (z.tobytes(), params)
        if key not in self._estimates:
            try:
                est = float(self.problem.error_estimate(z, params))
            except self._col.CollocationError:
                est = math.inf
            self._estimates = {key: est}  # the last one: asked twice per point
        return self._estimates[key]

    def needs_remesh(self, z: np.ndarray, params: Params) -> bool:
        return not self.error_estimate(z, params) <= self.remesh_tol
