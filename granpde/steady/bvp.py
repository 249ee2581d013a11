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

import contextlib
import contextvars
import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np
import xarray as xr
from scipy.integrate import solve_bvp

from ..core import model
from ..core.errors import (
    STATUS_BC,
    STATUS_NONFINITE,
    FallbackBudgetSpent,
    SteadyStateError,
)
from ..core.model import I_GX, I_GY
from ..core.params import Params, check_physical
from ..settings.steady import SteadySettings
from .homotopy import easy_params, follow
from .result import SteadyInterpolant, make_profile_dataset

__all__ = ["FallbackBudget", "budgeted", "make_first_order_system", "solve_bvp_steady"]

#: mesh of the first guess; fine enough for the base case to converge directly
_GUESS_NODES = 41


@dataclass
class FallbackBudget:
    """The budget of collocation's last resort (:func:`granpde.solve_steady`
    with ``method="collocation"``), the solve_bvp first guess: at most
    ``runs`` runs of ``solve_bvp`` (``SteadySettings.fallback_solves``,
    continuation steps and re-meshes included) and ``seconds`` of wall time
    (``SteadySettings.fallback_time``).

    Attributes:
        runs: the solve_bvp runs allowed.
        seconds: the wall time allowed (inf: no limit).
        used: the runs started so far.
    """

    runs: int
    seconds: float
    used: int = 0
    deadline: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if self.seconds < math.inf:
            self.deadline = time.perf_counter() + self.seconds


#: the budget of the last resort being run (None: no budget, as for
#: ``method="bvp"``); read by the right-hand side, which solve_bvp calls often
_BUDGET: contextvars.ContextVar[FallbackBudget | None] = contextvars.ContextVar(
    "_BUDGET", default=None
)


def _check_deadline() -> None:
    budget = _BUDGET.get()
    if budget is not None and budget.deadline is not None:
        if time.perf_counter() > budget.deadline:
            msg = f"fallback_time={budget.seconds:g} s"
            raise FallbackBudgetSpent(msg)


def _spend_run() -> None:
    """Count one solve_bvp run against the budget (before it starts)."""
    budget = _BUDGET.get()
    if budget is None:
        return
    if budget.used >= budget.runs:
        msg = f"fallback_solves={budget.runs} solve_bvp runs"
        raise FallbackBudgetSpent(msg)
    budget.used += 1


@contextlib.contextmanager
def budgeted(budget: FallbackBudget):
    """Run the solve_bvp calls inside the block within ``budget``
    (:class:`FallbackBudgetSpent` when it is spent)."""
    token = _BUDGET.set(budget)
    try:
        yield budget
    finally:
        _BUDGET.reset(token)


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
    _spend_run()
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


@dataclass(frozen=True)
class _Stages:
    """How a solve is re-meshed (:func:`_solve_remeshed`): a run may grow
    its mesh to ``nodes`` and is re-meshed ``remeshes`` times at most."""

    nodes: int
    remeshes: int


#: the stages of method="bvp"
_STAGES = _Stages(_STAGE_NODES, 3)
#: the stages of collocation's last resort: a run that hits the stage limit
#: is not converging there and is given up sooner, at half the nodes and
#: after one re-mesh. In the two last resorts of ``granpde stress`` and the
#: documented 1e-6 case no second re-mesh of a continuation step converged,
#: and a failed step cost a run grown to 6000-9000 nodes plus re-meshed runs
#: grown to about 4000 (1-3 s each at load 10); the steps that converge
#: after a re-mesh do so at 5000 as well. Measured with the one direct run
#: (_LAST_RESORT_DIRECT): the stress case S = 1000, 2M1 + M2 = 30,
#: alpha = 80, G = 10, N = 0.05, Br = -10, k = 1000 from 29 runs to 18
#: (still converged, 3105 nodes instead of 3745; 19.5 s to 7.9 s, medians of
#: 7 interleaved runs at load 5-9), the documented 1e-6 case from 11 runs
#: to 8
_LAST_RESORT_STAGES = _Stages(5000, 1)
#: the direct solve of the last resort: one run, not re-meshed
_LAST_RESORT_DIRECT = _Stages(5000, 0)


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


