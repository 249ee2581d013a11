"""Steady boundary-value solver: the project's accuracy reference.

The fully developed flow solves (see ``docs/model.md``)::

    d(tau)/dy + phi G sin(alpha) = 0,     d(Tyy)/dy - phi G cos(alpha) = 0,
    U(-1) = U(1) = 0,                     (1/2) * integral of phi over [-1, 1] = N.

As a first-order system in z = [U, U', phi, Q] with Q(y) = integral of phi from -1
to y, the two balances are a 2x2 linear system for (U'', phi') whose determinant
never vanishes for 2 M1 + M2 >= 0. The mean constraint becomes the two boundary
conditions Q(-1) = 0, Q(1) = 2 N, so no unknown parameter is needed. The system
is handed to :func:`scipy.integrate.solve_bvp` (4th-order collocation, the Python
counterpart of the paper's bvp4c) with the exact Jacobian built from the
constitutive derivatives of :mod:`granpde.core.model`.

Hard cases (S in the thousands, strong normal stresses, steep compaction) are
reached by continuation from easier parameters, transparently to the caller.
"""

from __future__ import annotations

import contextvars
import functools
import math
import time
import warnings
from collections.abc import Sequence

import numba
import numpy as np
import xarray as xr
from scipy.integrate import solve_bvp

from ..core import model
from ..core.errors import NO_STEADY_SOLUTION, NODE_LIMIT, PHI_OUTSIDE, NumericalError
from ..core.params import Params, caller_stacklevel, check_physical
from ..io.netcdf import derived_fields, param_attrs, var_attrs
from ..settings.specs import SteadySettings
from .collocation import (
    COLD_MESH,
    CollocationError,
    Mesh,
    PiecewiseChebyshev,
    Problem,
    make_problem,
    newton,
    solve_z,
)
from .homotopy import easy_params, interpolate_params

__all__ = [
    "solve_steady",
    "make_first_order_system",
    "SteadyStateError",
    "SteadyInterpolant",
    "resample_steady",
    "make_profile_dataset",
    "STATUS_OUTCOMES",
    "ToleranceWarning",
]


class ToleranceWarning(UserWarning):
    """A collocation result whose error estimate stays above ``tol``: Newton's
    corrections stalled at round-off amplified by the conditioning and the
    estimate stopped falling (``docs/steady.md``). The result and its honest
    ``attrs["error_estimate"]`` are returned."""


#: mesh of the first guess; fine enough for the base case to converge directly
_GUESS_NODES = 41


#: status codes of a failed solve, as in scipy's ``BVPResult.status``
STATUS_NODE_LIMIT = 1  # the mesh would need more than max_nodes
STATUS_SINGULAR = 2  # singular Jacobian in the Newton iteration
STATUS_BC = 3  # the boundary conditions could not be met to tolerance
STATUS_NONFINITE = 4  # the iterate became non-finite (granpde's own code)
#: the continuation failed after phi had left [0, 1] along it (collocation)
STATUS_UNPHYSICAL = 5
#: the outcome (:data:`granpde.core.errors.OUTCOMES`) of each status code
STATUS_OUTCOMES = {
    STATUS_NODE_LIMIT: NODE_LIMIT,
    STATUS_SINGULAR: NO_STEADY_SOLUTION,
    STATUS_BC: NO_STEADY_SOLUTION,
    STATUS_NONFINITE: NO_STEADY_SOLUTION,
    STATUS_UNPHYSICAL: PHI_OUTSIDE,
}

#: perf_counter time at which a solve_bvp run of the last resort is stopped
#: (None: no budget); read by the right-hand side, which solve_bvp calls often
_DEADLINE: contextvars.ContextVar[float | None] = contextvars.ContextVar(
    "_DEADLINE", default=None
)


class _OutOfTime(Exception):
    """The budget of the last resort (SteadySettings.fallback_time) ran out."""


def _check_deadline() -> None:
    deadline = _DEADLINE.get()
    if deadline is not None and time.perf_counter() > deadline:
        raise _OutOfTime


