"""Sensitivities of the collocation discretisation (``method="collocation"``).

The converged spectral-element collocation solution of
:func:`granpde.solve_steady` is differentiated with the implicit function
theorem: the exact sparse Jacobian of the collocation residual
(:func:`collocation_jacobian`; its rows include R(-1) = 2 N, the
mean-volume-fraction constraint), one sparse LU and one solve per parameter,
dF/dp formed from the stress derivatives the finite-volume sensitivity uses
(:func:`granpde.analysis.sensitivity.terms.stress_derivative`). The
derivatives are evaluated on the finite-volume output grid, each with an
error estimate, the difference to the same computation at degree + 4
(:func:`collocation_sensitivities`). The Dataset is made by
:mod:`granpde.analysis.sensitivity`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from ...core.params import Params
from ...relaxation.grid import cell_centres, faces
from ...settings.steady import SteadySettings
from ...steady.collocation import (
    CollocationError,
    Mesh,
    Problem,
    factorize,
    make_problem,
    newton,
    solve_z,
)
from ...steady.solve import SteadyStateError
from .terms import SteadySensitivity, check_names, stress_derivative

__all__ = [
    "CollocationSensitivity",
    "check_collocation_settings",
    "collocation_derivatives",
    "collocation_jacobian",
    "collocation_parameter_derivatives",
    "collocation_sensitivities",
    "profile_derivatives",
]


def collocation_parameter_derivatives(
    problem: Problem, z: np.ndarray, p: Params, names: Sequence[str]
) -> np.ndarray:
    """dF/dp of the collocation residual (:meth:`Problem.residual`) at z, one
    row per name (alpha per degree).

    The residual's rows are tau(w, phi) - c1 - g_x R, Tyy(w, phi) - c2 + g_y R
    at the nodes, R(-1) - 2 N, and rows free of parameters. tau is linear in
    B31 and B32 and Tyy in Bp, Br and c = 2 M1 + M2 (the derivative is the
    stress with that coefficient 1, the others 0); k, S and phi_c by the
    complex step through the same :mod:`granpde.core.model` functions, exact to
    round-off; gravity and N enter linearly.
    """
    M = problem.M
    R, w, phi = z[:M], z[M : 2 * M], z[2 * M : 3 * M]

    def rows(dtau=None, dT=None, dgx=0.0, dgy=0.0, dN=0.0):
        out = np.zeros(problem.size)
        out[:M] = (0.0 if dtau is None else dtau) - dgx * R
        out[M : 2 * M] = (0.0 if dT is None else dT) + dgy * R
        out[2 * M] = -2.0 * dN
        return out

    gx, gy = rows(dgx=1.0), rows(dgy=1.0)

    def stress(q):
        dtau, dT = stress_derivative(q, w, phi, p)
        return rows(dtau=dtau, dT=dT)

    by_coef = {
        "M1": lambda: 2.0 * stress("c"),
        "M2": lambda: stress("c"),
        "alpha_deg": lambda: (
            math.pi / 180 * p.G * (math.cos(p.alpha) * gx - math.sin(p.alpha) * gy)
        ),
        "G": lambda: math.sin(p.alpha) * gx + math.cos(p.alpha) * gy,
        "N": lambda: rows(dN=1.0),
    }
    return np.array([by_coef[q]() if q in by_coef else stress(q) for q in names])


def collocation_jacobian(problem: Problem, z: np.ndarray, p: Params) -> sp.csc_matrix:
    """The exact Jacobian of :meth:`Problem.residual` at z and p: that of
    :meth:`Problem.jacobian` (its one implementation), sparse CSC."""
    return problem.jacobian(z, p)


def collocation_derivatives(
    problem: Problem, z: np.ndarray, p: Params, names: Sequence[str]
) -> np.ndarray:
    """dz/dp of the converged collocation unknowns z: one sparse LU of the
    exact Jacobian (mean-volume-fraction row included), one solve per name.

    Returns:
        array (len(names), problem.size).
    Raises:
        SteadyStateError: the Jacobian is singular or the solve not finite.
    """
    J = collocation_jacobian(problem, z, p)
    dF = collocation_parameter_derivatives(problem, z, p, names)
    try:
        # the natural order (partial pivoting kept): 1.1 ms against COLAMD's
        # 3.0 ms on Fig. 5's 1261 unknowns, and less fill
        lu = factorize(J)
        dz = -lu.solve(np.ascontiguousarray(dF.T)).T
    except RuntimeError as err:  # splu: "Factor is exactly singular"
        msg = f"sensitivity: the collocation Jacobian is singular ({err})"
        raise SteadyStateError(p, msg, 2, problem.M, 0) from None
    if not np.all(np.isfinite(dz)):
        msg = "sensitivity: the derivatives of the collocation solution are not finite"
        raise SteadyStateError(p, msg, 4, problem.M, 0)
    return np.atleast_2d(dz)


def profile_derivatives(problem: Problem, dz: np.ndarray, y, y_face):
    """(dU at y_face, dphi at y) of the derivative rows dz: U is linear in w."""
    M = problem.M
    dU_nodes = np.array([problem.velocity(row) for row in dz])
    dphi_nodes = np.ascontiguousarray(dz[:, 2 * M : 3 * M])
    return problem.mesh.evaluate(dU_nodes, y_face), problem.mesh.evaluate(dphi_nodes, y)


class CollocationSensitivity(SteadySensitivity):
    """Collocation steady state and its derivatives on the output grid of
    :class:`SteadySensitivity` (cell centres ``y`` for phi, faces for U).

    Attributes (besides those of SteadySensitivity):
        dU_error, dphi_error: per name, the estimate of max|error| of dU/dp
            and dphi/dp on the output grid (difference to degree + 4); None
            where the estimate was not asked for.
        error_estimate: the steady solve's estimate.
        nodes, degree: the collocation mesh.
        problem: the collocation :class:`Problem` of ``z``.
        dz: array (len(names), problem.size), dz/dp of the unknowns.
        initial: (problem, z), the warm start of a neighbouring solve
            (``initial`` of :func:`collocation_sensitivities`).
    """

    def __init__(self, params, n, names, U, phi, dU, dphi, dU_err, dphi_err, sol, dz):
        self.params, self.n, self.names = params, n, tuple(names)
        self.U, self.phi, self.dU, self.dphi = U, phi, dU, dphi
        self.dU_error, self.dphi_error = dU_err, dphi_err
        problem = sol.problem
        self.problem, self.z, self.dz = problem, sol.z, dz
        self.initial = (problem, sol.z)
        self.residual = float(np.max(np.abs(problem.residual(sol.z))))
        self.error_estimate = float(sol.error_estimate)
        self.nodes, self.degree = int(problem.M), int(problem.mesh.degree)

    def at(self, y: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The profiles and their derivatives at the points y of [-1, 1],
        from the piecewise polynomial solution (no interpolation between
        grid points; one evaluation of all of them).

        Returns:
            ``{"U": (U, dU), "phi": (phi, dphi)}``: values (len(y),) and
            derivatives (len(y), len(names)).
        """
        problem, z, dz = self.problem, self.z, self.dz
        M, k = problem.M, len(self.names)
        rows = np.vstack(
            [
                problem.velocity(z),
                z[2 * M : 3 * M],
                *(problem.velocity(row) for row in dz),
                dz[:, 2 * M : 3 * M],
            ]
        )
        v = problem.mesh.evaluate(rows, np.asarray(y, dtype=float))
        return {"U": (v[0], v[2 : 2 + k].T), "phi": (v[1], v[2 + k :].T)}