def _solve_remeshed(
    p, y0, z0, tol, max_nodes, *, full: bool = False, stages: _Stages = _STAGES
):
    """Solve, re-meshing from the last iterate whenever the mesh grows too large.

    Each attempt may grow the mesh to ``stages.nodes`` (``stages.remeshes``
    times at most); with ``full`` a last attempt may use all of
    ``max_nodes`` (expensive: kept for the final solve).
    """
    budget = min(max_nodes, stages.nodes)
    sol = _solve_once(p, y0, z0, tol, budget)
    for _ in range(stages.remeshes):
        if _ok(sol) or sol.status != 1 or not np.all(np.isfinite(sol.y)):
            break
        sol = _solve_once(p, *_remesh(sol, budget), tol, budget)
    if full and not _ok(sol) and budget < max_nodes and np.all(np.isfinite(sol.y)):
        sol = _solve_once(p, *_remesh(sol, max_nodes), tol, max_nodes)
    return sol


def _ok(sol) -> bool:
    return sol.status == 0 and bool(np.all(np.isfinite(sol.y)))


#: the continuation's step limits (:func:`_continue`): at most this many
#: solves (the one at the easy parameters counted), none shorter than this
_CONTINUATION_STEPS = 24
_CONTINUATION_MIN_STEP = 1 / 64


def _continue(p, tol, max_nodes, *, stages: _Stages = _STAGES, start=None):
    """Solve ``p`` by continuation from :func:`granpde.steady.homotopy.easy_params`
    (:func:`granpde.steady.homotopy.follow`), or from ``start``; returns
    (sol, steps).

    Gives up after ``_CONTINUATION_STEPS`` solves (the one at the easy
    parameters counted) or when the step falls below
    ``_CONTINUATION_MIN_STEP``: each failed solve near the node limit is
    expensive. ``stages``: as in :func:`_solve_remeshed`. ``start``:
    (params, y, z) a solution [U, U', phi, Q] on nodes y at parameters on
    the homotopy path to ``p`` (where collocation's continuation stopped),
    solved first and followed to ``p``; the rest of the path is the same
    path (linear, or linear in log, in each parameter).
    """
    if start is None:
        easy = easy_params(p)
        if easy == p:
            return None, 0
        guess = _first_guess(easy)
    else:
        easy, *guess = start
    sol = _solve_remeshed(easy, *guess, max(tol, 1e-4), max_nodes, stages=stages)
    if not _ok(sol):
        return None, 0

    def attempt(trial: Params, sol):
        # continuation steps are solved loosely (1e-4); the target is refined
        # by the caller
        big = sol.x.size > 2 * _REMESH_NODES
        start = _remesh(sol, max_nodes) if big else (sol.x, sol.y)
        new = _solve_remeshed(trial, *start, max(tol, 1e-4), max_nodes, stages=stages)
        return new if _ok(new) else None

    path = follow(
        easy,
        p,
        sol,
        attempt,
        max_steps=_CONTINUATION_STEPS,
        min_step=_CONTINUATION_MIN_STEP,
        steps=1,
        first_step=0.25 if start is None else _RESUMED_FIRST_STEP,
    )
    return (path.state if path.reached else None), path.steps


#: the first step of a continuation resumed where collocation's stopped
#: (:func:`_continue` with ``start``): the whole rest of the path
_RESUMED_FIRST_STEP = 1.0


