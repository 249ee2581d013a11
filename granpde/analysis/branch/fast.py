"""The fast part of a branch: where the branch is a graph over the
parameter, its points from a quadratic predictor and the collocation's own
reduced Newton at the predicted parameter value, handing over to
pseudo-arclength continuation near a fold.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize_scalar
from scipy.sparse.linalg import splu

from ...core.errors import NumericalError
from ..continuation import (
    MAX_TURN,
    ContinuationResult,
    ends_early,
)

__all__ = [
    "FAST_MIN_SLOPE",
    "FAST_MAX_STEP",
    "FAST_REMESH_SHRINK",
    "FAST_MAX_DEFECT",
]


@dataclasses.dataclass
class _Point:
    """A point of the fast part of a branch (its own mesh)."""

    mesh: object  # the collocation problem (mesh) of z
    z: np.ndarray
    value: float
    arclength: float
    error: float
    direction: float  # sign of d(value)/ds
    step: float  # the next arclength step


_GROW, _SHRINK = 1.5, 0.5  # the step-size factors of trace

#: the fast part of a branch hands over to pseudo-arclength continuation
#: where the secant's parameter component falls below this (a fold may come)
FAST_MIN_SLOPE = 0.2
#: the fast part's largest step, as a fraction of |stop - start| (at least
#: 30 points): a re-mesh and the start solve cost the same however dense the
#: branch, a point about a third of an independent solve (docs/branches.md)
FAST_MAX_STEP = 1 / 30
#: the step shrinks by this factor after a point that needed a new mesh
FAST_REMESH_SHRINK = 0.7
#: largest distance of a fast point from its predictor, relative to the step
FAST_MAX_DEFECT = 0.5


def _fast_points(problem, at, z0, start, stop, ds, max_points, budget) -> list[_Point]:
    """The branch while it is a graph over the parameter: a predictor, then
    the steady solver's own Newton at the predicted parameter value.

    Between folds the branch is parametrised by the parameter itself (a local
    parametrisation, as in Rheinboldt's continuation), so each corrector is
    ``problem.solve_near``: for collocation the reduced Newton on the current
    mesh (a compiled block march, about 0.15 ms an iteration) and the error
    estimate there, and the adaptive re-solve only where the estimate exceeds
    ``remesh_tol``: no bordered factorisation, no dF/dp. The predictor is the
    quadratic through the last three points in arclength (the secant for the
    second point, the tangent for the first: ``_slope``). The step grows by 1.5
    where the predictor lands within a tenth of the step of the solution on
    the same mesh, shrinks by :data:`FAST_REMESH_SHRINK` after a re-mesh,
    halves where the solve fails, the solution lies more than
    :data:`FAST_MAX_DEFECT` steps from the predictor (another branch) or the
    secant turns by more than :data:`MAX_TURN`, and stays below
    :data:`FAST_MAX_STEP` of the range (or twice the range over
    ``max_points``, where that is larger: room for the points allowed). It
    stops (and :func:`branch` goes on
    by pseudo-arclength continuation from the last point) where the secant's
    parameter component drops below :data:`FAST_MIN_SLOPE` (a fold may be
    near) or the step falls below 1e-3 of the first one. The last point lies
    exactly at ``stop``: the step goes there where it would pass it or stop
    short of it by less than a third of itself
    (:func:`granpde.analysis.continuation.ends_early`, the rule of :func:`trace`).
    It also stops where the ``budget`` (:class:`_Budget`) is spent.

    Returns:
        the points, the start first; the last one carries the direction and
        step to go on with.
    """
    span = abs(stop - start)
    sign = math.copysign(1.0, stop - start)
    # the largest step leaves room for max_points: with FAST_MAX_STEP alone
    # a fold-free branch needs more than 1 / FAST_MAX_STEP points whatever
    # max_points allows (the default 200 is not affected)
    ds_max = max(ds, FAST_MAX_STEP * span, 2.0 * span / max_points)
    ds_min = 1e-3 * ds
    pts = [_Point(problem.problem, z0, start, 0.0, problem.estimate, sign, ds)]
    t = None  # the last secant (z on the current mesh, then the parameter)
    slope, sloped = None, False  # dz/dp at the start (None: it failed), computed
    while len(pts) < max_points and ds >= ds_min and not budget.spent():
        last = pts[-1]
        m = last.z.size
        if t is None:
            # the first step: along the tangent (at fixed z where it fails)
            dp = sign * ds
            if not sloped:  # once: each halving of the first step reuses it
                slope, sloped = _slope(problem, at, last.z, last.value, stop), True
            dz = np.zeros(m) if slope is None else dp * slope
        else:
            if abs(t[-1]) < FAST_MIN_SLOPE:
                break
            dz, dp = ds * t[:-1], ds * t[-1]
            if len(pts) >= 3:
                dz, dp = _quadratic(pts[-3:], ds)
        # the end value, exactly: where the step reaches it, or would stop
        # short of it by less than a third of a step (trace's rule: no
        # near-duplicate last point)
        ahead = (stop - last.value - dp) * sign
        if ahead <= 0.0 or ends_early(ahead, dp):
            f = (stop - last.value) / dp
            dz, dp, value = f * dz, f * dp, stop
        else:
            value = last.value + dp
        try:
            q = at(value)
            z = problem.solve_near(q, last.z + dz)
        except (NumericalError, ValueError, ArithmeticError):
            # ArithmeticError: a compiled Newton's division by zero far out
            # (branch --name G --stop 1e6): a failed step, shortened
            ds *= _SHRINK
            problem.problem = last.mesh
            continue
        P = problem.problem
        old = _on(last.mesh, last.z, P)
        w = 1.0 / z.size
        dx = np.append(z - old, value - last.value)
        chord = math.sqrt(w * float(np.dot(dx[:-1], dx[:-1])) + dx[-1] ** 2)
        e = z - _on(last.mesh, last.z + dz, P)
        defect = math.sqrt(w * float(np.dot(e, e)))
        t_new = dx / chord
        turn = 0.0
        if t is not None:  # the last secant on the new mesh (transfer is linear)
            cos = w * float(np.dot(_on(last.mesh, t[:-1], P), t_new[:-1]))
            turn = math.acos(min(1.0, max(-1.0, cos + t[-1] * t_new[-1])))
        if defect > FAST_MAX_DEFECT * chord or turn > MAX_TURN:
            ds *= _SHRINK
            problem.problem = last.mesh
            continue
        half = 0.5 * turn
        arc = chord if half < 1e-8 else chord * half / math.sin(half)
        if getattr(problem, "remeshed", False):
            ds *= FAST_REMESH_SHRINK
        elif defect <= 0.1 * chord:
            ds = min(ds_max, _GROW * ds)
        pts.append(
            _Point(P, z, value, last.arclength + arc, problem.estimate, sign, ds)
        )
        if value == stop:
            break
        t = t_new
    return pts


def _slope(problem, at, z, value: float, stop: float) -> np.ndarray | None:
    """dz/dp on the branch at (z, value): ``-J^-1 dF/dp``, dF/dp by the
    second-order one-sided difference towards ``stop`` (inside the range,
    where a residual beyond an end such as alpha_deg = 90 is undefined).
    None where J is singular (a fold at the start), its type is not one
    solved here, or the result is not finite.

    The first point's predictor: at fixed z (the fast part's first step
    before), its distance to the solution is the step times |dz/dp|, which
    above 1/sqrt(3) in the weighted norm exceeds :data:`FAST_MAX_DEFECT` of
    the chord however short the step; the dilute corner (M2 = 94, alpha =
    90, G = 10, N from 0.05) then halved its first step 10 times and left
    the whole branch to pseudo-arclength continuation.
    """
    h = min(1e-6 * (1.0 + abs(value)), abs(stop - value) / 4)
    h = math.copysign(h, stop - value)
    try:
        f0, f1, f2 = (problem.residual(z, at(value + k * h)) for k in range(3))
        fp = (-3.0 * f0 + 4.0 * f1 - f2) / (2.0 * h)
        J = problem.jacobian(z, at(value))
        if sp.issparse(J):
            v = getattr(problem, "factorize", splu)(sp.csc_matrix(J)).solve(fp)
        elif isinstance(J, np.ndarray):
            v = np.linalg.solve(J, fp)
        else:
            return None
    except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError):
        return None
    v = -np.asarray(v, dtype=float)
    return v if np.all(np.isfinite(v)) else None


def _on(mesh, v: np.ndarray, other) -> np.ndarray:
    """Unknowns (or a direction: the transfer is linear) on ``mesh`` carried
    over to the mesh ``other``; as they are on the same mesh."""
    return v if other is mesh else mesh.transfer(v, other)


def _quadratic(pts, ds) -> tuple[np.ndarray, float]:
    """The step (dz, dp) from the last of three points to the quadratic
    through them (in arclength) at ``ds`` beyond it: a predictor with an error
    of order ds^3 instead of the secant's ds^2, on the last point's mesh."""
    a, b, c = pts
    s0, s1, s2 = a.arclength, b.arclength, c.arclength
    s = s2 + ds
    la = (s - s1) * (s - s2) / ((s0 - s1) * (s0 - s2))
    lb = (s - s0) * (s - s2) / ((s1 - s0) * (s1 - s2))
    lc = (s - s0) * (s - s1) / ((s2 - s0) * (s2 - s1))
    za, zb = _on(a.mesh, a.z, c.mesh), _on(b.mesh, b.z, c.mesh)
    dz = la * za + lb * zb + (lc - 1.0) * c.z
    dp = la * a.value + lb * b.value + (lc - 1.0) * c.value
    return dz, float(dp)


def _one_point(res: ContinuationResult, z: np.ndarray) -> ContinuationResult:
    """A segment of one point: the last point of ``res`` re-solved as ``z``."""
    return dataclasses.replace(
        res,
        p=res.p[-1:].copy(),
        z=z.reshape(1, -1),
        arclength=np.zeros(1),
        tangent=np.zeros((1, z.size + 1)),
        folds=np.zeros(0),
        fold_z=np.zeros((0, z.size)),
        fold_arclength=np.zeros(0),
        fold_index=np.zeros(0, dtype=int),
        newton_iterations=np.zeros(1, dtype=int),
    )


def _residual(problem, z, value, at, budget):
    """The problem's residual at parameter value ``value``; NaN (a failed
    step for the continuation, which then shortens it) where the value is not
    allowed (a corrector iterate past a range end such as alpha_deg = 90),
    where the arithmetic fails, and once the ``budget`` is spent (the
    corrector then fails at once and the trace ends with its points)."""
    if budget.spent():
        return np.full(z.size, np.nan)
    try:
        q = at(value)
        return problem.residual(z, q)
    except (ValueError, ArithmeticError):
        return np.full(z.size, np.nan)


def _peak(problem, z, y, U) -> tuple[float, float]:
    """Peak U and its position: the grid maximum refined by a bounded search."""
    i = int(np.argmax(U))
    a, b = y[max(i - 1, 0)], y[min(i + 1, y.size - 1)]
    if b <= a:
        return float(U[i]), float(y[i])
    res = minimize_scalar(
        lambda t: -problem.profiles(z, np.array([t]))[0][0],
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-12},
    )
    if -res.fun >= U[i]:
        return float(-res.fun), float(res.x)
    return float(U[i]), float(y[i])
