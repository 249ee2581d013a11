"""Calibration: parameters fitted to measured steady profiles, with error bars.

Weighted least squares (:func:`scipy.optimize.least_squares`, trust-region
reflective, within the physical bounds of :class:`~granpde.core.params.Params`) on
the steady model, with the exact sensitivities of :func:`granpde.sensitivity`
as the Jacobian. By default (``method="collocation"``) the model is the
collocation solution of :func:`granpde.solve_steady`, its profiles and
derivatives evaluated at the data's positions from its piecewise polynomials;
with ``method="finite-volume"`` it is the steady state of the relaxation's
discrete system at ``n`` cells, whose profiles reach the data's positions by
linear interpolation (U between faces, phi between cell centres, extrapolated
linearly over the half cells next to the plates), as accurate as that
discretisation (second order) and keeping the Jacobian exact. See
``docs/calibration.md``.

The package's modules, one part of the job each:

* :mod:`~granpde.analysis.fit.data`: the data reader (:func:`load_profile_data`);
* :mod:`~granpde.analysis.fit.problem`: bounds, starts and the weighted
  least-squares problem;
* :mod:`~granpde.analysis.fit.solve`: :func:`fit` itself, its option checks
  and search;
* :mod:`~granpde.analysis.fit.result`: :class:`FitResult`;
* :mod:`~granpde.analysis.fit.diagnostics`: identifiability and the notes;
* :mod:`~granpde.analysis.fit.joint`: :func:`fit_joint`, several cases at once,
  on the cases of :mod:`~granpde.analysis.fit.cases`.

Names: ``granpde.analysis.fit.fit`` is the *function* :func:`fit` (offered
here, from its module), never a module: no module of this package is named
``fit``, so that importing one cannot rebind the attribute (``from
granpde.analysis.fit import fit`` and a monkeypatch of
``granpde.analysis.fit.fit`` both mean the function). The function lives in
:mod:`~granpde.analysis.fit.solve`; the command line imports it from this
package when it runs, so a monkeypatch of ``granpde.analysis.fit.fit``
reaches it.
"""

from __future__ import annotations

from ...core.lazy import attach

#: the names offered here (the old ``fit.py``'s and ``fit_joint.py``'s, which the
#: command line, tests and docs import from ``granpde.analysis.fit``) and the
#: module of each, loaded on first use; the warnings are
#: :mod:`granpde.core.errors`'s
_EXPORTS = {
    "fit": "solve",
    "FitResult": "result",
    "FitWarning": "data",
    "IdentifiabilityWarning": "diagnostics",
    "PHYSICAL_BOUNDS": "problem",
    "MAX_DATA_ROWS": "data",
    "MAX_STARTS": "solve",
    "SIGMA_NAMES": "data",
    "load_profile_data": "data",
    "sigma_names": "data",
    "interpolation_matrix": "problem",
    "identifiability": "diagnostics",
    "fit_joint": "joint",
    "JointFitResult": "joint",
    "JointCase": "cases",
    "make_case": "cases",
    "predict": "cases",
    "profile_errors": "cases",
}

__getattr__, __dir__ = attach(__name__, _EXPORTS)
