"""The ``bvp`` steady method: scipy's ``solve_bvp``, the project's accuracy reference.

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
import time

import numba
import numpy as np
import xarray as xr
from scipy.integrate import solve_bvp

from ..core import model
from ..core.errors import STATUS_NONFINITE, SteadyStateError
from ..core.model import I_GX, I_GY
from ..core.params import Params, check_physical
from ..settings.steady import SteadySettings
from .homotopy import easy_params, follow
from .result import SteadyInterpolant, make_profile_dataset

__all__ = ["make_first_order_system", "solve_bvp_steady"]

#: mesh of the first guess; fine enough for the base case to converge directly
_GUESS_NODES = 41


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
    B31, B32, k, Bp, Br, c, S, phi_c = model.material(coef)
    gx, gy = coef[I_GX], coef[I_GY]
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
    coef = model.coefficients(p)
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
    """Solve ``p`` by continuation from :func:`granpde.steady.homotopy.easy_params`
    (:func:`granpde.steady.homotopy.follow`); returns (sol, steps).

    Gives up after ``max_steps`` solves (the one at the easy parameters
    counted) or when the step falls below ``min_step``: each failed solve near
    the node limit is expensive.
    """
    easy = easy_params(p)
    if easy == p:
        return None, 0
    sol = _solve_remeshed(easy, *_first_guess(easy), max(tol, 1e-4), max_nodes)
    if not _ok(sol):
        return None, 0

    def attempt(trial: Params, sol):
        # continuation steps are solved loosely (1e-4); the target is refined
        # by the caller
        big = sol.x.size > 2 * _REMESH_NODES
        start = _remesh(sol, max_nodes) if big else (sol.x, sol.y)
        new = _solve_remeshed(trial, *start, max(tol, 1e-4), max_nodes)
        return new if _ok(new) else None

    path = follow(
        easy, p, sol, attempt, max_steps=max_steps, min_step=min_step, steps=1
    )
    return (path.state if path.reached else None), path.steps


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


def solve_bvp_steady(
    p: Params, s: SteadySettings, yy: np.ndarray | None, initial: xr.Dataset | None
) -> xr.Dataset:
    """:func:`granpde.solve_steady` with ``method="bvp"`` (checked arguments).

    Args:
        p: the parameters.
        s: the settings (method ``bvp``).
        yy: the checked output points (None: the solver's mesh).
        initial: a previous result, the first guess and first mesh.

    Raises:
        SteadyStateError: no converged solution.
    """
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
