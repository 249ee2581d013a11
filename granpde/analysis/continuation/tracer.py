"""The predictor-corrector of the continuation: :class:`_Tracer`, one
:func:`~granpde.analysis.continuation.trace` run's state, with the predictor
along the tangent, the Newton corrector on the bordered system (chord
steps with a reused factorisation, :data:`CHORD_CONTRACTION`,
:data:`MAX_FACTORIZATIONS`), the tangent at a new point and the weighted
norm and arclength of a step.
"""

from __future__ import annotations

import math

import numpy as np

from .bordered import _Failure, _Problem

__all__ = [
    "CHORD_CONTRACTION",
    "MAX_FACTORIZATIONS",
]

#: with reuse: a chord corrector refactors when a step shrinks by less
CHORD_CONTRACTION = 0.3
#: with reuse: factorisations per corrector
MAX_FACTORIZATIONS = 3


class _Tracer:
    """The state of one :func:`trace` run."""

    def __init__(
        self,
        prob: _Problem,
        m: int,
        tol: float,
        max_newton: int,
        reuse: bool,
        z_scale: float = 1.0,
    ):
        self.prob, self.m, self.tol, self.max_newton = prob, m, tol, max_newton
        self.reuse = reuse
        # weights of the inner product: z as a root mean square in units of
        # its size (at least 1), p as is; unscaled, an S-curve with z 1e4
        # times larger took steps 1e4 times too small in p and ended at
        # max_points before its first fold
        self.w = np.append(np.full(m, 1.0 / (m * z_scale**2)), 1.0)

    def norm(self, x) -> float:
        return math.sqrt(float(np.dot(self.w * x, x)))

    def arc(self, x_a, t_a, x_b, t_b) -> float:
        """Arclength between two points: the circular arc through both with
        the turn of their tangents (exact on a circle, error O(ds^5))."""
        chord = self.norm(x_b - x_a)
        cos = min(1.0, max(-1.0, float(np.dot(self.w * t_a, t_b))))
        half = 0.5 * math.acos(cos)
        return chord if half < 1e-8 else chord * half / math.sin(half)

    def tangent(self, z, p, t_prev):
        """Unit tangent at (z, p), oriented along ``t_prev``, and the bordered
        solver factored there (row ``w t_prev``)."""
        solve = self.prob.bordered(z, p, self.w * t_prev)
        rhs = np.zeros(self.m + 1)
        rhs[-1] = 1.0
        t = solve(rhs)
        nt = self.norm(t)
        if not (math.isfinite(nt) and nt > 0):
            raise _Failure("no tangent")
        return t / nt, solve

    def correct(self, x_pred, row, target, start=None):
        """Newton on F = 0 and ``row . x = target`` from ``x_pred``.

        Full Newton (a factorisation per iteration), or with ``reuse`` a
        chord iteration: the bordered matrix ``start`` (factored at the last
        point) or one factored at the first iterate is kept while the steps
        contract by :data:`CHORD_CONTRACTION` or better, and factored again
        at the current iterate otherwise (at most :data:`MAX_FACTORIZATIONS`
        times).

        Returns:
            the converged x, the iterations and the factorisations.
        Raises:
            _Failure: no convergence in ``max_newton`` iterations, divergence or
                a non-finite iterate.
        """
        x = x_pred.copy()
        m = self.m
        last = math.inf
        solve, fresh, factors = start, False, 0
        for it in range(1, self.max_newton + 1):
            F = self.prob.F(x[:m], x[m])
            if not np.all(np.isfinite(F)):
                raise _Failure("non-finite residual")
            if solve is None:
                solve, fresh, factors = (
                    self.prob.bordered(x[:m], x[m], row),
                    True,
                    factors + 1,
                )
            rhs = np.append(-F, target - float(np.dot(row, x)))
            dx = solve(rhs)
            step = self.norm(dx)
            if not math.isfinite(step):
                raise _Failure("non-finite Newton step")
            theta = step / last
            limit = CHORD_CONTRACTION if self.reuse and not fresh else 0.5
            if theta > limit:
                if fresh or factors >= MAX_FACTORIZATIONS:
                    raise _Failure(
                        f"Newton diverges (step {step:.3g} after {last:.3g})"
                    )
                solve, last = None, math.inf  # an old matrix: factor here, redo
                continue
            x += dx
            last = step
            # the error left after this step: the step times theta / (1 -
            # theta), theta the contraction of the last two steps; relative to
            # z (rms) and p separately, so that a large |p| does not loosen
            # the test on z
            rel = max(
                math.sqrt(float(np.mean(dx[:m] ** 2)))
                / (1.0 + math.sqrt(float(np.mean(x[:m] ** 2)))),
                abs(dx[m]) / (1.0 + abs(x[m])),
            )
            # (no estimate from a first step, or one after a refactorisation)
            left = (
                rel if (theta >= 0.5 or theta == 0.0) else rel * theta / (1.0 - theta)
            )
            if left <= self.tol:
                return x, it, factors
            fresh = False
            if not self.reuse:
                solve = None
        raise _Failure(f"Newton did not converge in {self.max_newton} iterations")

    def step(self, x, t, ds, start=None):
        """One predictor-corrector step of length ds from x along t.

        Args:
            start: with ``reuse``, the bordered solver factored at x (from its
                tangent); the corrector starts with it, its row replaced.

        Returns:
            the new point, its tangent, (iterations, factorisations of the
            corrector) and the bordered solver at the new point.
        """
        row = self.w * t
        target = float(np.dot(row, x)) + ds
        first = start.with_row(row) if (self.reuse and start is not None) else None
        x_new, its, factors = self.correct(x + ds * t, row, target, first)
        t_new, solve = self.tangent(x_new[: self.m], x_new[self.m], t)
        return x_new, t_new, (its, factors), solve
