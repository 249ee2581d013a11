"""Pseudo-arclength continuation of a solution branch ``F(z, p) = 0``.

:func:`trace` follows the curve of solutions of ``m`` equations in ``m``
unknowns ``z`` and one parameter ``p`` by its arclength, so that it goes round
a fold (a turning point in p, where dF/dz is singular) and continues on the
other side, which stepping in p cannot do. It is generic over the residual:
granpde's branches (:mod:`granpde.analysis.branch`) use it, and the tests check it on
problems with known answers.

Each step (Keller's pseudo-arclength method):

* **predictor**: from the last point ``x_i = (z_i, p_i)`` along the unit
  tangent ``t_i`` by the step ``ds``;
* **corrector**: Newton's method on the bordered system ``F(z, p) = 0``,
  ``<t_i, x - x_i> = ds`` (the new point lies on the hyperplane normal to the
  tangent at distance ``ds``), whose matrix ``[[J, F_p], [t_z/m, t_p]]`` is
  regular at a fold, where ``J = dF/dz`` alone is singular;
* **tangent** at the new point: the solution of ``[[J, F_p], [t_i]] t = [0, 1]``,
  normalised, so it keeps the orientation of ``t_i``;
* **step-size control**: after an accepted step ``ds`` is multiplied by
  ``TARGET_NEWTON / its`` (its: the corrector's iterations) within [1/2,
  :data:`MAX_GROWTH`], halved after a corrector that did not converge,
  diverged, or turned the tangent by more than :data:`MAX_TURN` radians, and
  stays within ``[min_step, max_step]``; the result's ``step`` is the next
  one, for a caller that goes on from the last point.

Distances use the weighted norm ``|x|^2 = |z|^2 / m + p^2`` (z as a root mean
square), so a discretised function's branch has an arclength that does not
depend on its number of unknowns. The recorded arclength adds, per step, the
length of the circular arc with the step's chord and the turn of its tangents
(exact on a circle).

A **fold** lies between two points whose tangents have p-components of
opposite signs. It is refined by the Illinois (regula falsi) method on the
tangent's p-component as a function of the arclength from the first of the two
points; near the fold p(s) is a parabola, so an error e in s gives an error of
order e^2 in p, and the refinement ends when the step in s would change p by
less than ``fold_tol``.

Jacobians may be dense (2D :class:`numpy.ndarray`), sparse (any
:mod:`scipy.sparse` matrix), banded (:class:`BandedMatrix`, LAPACK/
:func:`scipy.linalg.solve_banded` layout) or a factorisation (any object with
``solve(b) = J^-1 b``). Dense bordered systems are solved with LAPACK; banded
and sparse ones by block elimination with a sparse LU of J
(:func:`scipy.sparse.linalg.splu`) and one step of iterative refinement, or
with a sparse LU of the whole bordered matrix where J is singular (at a
fold); a factorisation by block elimination (which needs J regular).

The package's modules: :mod:`~granpde.analysis.continuation.arclength`
(:func:`trace`, its step-size control, folds and the
:class:`ContinuationResult`), :mod:`~granpde.analysis.continuation.tracer`
(the predictor and the corrector) and
:mod:`~granpde.analysis.continuation.bordered` (the bordered linear systems).
``granpde.analysis.continuation.trace`` is the function, never a module.
"""

from __future__ import annotations

from ...core.lazy import attach

#: the names offered here (the old ``continuation.py``'s, which code, tests and
#: docs import from ``granpde.analysis.continuation``) and the module of each,
#: loaded on first use
_EXPORTS = {
    "BandedMatrix": "bordered",
    "ContinuationResult": "arclength",
    "trace": "arclength",
    "STATUS": "arclength",
    "FAST_NEWTON": "arclength",
    "TARGET_NEWTON": "arclength",
    "MAX_GROWTH": "arclength",
    "step_factor": "arclength",
    "FAST_CHORD": "arclength",
    "CHORD_CONTRACTION": "tracer",
    "MAX_FACTORIZATIONS": "tracer",
    "MAX_TURN": "arclength",
    "END_FRACTION": "arclength",
    "check_step": "arclength",
    "check_max_points": "arclength",
    "ends_early": "arclength",
}

__getattr__, __dir__ = attach(__name__, _EXPORTS)