def _solve(params: Params, s: SteadySettings, initial):
    """:func:`solve_z`, its failure a SteadyStateError."""
    try:
        return solve_z(params, s, initial=initial)
    except CollocationError as err:
        raise SteadyStateError(
            params,
            f"sensitivity: {err} (status {err.status})",
            err.status,
            getattr(err, "nodes", 0),
            getattr(err, "continuation_steps", 0),
        ) from None


def _estimate_level(params: Params, sol) -> tuple[Problem, np.ndarray]:
    """(problem, z) at degree + 4 on the converged mesh's edges: the steady
    solve's own (:attr:`Solution.estimate_level`, the same Newton solve from
    the same start) where it has it, else solved here."""
    mesh = sol.problem.mesh
    level = sol.estimate_level
    if level is not None:
        fine = level[0].mesh
        if fine.degree == mesh.degree + 4 and np.array_equal(fine.edges, mesh.edges):
            return level
    fine = make_problem(params, Mesh(mesh.edges, mesh.degree + 4))
    try:
        return fine, newton(fine, sol.problem.transfer(sol.z, fine), params)
    except CollocationError as err:
        msg = f"sensitivity: the estimate's degree + 4 solve failed: {err}"
        raise SteadyStateError(params, msg, err.status, fine.M, 0) from None


