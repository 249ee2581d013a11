"""Sensitivities of the steady profiles to the parameters.

:func:`sensitivity` differentiates a steady state exactly, by the implicit
function theorem, on one of two discretisations:

* :mod:`~granpde.analysis.sensitivity.collocation`: the converged collocation
  solution of :func:`granpde.solve_steady` (``method="collocation"``, the
  default), with an error estimate per derivative from degree + 4;
* :mod:`~granpde.analysis.sensitivity.finite_volume`: the relaxation's
  staggered finite-volume steady system (``method="finite-volume"``, the
  second opinion), and the front :func:`sensitivity` with the settings
  (:func:`method_settings`) and the Dataset of either method;
* :mod:`~granpde.analysis.sensitivity.terms`: what both share, the stresses'
  derivatives by the model's coefficients and the arrays of a sensitivity.

Names: ``granpde.analysis.sensitivity.sensitivity`` is the *function*
(offered here from its module, loaded on first use), never a module: no module
of this package is named ``sensitivity``, so importing one cannot rebind it.
"""

from __future__ import annotations

from ...core.lazy import attach

#: the names offered here (those the command line, tests and docs import from
#: ``granpde.analysis.sensitivity``) and the module of each
_EXPORTS = {
    "sensitivity": "finite_volume",
    "steady_state": "finite_volume",
    "steady_sensitivities": "finite_volume",
    "parameter_derivatives": "finite_volume",
    "relax_settings": "finite_volume",
    "method_settings": "finite_volume",
    "METHODS": "finite_volume",
    "make_sensitivity_dataset": "finite_volume",
    "bordered_residual": "finite_volume",
    "bordered_jacobian": "finite_volume",
    "NORMALISATION": "finite_volume",
    "collocation_jacobian": "collocation",
    "collocation_parameter_derivatives": "collocation",
    "collocation_derivatives": "collocation",
    "collocation_sensitivities": "collocation",
    "CollocationSensitivity": "collocation",
    "profile_derivatives": "collocation",
    "SteadySensitivity": "terms",
    "stress_derivative": "terms",
    "check_names": "terms",
}

__getattr__, __dir__ = attach(__name__, _EXPORTS)