class SteadyStateError(NumericalError):
    """The steady boundary-value problem could not be solved.

    Attributes:
        params: the parameters of the failed solve.
        reason: scipy's message or the continuation's failure.
        status: why, as a code: 1 node limit, 2 singular Jacobian, 3 boundary
            conditions not met (scipy's ``BVPResult.status``; also the
            collocation's last resort out of its ``fallback_time``), 4
            non-finite iterate, 5 the continuation stopped after phi had left
            [0, 1] along it (collocation's early stop).
        nodes: mesh size of the last attempt.
        continuation_steps: solves of the continuation (0 if none was tried).
        outcome: the status as an outcome (:data:`STATUS_OUTCOMES`):
            ``"node limit"``, ``"no steady solution"`` or (status 5)
            ``"phi leaves [0, 1]"``.
    """

    def __init__(
        self,
        params: Params,
        reason: str,
        status: int = STATUS_SINGULAR,
        nodes: int = 0,
        continuation_steps: int = 0,
    ):
        self.params = params
        self.reason = reason
        self.status = int(status)
        self.nodes = int(nodes)
        self.continuation_steps = int(continuation_steps)
        if self.status not in STATUS_OUTCOMES:
            msg = (
                f"SteadyStateError status {self.status} unknown; "
                f"allowed: {sorted(STATUS_OUTCOMES)}"
            )
            raise ValueError(msg)
        self.outcome = STATUS_OUTCOMES[self.status]
        super().__init__(f"solve_steady did not converge for {params!r}: {reason}")


def _coefficients(p: Params) -> tuple[float, ...]:
    return (p.B31, p.B32, p.k, p.Bp, p.Br, p.c_normal, p.S, p.phi_c, p.g_x, p.g_y)


def _bc(za, zb, N):
    return np.array([za[0], zb[0], za[3], zb[3] - 2.0 * N])


def _bc_jac(za, zb):
    ja = np.zeros((4, 4))
    jb = np.zeros((4, 4))
    ja[0, 0] = jb[1, 0] = ja[2, 3] = jb[3, 3] = 1.0
    return ja, jb


def _first_guess(p: Params) -> tuple[np.ndarray, np.ndarray]:
    """Uniform phi = N and the Newtonian-like velocity it implies."""
    y = np.linspace(-1.0, 1.0, _GUESS_NODES)
    mu = 2 * (p.N + p.N**2) * (p.B31 + p.B32)
    U = p.N * p.g_x * (1 - y**2) / (2 * mu)
    z = np.array([U, -p.N * p.g_x * y / mu, np.full_like(y, p.N), p.N * (y + 1)])
    return y, z


@numba.njit(cache=True, error_model="numpy")
def _scaled_system(z, coef, scale, f, jac, want_jac):
    """Compiled right-hand side (and Jacobian) in the scaled state.

    The state is [U/s, U'/s, phi, Q] with s a velocity scale, so that all four
    components are of order one and ``solve_bvp``'s tolerance means the same
    relative accuracy for slow and fast flows. The balances, a 2x2 linear
    system A [U'', phi'] = [-phi g_x, phi g_y] with A the stress derivatives,
    are solved in closed form; the Jacobian follows from
    d[x]/dv = A^-1 (d[rhs]/dv - dA/dv x) for v in (U', phi).
    """
    B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = coef
    for i in range(z.shape[1]):
        w = scale * z[1, i]
        phi = z[2, i]
        t = model.tau_derivs(w, phi, B31, B32, k)
        T = model.Tyy_derivs(w, phi, Bp, Br, c, S, phi_c)
        a, b, cc, d = t[1], t[2], T[1], T[2]
        det = a * d - b * cc
        rx, ry = -phi * gx, phi * gy
        dw = (d * rx - b * ry) / det
        dphi = (a * ry - cc * rx) / det
        f[0, i] = z[1, i]
        f[1, i] = dw / scale
        f[2, i] = dphi
        f[3, i] = phi
        if want_jac:
            rw0 = -(t[3] * dw + t[4] * dphi)
            rw1 = -(T[3] * dw + T[4] * dphi)
            rp0 = -gx - (t[4] * dw + t[5] * dphi)
            rp1 = gy - (T[4] * dw + T[5] * dphi)
            jac[0, 1, i] = 1.0
            jac[3, 2, i] = 1.0
            jac[1, 1, i] = (d * rw0 - b * rw1) / det
            jac[2, 1, i] = scale * (a * rw1 - cc * rw0) / det
            jac[1, 2, i] = (d * rp0 - b * rp1) / det / scale
            jac[2, 2, i] = (a * rp1 - cc * rp0) / det