def _solve(
    p: Params,
    s: SteadySettings,
    initial: xr.Dataset | None,
    last_resort: bool,
    resume=None,
):
    """The converged ``solve_bvp`` solution and the continuation steps taken.

    ``initial`` first; then the direct solve from the uniform guess, the
    continuation, and the direct solve with the whole node budget. As
    collocation's ``last_resort`` (:func:`solve_bvp_steady`) the direct
    solve is one run (``_LAST_RESORT_DIRECT``) and the one with the whole
    node budget is left out, a failed ``initial`` ends the solve, runs are
    re-meshed sooner and once (``_LAST_RESORT_STAGES``), the continuation
    runs only with ``s.continuation``, and with ``resume`` only the
    continuation resumed there is tried (:func:`_continued`).

    Raises:
        SteadyStateError: with scipy's status code (or 4 for a non-finite
            iterate), the mesh size and the continuation steps.
    """
    stages = _LAST_RESORT_STAGES if last_resort else _STAGES
    sol = None
    if initial is not None:
        sol = _solve_remeshed(
            p, *_guess_from(initial), s.tol, s.max_nodes, stages=stages
        )
    steps = 0
    if last_resort:
        # after a first guess's refinement (sol) nothing: the continuation
        # would only repeat the path that found it
        if resume is not None:
            # the continuation resumed where collocation's stopped, alone:
            # where it fails, the caller falls back to the rest
            sol, steps = _continued(p, s, stages, start=resume)
        elif sol is None:
            # one run of the direct solve, not re-meshed: where it converges it
            # is the cheapest guess (S = 3000, 2M1 + M2 = 30, alpha = 90, G = 10,
            # N = 0.05, Br = -1000, k = 1000: one run, 2161 nodes; from the
            # continuation instead the estimate was 2.7e-8, not 4.6e-9), where it
            # does not it is the most expensive part (re-meshed three times at
            # 10000 nodes: 6 of 10 s and 10 of 19 s in the measured last resorts)
            sol = _solve_remeshed(
                p, *_first_guess(p), s.tol, s.max_nodes, stages=_LAST_RESORT_DIRECT
            )
            if not _ok(sol) and s.continuation and easy_params(p) != p:
                sol, steps = _continued(p, s, stages)
    else:
        if sol is None or not _ok(sol):
            sol = _solve_remeshed(p, *_first_guess(p), s.tol, s.max_nodes)
        direct = sol
        if not _ok(sol) and s.continuation:
            continued, steps = _continued(p, s, stages)
            sol = sol if continued is None else continued
        ok = sol is None or _ok(sol)
        if not ok and direct.status == 1 and np.all(np.isfinite(direct.y)):
            # last resort: the direct attempt with the whole node budget
            sol = _solve_once(p, *_remesh(direct, s.max_nodes), s.tol, s.max_nodes)
    if sol is None:
        reason = f"the continuation failed (status {STATUS_BC}, 0 nodes"
        reason += f", after {steps} continuation steps)"
        raise SteadyStateError(p, reason, STATUS_BC, 0, steps)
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


def _continued(p: Params, s: SteadySettings, stages: _Stages, start=None):
    """(sol, steps): the continuation to ``p`` (:func:`_continue`, from the
    easy end or from ``start``) and the solve at ``p`` from its end, re-meshed
    from it with the whole node budget allowed last (the caller judges it),
    or (None, steps) where the continuation did not reach ``p``."""
    cont, steps = _continue(p, s.tol, s.max_nodes, stages=stages, start=start)
    if cont is None:
        return None, steps
    sol = _solve_remeshed(
        p, *_remesh(cont, s.max_nodes), s.tol, s.max_nodes, full=True, stages=stages
    )
    return sol, steps


def solve_bvp_steady(
    p: Params,
    s: SteadySettings,
    yy: np.ndarray | None,
    initial: xr.Dataset | None,
    *,
    last_resort: bool = False,
    resume: tuple[Params, np.ndarray, np.ndarray] | None = None,
) -> xr.Dataset:
    """:func:`granpde.solve_steady` with ``method="bvp"`` (checked arguments).

    Args:
        p: the parameters.
        s: the settings (method ``bvp``).
        yy: the checked output points (None: the solver's mesh).
        initial: a previous result, the first guess and first mesh.
        last_resort: the first guess of collocation's last resort: one run
            of the direct solve, not re-meshed (collocation's failed), a
            failed ``initial`` is the end, one re-mesh per run
            (:func:`_solve`); its budget is that of :func:`budgeted`.
        resume: with ``last_resort``, (params, y, z): a solution
            [U, U', phi, Q] on nodes y at parameters on the homotopy path to
            ``p``, where collocation's continuation stopped; the
            continuation goes on from there, and nothing else is tried (no
            direct solve, no path from the easy end: the caller's fallback).

    Raises:
        SteadyStateError: no converged solution.
    """
    start = time.perf_counter()
    if resume is not None and (not last_resort or initial is not None):
        msg = "resume applies to the last resort only, without initial"
        raise ValueError(msg)
    sol, steps = _solve(p, s, initial, last_resort, resume)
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