def check_collocation_settings(
    settings: SteadySettings,
    owner: str,
    *,
    why: str = "the collocation sensitivity differentiates the collocation solution",
    others: str = ', or method="finite-volume" with a RelaxSettings',
) -> None:
    """Refuse a :class:`SteadySettings` of another steady method: ``owner``
    works on the collocation solution (``why``), and
    ``SteadySettings(method="bvp")`` (whose ``tol`` is solve_bvp's residual
    tolerance, not the collocation's error) was silently solved by
    collocation instead. ``others``: the other settings allowed, for the
    message. Errors name ``owner``.

    Raises:
        ValueError: ``settings.method`` is not ``"collocation"``.
    """
    method = getattr(settings, "method", "collocation")
    if method != "collocation":
        msg = (
            f"{owner}: settings.method={method!r} does not apply: {why} "
            "(its tol is the collocation's error); allowed: a SteadySettings "
            f'with method="collocation" (the default){others}'
        )
        raise ValueError(msg)


def collocation_sensitivities(
    params: Params,
    names: Sequence[str] | None = None,
    settings: SteadySettings | None = None,
    *,
    n: int = 256,
    initial: tuple[Problem, np.ndarray] | None = None,
    estimate: bool = True,
) -> CollocationSensitivity:
    """Collocation steady state (:func:`granpde.steady.collocation.solve_z`) and its
    parameter derivatives on the ``n``-cell output grid, each with an error
    estimate: the same derivatives on the converged mesh's edges at degree
    + 4 (the steady solve's own last comparison level, or Newton re-solved
    there), the difference on the output grid.

    Args:
        params: the parameters.
        names: the parameters to differentiate by (default all twelve).
        settings: the :class:`SteadySettings` of the solve (its method
            must be collocation: :func:`check_collocation_settings`).
        n: cells of the output grid.
        initial: (problem, z) of a neighbouring solution (a warm start, as
            :func:`solve_z`'s; :attr:`CollocationSensitivity.initial`).
        estimate: False: no error estimate (``dU_error`` and ``dphi_error``
            None), one factorisation instead of two (the fit's).

    Raises:
        SteadyStateError: no steady solution, or a singular Jacobian.
        ValueError: ``settings.method`` is not collocation.
    """
    names = check_names(names)
    s = SteadySettings() if settings is None else settings
    check_collocation_settings(s, "collocation_sensitivities")
    sol = _solve(params, s, initial)
    problem, z = sol.problem, sol.z
    y, y_face = cell_centres(n), faces(n)
    dz = collocation_derivatives(problem, z, params, names)
    dU, dphi = profile_derivatives(problem, dz, y, y_face)
    U, phi = problem.profiles(z, y_face)[0], problem.profiles(z, y)[1]
    U[0] = U[-1] = 0.0
    dU[:, 0] = dU[:, -1] = 0.0
    dU_err = dphi_err = None
    if estimate:
        fine, zf = _estimate_level(params, sol)
        dUf, dphif = profile_derivatives(
            fine, collocation_derivatives(fine, zf, params, names), y, y_face
        )
        dU_err = np.max(np.abs(dU - dUf), axis=1)
        dphi_err = np.max(np.abs(dphi - dphif), axis=1)
    return CollocationSensitivity(
        params, n, names, U, phi, dU, dphi, dU_err, dphi_err, sol, dz
    )