_NO_JAC = np.zeros((4, 4, 1))


class _Solution:
    """A ``solve_bvp`` result mapped back from the scaled state."""

    def __init__(self, sol, scale: float):
        self.status, self.message = sol.status, sol.message
        self.rms_residuals = sol.rms_residuals
        self.x = sol.x
        self._sol, self._unscale = sol.sol, np.array([scale, scale, 1.0, 1.0])[:, None]
        self.y = sol.y * self._unscale
        self.yp = sol.yp * self._unscale

    def sol(self, x, nu=0):
        return self._sol(x, nu) * self._unscale


def _guess_from(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """First guess [U, U', phi, Q] on the mesh of a previous steady result."""
    try:
        spline = SteadyInterpolant(ds)
    except ValueError as err:
        msg = f"initial must be a solve_steady Dataset: {err}"
        raise ValueError(msg) from err
    return spline.y, np.array(
        [ds["U"].values, ds["dU_dy"].values, ds["phi"].values, spline.Q()]
    )


def make_first_order_system(p: Params, scale: float = 1.0):
    """The steady balances as the first-order system handed to ``solve_bvp``.

    The state is z = [U/s, U'/s, phi, Q] with s = ``scale`` a velocity scale
    (the ``bvp`` method takes max |U| of its first guess), so that all four
    components are of order one; Q is the integral of phi from -1. The
    system is autonomous: ``y`` is not used.

    Args:
        p: the parameters.
        scale: the velocity scale s (> 0).

    Returns:
        ``fun(y, z)``, the derivative dz/dy, and ``jac(y, z)``, its exact
        Jacobian d(dz/dy)/dz of shape (4, 4, m), for states z of shape (4, m)
        (compiled; the constitutive derivatives of :mod:`granpde.core.model`).
    """
    coef = np.array(_coefficients(p))
    scale = float(scale)

    def fun(y, z):
        _check_deadline()
        f = np.empty_like(z)
        _scaled_system(z, coef, scale, f, _NO_JAC, False)
        return f

    def jac(y, z):
        f = np.empty_like(z)
        J = np.zeros((4, 4, z.shape[1]))
        _scaled_system(z, coef, scale, f, J, True)
        return J

    return fun, jac


def _solve_once(p, y0, z0, tol, max_nodes):
    z0 = np.ascontiguousarray(z0, dtype=float)
    scale = float(np.max(np.abs(z0[0])))
    scale = scale if scale > 0 else 1.0
    zs = z0 / np.array([scale, scale, 1.0, 1.0])[:, None]
    fun, fun_jac = make_first_order_system(p, scale)

    with np.errstate(all="ignore"):
        sol = solve_bvp(
            fun,
            lambda za, zb: _bc(za, zb, p.N),
            y0,
            zs,
            fun_jac=fun_jac,
            bc_jac=lambda za, zb: _bc_jac(za, zb),
            tol=tol,
            max_nodes=max_nodes,
        )
    return _Solution(sol, scale)


#: nodes of a re-distributed mesh, and the mesh size a single solve may reach
#: before it is re-meshed
_REMESH_NODES = 1500
_STAGE_NODES = 10_000


def _remesh(sol, max_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """A new mesh equidistributing the curvature of phi and U, with the solution.

    ``solve_bvp`` only ever adds nodes. When the solution's features move during
    the Newton iteration (a compaction front settling into place), nodes pile up
    where the front used to be, and steep cases (S = 3000) end with 170,000
    nodes. Re-solving from this mesh, built from the current iterate, needs about
    2,000.
    """
    x = np.union1d(sol.x, np.linspace(-1.0, 1.0, 4001))
    dz = sol.sol(x, 1)
    umax = max(float(np.max(np.abs(sol.y[0]))), 1e-300)
    d2phi = np.gradient(dz[2], x)
    d2U = np.gradient(dz[0], x) / umax
    monitor = 1.0 + np.abs(d2phi) ** 0.25 + np.abs(d2U) ** 0.25
    monitor = np.where(np.isfinite(monitor), monitor, 1.0)
    cum = np.concatenate(
        [[0.0], np.cumsum(0.5 * (monitor[1:] + monitor[:-1]) * np.diff(x))]
    )
    # half the budget at most, so that solve_bvp can still refine
    n_nodes = max(min(_REMESH_NODES, max_nodes // 2), _GUESS_NODES)
    xn = np.unique(np.interp(np.linspace(0.0, cum[-1], n_nodes), cum, x))
    xn[0], xn[-1] = -1.0, 1.0
    return xn, sol.sol(xn)


def _solve_remeshed(p, y0, z0, tol, max_nodes, *, full: bool = False):
    """Solve, re-meshing from the last iterate whenever the mesh grows too large.

    Each attempt may grow the mesh to ``_STAGE_NODES``; with ``full`` a last
    attempt may use all of ``max_nodes`` (expensive: kept for the final solve).
    """
    budget = min(max_nodes, _STAGE_NODES)
    sol = _solve_once(p, y0, z0, tol, budget)
    for _ in range(3):
        if _ok(sol) or sol.status != 1 or not np.all(np.isfinite(sol.y)):
            break
        sol = _solve_once(p, *_remesh(sol, budget), tol, budget)
    if full and not _ok(sol) and budget < max_nodes and np.all(np.isfinite(sol.y)):
        sol = _solve_once(p, *_remesh(sol, max_nodes), tol, max_nodes)
    return sol


def _ok(sol) -> bool:
    return sol.status == 0 and bool(np.all(np.isfinite(sol.y)))


def _continue(p, tol, max_nodes, min_step=1 / 64, max_steps=24):
    """Solve ``p`` by continuation from :func:`_easy_params`; returns (sol, steps).

    Gives up after ``max_steps`` solves or when the step falls below ``min_step``:
    each failed solve near the node limit is expensive.
    """
    easy = easy_params(p)
    if easy == p:
        return None, 0
    sol = _solve_remeshed(easy, *_first_guess(easy), max(tol, 1e-4), max_nodes)
    if not _ok(sol):
        return None, 0
    s, step, steps = 0.0, 0.25, 1
    while s < 1.0:
        s_try = min(1.0, s + step)
        trial = interpolate_params(easy, p, s_try)
        # continuation steps are solved loosely (1e-4); the target is refined below
        big = sol.x.size > 2 * _REMESH_NODES
        start = _remesh(sol, max_nodes) if big else (sol.x, sol.y)
        new = _solve_remeshed(trial, *start, max(tol, 1e-4), max_nodes)
        steps += 1
        if steps > max_steps:
            return None, steps
        if _ok(new):
            s, sol, step = s_try, new, min(2 * step, 1.0)
        else:
            step /= 2
            # a step clipped at the target fails again (solve_bvp is
            # deterministic): halve until the trial point moves
            while s + step >= 1.0 and step >= min_step:
                step /= 2
            if step < min_step:
                return None, steps
    return sol, steps


def _check_points(y) -> np.ndarray | None:
    """Validate the requested output points before any work is done."""
    if y is None:
        return None
    try:
        yy = np.asarray(y, dtype=float)
    except (TypeError, ValueError) as err:
        msg = f"y={y!r} must be an increasing 1D array of numbers in [-1, 1]"
        raise ValueError(msg) from err
    if yy.ndim != 1 or yy.size == 0:
        msg = (
            f"y must be a non-empty 1D array of points in [-1, 1], got shape {yy.shape}"
        )
        raise ValueError(msg)
    if not np.all(np.isfinite(yy)):
        msg = f"y must be finite, got {yy[~np.isfinite(yy)][0]!r} among its values"
        raise ValueError(msg)
    if yy.min() < -1 or yy.max() > 1:
        bad = yy[(yy < -1) | (yy > 1)][0]
        msg = f"y={bad:g} is outside [-1, 1]: points must lie between the plates"
        raise ValueError(msg)
    if np.any(np.diff(yy) <= 0):
        msg = "y must be strictly increasing"
        raise ValueError(msg)
    return yy


def _solve(p: Params, s: SteadySettings, initial: xr.Dataset | None):
    """The converged ``solve_bvp`` solution and the continuation steps taken.

    Raises:
        SteadyStateError: with scipy's status code (or 4 for a non-finite
            iterate), the mesh size and the continuation steps.
    """
    sol = None
    if initial is not None:
        sol = _solve_remeshed(p, *_guess_from(initial), s.tol, s.max_nodes)
    if sol is None or not _ok(sol):
        sol = _solve_remeshed(p, *_first_guess(p), s.tol, s.max_nodes)
    direct = sol
    steps = 0
    if not _ok(sol) and s.continuation:
        cont, steps = _continue(p, s.tol, s.max_nodes)
        if cont is not None:
            start = _remesh(cont, s.max_nodes)
            sol = _solve_remeshed(p, *start, s.tol, s.max_nodes, full=True)
    if not _ok(sol) and direct.status == 1 and np.all(np.isfinite(direct.y)):
        # last resort: the direct attempt with the whole node budget
        sol = _solve_once(p, *_remesh(direct, s.max_nodes), s.tol, s.max_nodes)
    if not _ok(sol):
        finite = bool(np.all(np.isfinite(sol.y)))
        status = sol.status if sol.status != 0 and finite else STATUS_NONFINITE
        reason = f"{sol.message} (status {status}, {sol.x.size} nodes"
        if not finite:
            reason = f"non-finite iterate (status {status}, {sol.x.size} nodes"
        if steps:
            reason += f", after {steps} continuation steps"
        reason += ")"
        raise SteadyStateError(p, reason, status, sol.x.size, steps)
    return sol, steps


def solve_steady(
    params: Params | None = None,
    settings: SteadySettings | None = None,
    *,
    y: Sequence[float] | np.ndarray | None = None,
    initial: xr.Dataset | None = None,
    **overrides,
) -> xr.Dataset:
    """Solve the steady fully developed flow.

    Args:
        params: the dimensionless parameters (default: the figures' base case).
        settings: solver settings (default :class:`SteadySettings`); the
            keywords ``tol``, ``max_nodes`` and ``continuation`` override its
            fields. With ``method="collocation"`` (the default) ``tol``
            (default 1e-10) bounds the error max(|U - U*| / max|U*|,
            |phi - phi*|), estimated in ``attrs["error_estimate"]`` (the
            difference to degree + 4 plus the round-off part); a tol below
            what round-off allows is a :class:`ToleranceWarning` with the
            estimate reached. With ``method="bvp"`` it is ``solve_bvp``'s
            tolerance (default 1e-7) on the relative collocation residual of
            the scaled state [U/s, U'/s, phi, Q] (s a velocity scale), the
            same relative accuracy for slow and fast flows: at 1e-7 the max
            error is below 1e-8 in U/max(U) and in phi on the paper's figure
            cases.
        y: points in [-1, 1] at which to report the profiles (default: the
            solver's own mesh), evaluated with the solver's C1 interpolant.
        initial: a previous :func:`solve_steady` result (e.g. a neighbouring
            member of a sweep) used as first guess and first mesh; faster when
            the parameters are close. Falls back to the default start if it
            does not converge.
        **overrides: fields of :class:`SteadySettings`.

    Returns:
        Dataset on coordinate ``y`` with ``U``, ``phi``, ``dU_dy``, ``dphi_dy``,
        ``viscosity``, ``tau``, ``Tyy``, ``N1``, ``N2``, ``h`` and every
        parameter, the solver settings and diagnostics in ``attrs``.

    Raises:
        SteadyStateError: no converged solution (``err.status`` says why);
            nothing is returned.
        SettingsError: a bad setting (a ``ValueError``).
        ValueError: bad ``y``, checked before solving.
    """
    p = Params.or_default(params)
    s = SteadySettings.resolve(settings, "solve_steady", **overrides)
    yy = _check_points(y)

    if s.method == "collocation":
        return _solve_collocation(p, s, yy, initial)
    start = time.perf_counter()
    sol, steps = _solve(p, s, initial)
    elapsed = time.perf_counter() - start
    if yy is None:
        yy, z, dz = sol.x, sol.y, sol.yp
    else:
        z, dz = sol.sol(yy), sol.sol(yy, 1)
    diagnostics = {
        "solver": "scipy.integrate.solve_bvp",
        **s.attrs(),
        "nodes": int(sol.x.size),
        "max_residual": float(np.max(sol.rms_residuals)),
        "continuation_steps": steps,
        "converged": 1,
        "wall_time": elapsed,
    }
    ds = make_profile_dataset(p, yy, z[0], z[2], dz[0], dz[2], diagnostics)
    ds.attrs["status"] = check_physical(sol.y[2], "solve_steady")
    return ds


#: attributes that describe the collocation mesh of a result on its own nodes
MESH_ATTRS = ("element_edges", "degree")


#: tolerances of the solve_bvp first guesses of the last resort, loosest first
_BVP_GUESS_TOLS = (1e-4, 1e-6)


def _bvp_first_guess(
    params: Params, stats, degree: int, max_nodes: int, *, budget: float = math.inf
):
    """A first guess from ``method="bvp"`` at a loose tolerance, then the mesh
    fitted to it, within ``budget`` seconds (``SteadySettings.fallback_time``:
    a CollocationError with status 3 when it runs out). Exponentially dilute
    layers (G = 10 with small N) defeat the damped Newton iteration from the
    uniform start; solve_bvp's continuation and re-meshing reach them, and its
    coarse answer is well inside Newton's region of convergence. Where it is
    not (a packed front beside a dilute layer: S = 1000, 2M1 + M2 = 100,
    alpha = 90, G = 10, N = 0.4, Br = -1000, k = 1000 needs 1e-6), a tighter
    answer is tried."""
    failure, ds = None, None
    token = _DEADLINE.set(time.perf_counter() + budget if budget < math.inf else None)
    try:
        for tol in _BVP_GUESS_TOLS:
            try:
                # the tighter answer refines the looser one (no second
                # continuation)
                ds = solve_steady(
                    params,
                    SteadySettings(method="bvp", tol=tol, max_nodes=max_nodes),
                    initial=ds,
                )
            except SteadyStateError as err:
                msg = f"no first guess: solve_bvp failed too ({err.reason})"
                raise CollocationError(msg, err.status) from None
            except _OutOfTime:
                msg = (
                    f"no first guess: solve_bvp stopped at the budget "
                    f"fallback_time={budget:g} s"
                )
                raise CollocationError(msg, STATUS_BC) from None
            out = _collocation_from_bvp(params, stats, degree, ds)
            if isinstance(out, CollocationError):
                failure = out
                continue
            return out
    finally:
        _DEADLINE.reset(token)
    raise failure


def _collocation_from_bvp(params: Params, stats, degree: int, ds):
    """(problem, z) by Newton from a solve_bvp result on the mesh fitted to
    it, or the CollocationError of that Newton iteration."""
    stats["bvp_guess"] = stats.get("bvp_guess", 0) + 1
    # elements of about `degree` of solve_bvp's nodes: its mesh
    # equidistributes the curvature, which resolves the dilute layers the
    # features miss
    y = ds["y"].values
    step = max(1, degree // 2)
    edges = np.unique(np.concatenate([y[::step], [1.0]]))
    old, zo = collocation_start(ds, Mesh(edges, degree))
    problem = make_problem(params, old.mesh)
    try:
        z = newton(problem, zo, params, stats=stats)
    except CollocationError as err:
        return err
    stats["levels"] = stats.get("levels", 0) + 1
    return problem, z


def collocation_start(ds, mesh: Mesh | None = None) -> tuple[Problem, np.ndarray]:
    """(problem, z) of a previous :func:`granpde.solve_steady` result, a warm
    start: on ``mesh`` if given, else on its own mesh for a collocation result
    on its nodes, else on a uniform mesh through the result's interpolant.

    Raises:
        ValueError: ``ds`` is not a steady result.
    """
    spline = SteadyInterpolant(ds)
    p = Params.from_attrs(ds.attrs)
    if mesh is not None:
        w = spline.U.derivative()(mesh.nodes)
        phi = spline.phi(mesh.nodes)
    elif "element_edges" in ds.attrs:
        mesh = Mesh(
            np.atleast_1d(np.asarray(ds.attrs["element_edges"])),
            int(ds.attrs["degree"]),
        )
        w, phi = ds["dU_dy"].values, ds["phi"].values
    else:
        mesh = Mesh(
            np.linspace(-1.0, 1.0, COLD_MESH[0] + 1),
            COLD_MESH[1],
        )
        w = spline.U.derivative()(mesh.nodes)
        phi = spline.phi(mesh.nodes)
    Q = spline.phi.antiderivative()(mesh.nodes)
    R = (Q[-1] - Q) * (2.0 * p.N / (Q[-1] - Q[0]))  # R(-1) = 2N exactly
    c1 = float(model.tau(w[-1], phi[-1], p.B31, p.B32, p.k))
    c2 = float(model.Tyy(w[-1], phi[-1], p.Bp, p.Br, p.c_normal, p.S, p.phi_c))
    problem = make_problem(p, mesh)
    return problem, np.concatenate([R, w, np.maximum(phi, 1e-300), [c1, c2]])


def _solve_collocation(p: Params, s: SteadySettings, y, initial) -> xr.Dataset:
    """:func:`solve_steady` by spectral-element collocation
    (:mod:`granpde.steady.collocation`)."""
    start = time.perf_counter()
    warm = None
    if initial is not None:
        try:
            warm = collocation_start(initial)
        except ValueError as err:
            msg = f"initial must be a solve_steady Dataset: {err}"
            raise ValueError(msg) from err
    try:
        last_resort = functools.partial(_bvp_first_guess, budget=s.fallback_time)
        sol = solve_z(p, s, initial=warm, first_guess=last_resort)
    except CollocationError as err:
        reason = f"{err} (status {err.status}, {err.nodes} nodes"
        if err.continuation_steps:
            reason += f", after {err.continuation_steps} continuation steps"
        raise SteadyStateError(
            p, reason + ")", err.status, err.nodes, err.continuation_steps
        ) from None
    elapsed = time.perf_counter() - start
    problem, z = sol.problem, sol.z
    mesh = problem.mesh
    nodes = problem.interpolant(z)
    diagnostics = {
        "solver": "granpde.steady.collocation (spectral elements, Newton)",
        **s.attrs(),
        "nodes": int(mesh.size),
        "elements": int(mesh.elements),
        "max_residual": float(np.max(np.abs(problem.residual(z)))),
        "error_estimate": float(sol.error_estimate),
        "newton_iterations": int(sol.newton_iterations),
        "continuation_steps": int(sol.continuation_steps),
        "converged": 1,
        "wall_time": elapsed,
    }
    if y is None:
        y = mesh.nodes
        values = nodes
        diagnostics.update(element_edges=mesh.edges.copy(), degree=int(mesh.degree))
    else:
        v = mesh.evaluate(
            np.vstack([nodes[k] for k in ("U", "dU_dy", "phi", "dphi_dy")]), y
        )
        values = dict(zip(("U", "dU_dy", "phi", "dphi_dy"), v, strict=True))
    ds = make_profile_dataset(
        p,
        y,
        values["U"],
        values["phi"],
        values["dU_dy"],
        values["dphi_dy"],
        diagnostics,
    )
    ds.attrs["status"] = check_physical(nodes["phi"], "solve_steady")
    if not sol.reached:
        msg = (
            f"solve_steady: tol={s.tol:g} not reached: the error estimate "
            f"stops at {sol.error_estimate:.1e}, what round-off allows here "
            "(round-off amplified by the conditioning of the Newton system; "
            "docs/steady.md)"
        )
        warnings.warn(msg, ToleranceWarning, stacklevel=caller_stacklevel())
    return ds


def make_profile_dataset(
    p: Params,
    y: np.ndarray,
    U: np.ndarray,
    phi: np.ndarray,
    dU_dy: np.ndarray,
    dphi_dy: np.ndarray | None,
    settings: dict,
) -> xr.Dataset:
    """Profiles and derived fields on one coordinate ``y`` as a CF-style Dataset."""
    data = {"U": U, "phi": phi, "dU_dy": dU_dy}
    if dphi_dy is not None:
        data["dphi_dy"] = dphi_dy
    data.update(derived_fields(p, dU_dy, phi))
    ds = xr.Dataset(
        {
            name: ("y", np.asarray(v, dtype=float), var_attrs(name))
            for name, v in data.items()
        },
        coords={"y": ("y", np.asarray(y, dtype=float), var_attrs("y"))},
    )
    ds.attrs.update(param_attrs(p))
    ds.attrs.update(settings)
    ds.attrs.setdefault("status", "converged" if settings.get("converged") else "")
    return ds


class SteadyInterpolant:
    """The steady solver's own interpolant of a :func:`solve_steady` result.

    ``solve_bvp``'s solution is the cubic Hermite spline through the nodes with
    the node values and slopes, so evaluating these splines reproduces the
    solver's interpolant without solving again. A collocation result on its
    own nodes (with ``attrs["element_edges"]``) is rebuilt as its piecewise
    polynomials of ``attrs["degree"]`` (exact to round-off); a result
    resampled at other points is treated as a cubic Hermite spline. The one
    place that rebuilds it (resampling, comparisons, peaks, means, warm
    starts).

    Args:
        ds: a :func:`solve_steady` Dataset (with ``dU_dy`` and ``dphi_dy``).

    Raises:
        ValueError: ``ds`` lacks one of U, phi, dU_dy, dphi_dy on ``y``.
    """

    def __init__(self, ds: xr.Dataset):
        from scipy.interpolate import CubicHermiteSpline

        for name in ("U", "dU_dy", "phi", "dphi_dy"):
            if name not in ds or ds[name].dims != ("y",):
                msg = f"a solve_steady Dataset with {name}(y) is needed"
                raise ValueError(msg)
        self.dataset = ds
        self.y = ds["y"].values
        if "element_edges" in ds.attrs:
            # a collocation result on its own nodes: its piecewise polynomials
            edges = np.atleast_1d(np.asarray(ds.attrs["element_edges"], dtype=float))
            degree = int(ds.attrs["degree"])
            self.U = PiecewiseChebyshev.from_nodes(edges, degree, ds["U"].values)
            self.phi = PiecewiseChebyshev.from_nodes(edges, degree, ds["phi"].values)
            return
        self.U = CubicHermiteSpline(self.y, ds["U"].values, ds["dU_dy"].values)
        self.phi = CubicHermiteSpline(self.y, ds["phi"].values, ds["dphi_dy"].values)

    def peak_U(self) -> tuple[float, float]:
        """Peak velocity and its position (roots of U', not a grid point)."""
        roots = self.U.derivative().roots(extrapolate=False)
        # an identically flat piece (U = 0 at alpha = 0) has NaN "roots"
        candidates = np.concatenate([roots[np.isfinite(roots)], self.y])
        i = int(np.argmax(self.U(candidates)))
        return float(self.U(candidates[i])), float(candidates[i])

    def mean_phi(self) -> float:
        """(1/2) * integral of phi over [-1, 1], exact for the cubic pieces."""
        return float(self.phi.integrate(-1.0, 1.0) / 2)

    def Q(self) -> np.ndarray:
        """Q(y) = integral of phi from -1 to y, at the nodes."""
        return self.phi.antiderivative()(self.y)

    def resample(self, y: np.ndarray) -> xr.Dataset:
        """The result evaluated at the points ``y`` (the same as
        ``solve_steady(params, y=...)``)."""
        y = np.asarray(y, dtype=float)
        p = Params.from_attrs(self.dataset.attrs)
        # the mesh attributes describe the nodes only, not other points
        drop = _param_attr_names() | set(MESH_ATTRS)
        settings = {k: v for k, v in self.dataset.attrs.items() if k not in drop}
        U, phi = self.U, self.phi
        return make_profile_dataset(
            p, y, U(y), phi(y), U.derivative()(y), phi.derivative()(y), settings
        )


def _param_attr_names() -> set[str]:
    return set(param_attrs(Params()))


def resample_steady(ds: xr.Dataset, y: np.ndarray) -> xr.Dataset:
    """A steady result evaluated at other points ``y`` in [-1, 1]
    (:meth:`SteadyInterpolant.resample`)."""
    return SteadyInterpolant(ds).resample(y)
