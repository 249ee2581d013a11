"""Branches of steady states: the steady flow as one parameter moves.

:func:`branch` follows the steady state of :class:`~granpde.core.params.Params`
as the parameter ``name`` moves from its value in ``params`` to ``stop``, by
pseudo-arclength continuation (:func:`granpde.analysis.continuation.trace`), so it
goes round folds (turning points, where the steady state stops existing on
one side) and goes on along the other side. At every point it records the
profiles, the measures that sweeps record (peak U, its position, phi at the
plates) and the leading growth rate of the relaxation there
(:func:`granpde.analysis.linear_stability.spectrum`), so the stable and
unstable parts of a branch can be told apart.

The steady problem is an adapter with the interface of the collocation
steady solver (``granpde.steady.collocation``: ``residual(z, params)``,
``jacobian(z, params)``, ``profiles(z, y)``, ``error_estimate(z, params)``):

* :class:`CollocationSteady`, the steady solver's accurate discretisation,
  when ``granpde.steady.collocation`` is there. Where the branch is a graph
  over the parameter, its points come from the *fast part*
  (:mod:`~granpde.analysis.branch.fast`: a quadratic predictor, then the
  collocation's own reduced Newton at the predicted parameter value,
  :meth:`CollocationSteady.solve_near`); near a fold :func:`trace` takes
  over on a mesh fixed along a segment. Where the error estimate exceeds
  ``remesh_tol`` the branch is re-solved on a new mesh at that point and
  continued from there;
* :class:`FiniteVolumeSteady`, the relaxation's staggered finite-volume
  steady system on ``n`` cells (``f(z) = 0`` with ``mean(phi) = N``, second
  order in 1/n), otherwise or on request (``method="finite-volume"``).

The package's modules, one part of the job each:

* :mod:`~granpde.analysis.branch.driver`: :func:`branch` itself, its checks
  and the traced segments;
* :mod:`~granpde.analysis.branch.base`: the adapter interface
  (:data:`METHODS`, :func:`make_steady_problem`), the budget, the parameters
  at a point;
* :mod:`~granpde.analysis.branch.collocation`: :class:`CollocationSteady`;
* :mod:`~granpde.analysis.branch.finite_volume`: :class:`FiniteVolumeSteady`;
* :mod:`~granpde.analysis.branch.fast`: the fast part between folds;
* :mod:`~granpde.analysis.branch.dataset`: the branch's Dataset and growth
  rates.

Names: ``granpde.analysis.branch.branch`` is the *function* :func:`branch`
(offered here, from its module), never a module: no module of this package
is named ``branch``, so that importing one cannot rebind the attribute. The
command line imports it from this package when it runs. The tunable
constants of the fast part (``FAST_MAX_STEP``, ...) are read where they are
used, in :mod:`~granpde.analysis.branch.fast`: patch them there.
"""

from __future__ import annotations

from ...core.lazy import attach

#: the names offered here (the old ``branch.py``'s, which the command line, tests
#: and docs import from ``granpde.analysis.branch``) and the module of each,
#: loaded on first use; ``BranchError`` is :mod:`granpde.core.errors`'s
_EXPORTS = {
    "branch": "driver",
    "BranchError": "driver",
    "FiniteVolumeSteady": "finite_volume",
    "CollocationSteady": "collocation",
    "make_steady_problem": "base",
    "METHODS": "base",
    "MAX_TIME": "base",
    "MAX_VALUE": "driver",
    "TRACE_SHARE": "base",
    "NEAR_NEWTON_TOL": "collocation",
    "REMESH_TOL_FRACTION": "collocation",
    "FAST_MAX_STEP": "fast",
    "FAST_MIN_SLOPE": "fast",
}

__getattr__, __dir__ = attach(__name__, _EXPORTS)
