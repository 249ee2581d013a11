"""The continuation's driver: :func:`trace`, its arguments checked, the
steps with their size control, the end value, folds found and refined, and
the :class:`ContinuationResult`.

The module is not named ``trace``: :mod:`granpde.analysis.continuation`
(the package) has the function :func:`trace` as its attribute ``trace``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .bordered import _Failure, _Problem
from .tracer import _Tracer

__all__ = [
    "trace",
    "ContinuationResult",
    "STATUS",
    "FAST_NEWTON",
    "TARGET_NEWTON",
    "MAX_GROWTH",
    "step_factor",
    "FAST_CHORD",
    "MAX_TURN",
    "END_FRACTION",
    "check_step",
    "check_max_points",
    "ends_early",
]

_GROW, _SHRINK = 1.5, 0.5
#: a corrector that converged in at most this many iterations let ds grow by
#: 1.5 (the size control before :data:`TARGET_NEWTON`; kept for old imports)
FAST_NEWTON = 3
#: the corrector iterations of a step that keeps its size (full Newton): the
#: next step is ``TARGET_NEWTON / its`` times this one, within [1/2,
#: :data:`MAX_GROWTH`]. Measured on the dilute corner's branch in N (M2 = 94,
#: alpha = 90, G = 10, N 0.05 to 0.65, all by trace; its correctors take 4
#: iterations at steps of 0.005 and 5 to 6 at 0.01): 184 points with 4, 114
#: with 5, 115 with 6 (15 s against 17 to 22 s for 4)
TARGET_NEWTON = 5
#: the largest factor by which a step grows (the old fixed factor): with 2,
#: the S-curve (z/c)^3 - z/c = p from -1.875 to 1.875 passed both its folds
#: in one step (no fold found) and the circle's fold was refined to 1.4e-5
#: in arclength instead of 1e-6 (``tests/analysis/test_continuation.py``)
MAX_GROWTH = _GROW


#: with reuse: a corrector without factorisation in at most this many
#: iterations lets ds grow
FAST_CHORD = 8
#: largest angle (radians) between consecutive tangents of an accepted step
MAX_TURN = 0.5
#: a branch goes to its end value at once where that is closer than this
#: fraction of the next step (:func:`ends_early`)
END_FRACTION = 1 / 3


def ends_early(distance: float, step: float) -> bool:
    """Whether a branch goes to its end value at once rather than take one
    more step first: where the end lies ``distance`` ahead (in the parameter)
    and that is less than :data:`END_FRACTION` of ``step``, the parameter
    extent of the next step. Then the last step is at most 4/3 of a normal
    one instead of a near-duplicate last point a small fraction of a step
    before the end. The one rule of :func:`trace` and of the fast part of
    :func:`granpde.analysis.branch.branch`.
    """
    return 0.0 <= distance < END_FRACTION * abs(step)


#: the status codes of :class:`ContinuationResult`
STATUS = {
    0: "reached the stop value",
    1: "returned to the other end of the parameter range (after a fold)",
    2: "max_points reached",
    3: "the corrector failed: the step size fell below min_step",
    4: "the start point did not converge",
    5: "stopped by the callback",
}


@dataclass
class ContinuationResult:
    """The traced branch (like :class:`scipy.optimize.OptimizeResult`).

    Attributes:
        p: parameter values of the points, shape (k,).
        z: states, one row per point, shape (k, m).
        arclength: arclength of each point from the first, shape (k,).
        tangent: unit tangents (z part then p), shape (k, m + 1).
        folds: refined parameter values of the folds, in the order met.
        fold_z: the states at the folds, shape (len(folds), m).
        fold_arclength: arclength of each fold.
        fold_index: i for a fold between point i and point i + 1.
        newton_iterations: corrector iterations of each point.
        status: a key of :data:`STATUS`.
        message: what happened, with where it happened for a failure.
        success: True if the branch reached the stop value or the other end.
        nfev, njev: residual and Jacobian evaluations.
        rejected: rejected steps.
        wall_time: seconds spent.
        step: the arclength step the trace would have taken next (its size
            control's, after the last accepted or rejected step): where a
            caller goes on from the last point (a re-meshed segment of
            :func:`granpde.analysis.branch.branch`), its first step.
    """

    p: np.ndarray
    z: np.ndarray
    arclength: np.ndarray
    tangent: np.ndarray
    folds: np.ndarray
    fold_z: np.ndarray
    fold_arclength: np.ndarray
    fold_index: np.ndarray
    newton_iterations: np.ndarray
    status: int
    message: str
    success: bool
    nfev: int = 0
    njev: int = 0
    rejected: int = 0
    wall_time: float = 0.0
    extra: dict = field(default_factory=dict)
    step: float = math.nan

    def __repr__(self) -> str:
        return (
            f"ContinuationResult(points={self.p.size}, folds={self.folds.tolist()}, "
            f"status={self.status}, message={self.message!r})"
        )


def check_step(name: str, value) -> float:
    """``value`` as a float if it is a positive finite number (not a bool).

    Raises:
        ValueError: naming ``name``, the value and what is allowed.
    """
    if not (
        isinstance(value, (int, float, np.number))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value > 0
    ):
        msg = f"{name}={value!r} must be a positive finite number"
        raise ValueError(msg)
    return float(value)


def check_max_points(value) -> int:
    """``value`` if it is an integer >= 2 (not a bool).

    Raises:
        ValueError: naming ``max_points``, the value and what is allowed.
    """
    if not (
        isinstance(value, (int, np.integer))
        and not isinstance(value, bool)
        and value >= 2
    ):
        msg = f"max_points={value!r} must be an integer >= 2"
        raise ValueError(msg)
    return int(value)


def trace(
    residual: Callable[[np.ndarray, float], np.ndarray],
    jacobian: Callable[[np.ndarray, float], Any],
    z0,
    p0: float,
    stop: float,
    *,
    dresidual_dp: Callable[[np.ndarray, float], np.ndarray] | None = None,
    step: float | None = None,
    min_step: float | None = None,
    max_step: float | None = None,
    max_points: int = 500,
    bounds: tuple[float, float] | None = None,
    tol: float = 1e-10,
    max_newton: int = 10,
    fold_tol: float = 1e-10,
    callback: Callable[[np.ndarray, float], bool | None] | None = None,
    direction: float | None = None,
    reuse: bool = False,
    factorize: Callable[[Any], Any] | None = None,
    name: str = "p",
) -> ContinuationResult:
    """Trace the branch of ``residual(z, p) = 0`` from (z0, p0) towards p = stop.

    The start point is first corrected at fixed p = p0 by Newton's method. The
    branch then ends at p = ``stop`` (the last point lies exactly there), at
    the other end of ``bounds`` (if it folds back; by default the range from
    p0 to stop, so a branch that folds ends back at p0), or after
    ``max_points`` points.

    Args:
        residual: F(z, p), an array of the size of z.
        jacobian: dF/dz at (z, p): a 2D array, a :mod:`scipy.sparse` matrix,
            a :class:`BandedMatrix`, or a factorisation: an object whose
            ``solve(b)`` returns ``J^-1 b`` (the bordered systems are then
            solved by block elimination, which needs J regular: no exact
            fold).
        z0: a guess of the solution at p0.
        p0: the start value of the parameter.
        stop: the end value of the parameter (must differ from p0).
        dresidual_dp: dF/dp at (z, p); by default central differences.
        step: the first arclength step (default |stop - p0| / 20).
        min_step: the smallest step before the corrector counts as failed
            (default 1e-8 of ``step``).
        max_step: the largest step (default |stop - p0| / 4).
        max_points: the most points on the branch (the start point included).
        bounds: the parameter range (lo, hi) that ends the branch; it must
            contain p0 and stop.
        tol: Newton converges when the error left after a step (the step, or
            the step times theta / (1 - theta) with theta the contraction of
            the last two steps), relative to 1 + rms(z) for z and to 1 + |p|
            for p, is below ``tol``.
        max_newton: Newton iterations per corrector.
        fold_tol: the folds are refined until p is known to this accuracy
            (relative to 1 + |p|).
        callback: called with (z, p) of every accepted point; if it returns
            a true value, the branch ends there (status 5, success False), e.g. for a
            caller that re-meshes.
        direction: the sign of dp/ds at the start (default: towards stop),
            e.g. to go on from a point past a fold.
        reuse: chord correctors that start from the factorisation of the
            last point's tangent (one factorisation per step when they
            contract; for problems whose Jacobian is expensive to assemble);
            default full Newton.
        factorize: the sparse LU of a sparse (or banded) Jacobian and of the
            bordered matrix: a function of a :mod:`scipy.sparse` matrix whose
            result has ``solve(b)``, raising RuntimeError where the matrix is
            singular (default :func:`scipy.sparse.linalg.splu`, COLAMD order;
            a collocation branch passes
            :func:`granpde.steady.collocation.problem.factorize`).
        name: the parameter's name in the messages (a branch's: ``"G"``).

    Returns:
        The branch as a :class:`ContinuationResult`. A failure does not raise:
        ``success`` is False, ``message`` says where, and the points traced so
        far are kept.

    Raises:
        ValueError: bad arguments (the message names the argument).
    """
    start_time = time.perf_counter()
    z0, p0, stop, lo, hi, ds, ds_max, ds_min, direction = _arguments(
        z0, p0, stop, step, min_step, max_step, max_points, bounds, direction
    )
    m = z0.size
    prob = _Problem(
        residual,
        jacobian,
        dresidual_dp,
        m,
        1.0 + abs(p0) + abs(stop),
        (lo, hi),
        factorize,
    )
    z_scale = max(1.0, math.sqrt(float(np.mean(z0**2))))
    tr = _Tracer(prob, m, tol, max_newton, bool(reuse), z_scale)
    rec = _Record(tr, callback, start_time)
    rec.step = ds

    # the start point, at fixed p = p0
    e_p = np.zeros(m + 1)
    e_p[m] = 1.0
    try:
        x, its, _ = tr.correct(np.append(z0, p0), e_p, p0)
        t, solve_x = tr.tangent(x[:m], x[m], direction * e_p)
    except _Failure as err:
        return rec.result(4, f"at {name}={p0:.10g}: {err}")
    if rec.accept(x, t, 0.0, its):
        return rec.result(5, f"at {name}={x[m]:.10g}")

    while True:
        if len(rec.pts) >= max_points:
            return rec.result(
                2, f"last point {name}={x[m]:.10g}, arclength {rec.arcs[-1]:.6g}"
            )
        try:
            x_new, t_new, (its, factors), solve_new = tr.step(x, t, ds, solve_x)
            turn = math.acos(min(1.0, max(-1.0, float(np.dot(tr.w * t, t_new)))))
            if turn > MAX_TURN:
                raise _Failure(f"the tangent turned by {turn:.3g} rad")
        except _Failure as err:
            rec.rejected += 1
            ds = rec.step = ds * _SHRINK
            if ds < ds_min:
                return rec.result(
                    3,
                    f"after {name}={x[m]:.10g} (arclength {rec.arcs[-1]:.6g}), "
                    f"step {ds / _SHRINK:.3g}: {err}",
                )
            continue
        end, guess = _end_value(x, x_new, t_new, ds, stop, lo, hi)
        if end is None:
            # stop passed and passed back within one step round a fold
            end, guess = _fold_crossing(
                x, t, x_new, t_new, tr.arc(x, t, x_new, t_new), stop
            )
        if end is not None:
            try:
                return _finish(rec, x, t, guess, end, 0 if end == stop else 1, fold_tol)
            except _Failure:
                rec.rejected += 1
                ds = rec.step = ds * _SHRINK
                if ds < ds_min:
                    return rec.result(3, f"at the end value {name}={end:.10g}")
                continue
        rec.fold(x, t, x_new, t_new, fold_tol)
        s_new = rec.arcs[-1] + tr.arc(x, t, x_new, t_new)
        x, t, solve_x = x_new, t_new, solve_new
        ds = rec.step = min(ds_max, ds * step_factor(its, factors, reuse))
        if rec.accept(x, t, s_new, its):
            return rec.result(5, f"at {name}={x[m]:.10g}, arclength {s_new:.6g}")


def step_factor(its: int, factors: int, reuse: bool) -> float:
    """The factor of the next step after a corrector of ``its`` iterations
    (``factors`` factorisations, with ``reuse``).

    Full Newton: ``TARGET_NEWTON / its`` within [1/2, :data:`MAX_GROWTH`]
    (1.5 after at most three iterations, as before, 5/4 after four, kept at
    five, shortened after more; a failed corrector halves the step). With
    ``reuse``: :data:`_GROW` after a corrector without factorisation in at
    most :data:`FAST_CHORD` iterations, else 1.
    """
    if reuse:
        return _GROW if (factors == 0 and its <= FAST_CHORD) else 1.0
    return min(MAX_GROWTH, max(_SHRINK, TARGET_NEWTON / max(its, 1)))


def _arguments(z0, p0, stop, step, min_step, max_step, max_points, bounds, direction):
    """The checked arguments of :func:`trace`: z0 as a flat array, p0, stop,
    the range (lo, hi), the steps (first, largest, smallest) and the sign of
    ``direction`` (default: towards stop).

    Raises:
        ValueError: a bad argument (the message names it).
    """
    z0 = np.array(z0, dtype=float).ravel()
    if z0.size == 0 or not np.all(np.isfinite(z0)):
        msg = f"z0 must be a non-empty finite array, got {z0!r}"
        raise ValueError(msg)
    p0, stop = float(p0), float(stop)
    if not (math.isfinite(p0) and math.isfinite(stop)) or p0 == stop:
        msg = f"p0={p0!r} and stop={stop!r} must be finite and different"
        raise ValueError(msg)
    span = abs(stop - p0)
    lo, hi = (min(p0, stop), max(p0, stop)) if bounds is None else map(float, bounds)
    if not (lo <= min(p0, stop) and hi >= max(p0, stop)):
        msg = f"bounds={bounds!r} must contain p0={p0!r} and stop={stop!r}"
        raise ValueError(msg)
    ds = check_step("step", span / 20 if step is None else step)
    ds_max = check_step("max_step", max(ds, span / 4) if max_step is None else max_step)
    ds_min = check_step("min_step", 1e-8 * ds if min_step is None else min_step)
    if not ds_min <= ds <= ds_max:
        msg = (
            "steps must satisfy min_step <= step <= max_step, got "
            f"{ds_min}, {ds}, {ds_max}"
        )
        raise ValueError(msg)
    check_max_points(max_points)
    if direction is None:
        direction = stop - p0
    if not (isinstance(direction, (int, float)) and direction != 0):
        msg = f"direction={direction!r} must be a non-zero number (its sign counts)"
        raise ValueError(msg)
    direction = math.copysign(1.0, direction)
    return z0, p0, stop, lo, hi, ds, ds_max, ds_min, direction


def _end_value(x, x_new, t_new, ds, stop, lo, hi):
    """The end value the step from x to x_new reaches, or comes closer to than
    a third of the next step, and the guess of the end point there; (None,
    None) if neither.

    The step reaches the end where it passes ``stop`` or leaves [lo, hi]
    (the guess: on the secant from x to x_new); it ends there early, so that
    the branch has no near-duplicate last point, where the end ahead along
    the tangent (``stop``, or the range end it heads for) is closer than a
    third of the next step (the guess: along the tangent).
    """
    m = x.size - 1
    p_new = x_new[m]
    end = stop if (p_new - stop) * (x[m] - stop) <= 0 else None
    if end is None and not lo <= p_new <= hi:
        end = lo if p_new < lo else hi
    if end is not None:
        return end, x + (end - x[m]) / (p_new - x[m]) * (x_new - x)
    if t_new[m] != 0.0:
        near = stop if (stop - p_new) * t_new[m] > 0 else (hi if t_new[m] > 0 else lo)
        if ends_early(abs(near - p_new), ds * t_new[m]):
            return near, x_new + (near - p_new) / t_new[m] * t_new
    return None, None


def _fold_crossing(x, t, x_new, t_new, length, stop, samples: int = 64):
    """(stop, the guess there) where the step from x to x_new crosses ``stop``
    and crosses back round a fold (both ends on the same side of it, the
    tangent's dp/ds changing sign); (None, None) otherwise.

    Along the step x(s) is the cubic Hermite curve with the end tangents
    (s the arclength, ``length`` the step's); its first crossing of stop is
    the guess. Without this, ``stop`` 1e-4 below the fold of
    z^3 - z + p was passed and the branch ended on the other side of the
    fold (z = -1.1547 instead of 0.585).
    """
    m = x.size - 1
    if not (t[m] * t_new[m] < 0 and length > 0):
        return None, None
    u = np.linspace(0.0, 1.0, samples + 1)
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    p = h00 * x[m] + h10 * length * t[m] + h01 * x_new[m] + h11 * length * t_new[m]
    side = np.sign(p - stop)
    cross = np.flatnonzero(side[1:] * side[0] <= 0)
    if side[0] == 0 or cross.size == 0:
        return None, None
    i = int(cross[0])
    a = (stop - p[i]) / (p[i + 1] - p[i]) if p[i + 1] != p[i] else 0.0
    v = u[i] + a * (u[i + 1] - u[i])
    guess = (
        (2 * v**3 - 3 * v**2 + 1) * x
        + (v**3 - 2 * v**2 + v) * length * t
        + (-2 * v**3 + 3 * v**2) * x_new
        + (v**3 - v**2) * length * t_new
    )
    guess[m] = stop
    return stop, guess


def _finish(rec, x, t, guess, end, status, fold_tol) -> ContinuationResult:
    """The last point, corrected from ``guess`` at p = ``end`` (after the
    point x with tangent t), accepted, and the result with ``status``.

    Raises:
        _Failure: the corrector at the end value failed.
    """
    tr, m = rec.tr, rec.tr.m
    e_p = np.zeros(m + 1)
    e_p[m] = 1.0
    x_end, its, _ = tr.correct(guess, e_p, end)
    t_end, _ = tr.tangent(x_end[:m], x_end[m], t)
    rec.fold(x, t, x_end, t_end, fold_tol)
    rec.accept(x_end, t_end, rec.arcs[-1] + tr.arc(x, t, x_end, t_end), its)
    return rec.result(status)


class _Record:
    """The accepted points, folds and counts of one :func:`trace` run, and
    its result (internal)."""

    def __init__(self, tr: _Tracer, callback, start_time: float):
        self.tr, self.callback, self.start_time = tr, callback, start_time
        self.pts: list[np.ndarray] = []
        self.tans: list[np.ndarray] = []
        self.arcs: list[float] = []
        self.iters: list[int] = []
        self.folds: list[tuple[float, np.ndarray, float, int]] = []
        self.rejected = 0
        self.step = math.nan  # the step the trace would take next

    def accept(self, x, t, s, its) -> bool:
        """Append an accepted point; whether the callback asks to stop."""
        self.pts.append(x.copy())
        self.tans.append(t.copy())
        self.arcs.append(float(s))
        self.iters.append(int(its))
        m = self.tr.m
        return self.callback is not None and bool(
            self.callback(x[:m].copy(), float(x[m]))
        )

    def fold(self, x_a, t_a, x_b, t_b, fold_tol) -> None:
        """Refine and record a fold between the last point and the next."""
        index, s_a = len(self.pts) - 1, self.arcs[-1]
        _note_fold(self.tr, self.folds, x_a, t_a, x_b, t_b, index, s_a, fold_tol)

    def result(self, status: int, detail: str = "") -> ContinuationResult:
        message = STATUS[status] + (f": {detail}" if detail else "")
        m, k, folds = self.tr.m, len(self.pts), self.folds
        prob = self.tr.prob
        return ContinuationResult(
            p=np.array([x[m] for x in self.pts]),
            z=np.array([x[:m] for x in self.pts]).reshape(k, m),
            arclength=np.array(self.arcs),
            tangent=np.array(self.tans).reshape(k, m + 1),
            folds=np.array([f[0] for f in folds]),
            fold_z=np.array([f[1] for f in folds]).reshape(len(folds), m),
            fold_arclength=np.array([f[2] for f in folds]),
            fold_index=np.array([f[3] for f in folds], dtype=int),
            newton_iterations=np.array(self.iters, dtype=int),
            status=status,
            message=message,
            success=status in (0, 1),
            nfev=prob.nfev,
            njev=prob.njev,
            rejected=self.rejected,
            wall_time=time.perf_counter() - self.start_time,
            step=self.step,
        )


def _note_fold(tr, folds, x_a, t_a, x_b, t_b, index, s_a, fold_tol) -> None:
    """Refine and record a fold between two accepted points, if there is one."""
    m = tr.m
    fa, fb = t_a[m], t_b[m]
    if fa == 0.0 or fa * fb > 0.0:
        return
    # Illinois regula falsi on sigma -> t_p at the point sigma along t_a from
    # x_a; the bracket [sa, sb] always holds the sign change
    sa, sb = 0.0, float(np.dot(tr.w * t_a, x_b - x_a))
    best = (abs(fb), x_b, t_b)
    for _ in range(60):
        s = (sa * fb - sb * fa) / (fb - fa)
        try:
            xf, tf, _, _ = tr.step(x_a, t_a, s)
        except _Failure:
            s = 0.5 * (sa + sb)  # fall back on bisection
            try:
                xf, tf, _, _ = tr.step(x_a, t_a, s)
            except _Failure:
                break
        fs = tf[m]
        if abs(fs) < best[0]:
            best = (abs(fs), xf, tf)
        # near the fold p = p_f + t_p^2 / (2 dt_p/ds): stop when the rest of
        # the way to t_p = 0 moves p by less than fold_tol
        slope = abs(fb - fa) / max(abs(sb - sa), 1e-300)
        if fs == 0.0 or fs * fs / (2.0 * slope) <= fold_tol * (1.0 + abs(xf[m])):
            break
        if fs * fb < 0.0:
            sa, fa = sb, fb
        else:
            fa *= 0.5  # Illinois: the kept end counts half
        sb, fb = s, fs
        if abs(sb - sa) <= 1e-15 * (1.0 + abs(sb)):
            break
    _, xf, tf = best
    folds.append((float(xf[m]), xf[:m].copy(), s_a + tr.arc(x_a, t_a, xf, tf), index))
