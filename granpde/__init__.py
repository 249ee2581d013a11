"""granpde: gravity-driven granular flow between inclined plates.

The continuum model of Wu, Aubry, Antaki & Massoudi, solved two independent
ways: :func:`solve_steady` (a steady boundary-value solver: by default
spectral-element collocation with Newton's method, ``method="collocation"``;
scipy's ``solve_bvp`` with ``method="bvp"``) and
:func:`relax` (a transient relaxation on a py-pde grid), compared with
:func:`compare`. Solver settings are :class:`SteadySettings` and
:class:`RelaxSettings`; :func:`run_case` is the per-case pipeline that scenes,
sweeps and the stress harness share.

The names below are loaded on first use (PEP 562, as scipy does): ``import
granpde`` imports none of numba, py-pde, xarray, scipy, dask or matplotlib, so
that the command line answers ``--help`` at once. ``granpde.relax`` and the
like import their module when first touched.
"""

from ._version import __version__
from .core.deprecation import install_moved_modules
from .core.lazy import attach

#: every public name of the package and the module that defines it
_EXPORTS = {
    "Params": "core.params",
    "ParameterWarning": "core.errors",
    "PhysicalRangeWarning": "core.errors",
    "SteadySettings": "settings.steady",
    "RelaxSettings": "settings.relax",
    "SettingsError": "core.errors",
    "SettingsTypeError": "core.errors",
    "IgnoredOptionWarning": "core.errors",
    "solve_steady": "steady.solve",
    "SteadyStateError": "steady.solve",
    "ToleranceWarning": "steady.solve",
    "relax": "relaxation.run",
    "RelaxationError": "core.errors",
    "RelaxationInterrupted": "core.errors",
    "NumericalError": "core.errors",
    "FiniteVolumeSteadyError": "core.errors",
    "compare": "analysis.comparison",
    "run_case": "studies.case",
    "CaseResult": "studies.case",
    "sweep": "studies.sweeps",
    "SweepError": "core.errors",
    "Executor": "studies.executor",
    "ExecutorError": "core.errors",
    "Scene": "studies.scene",
    "SceneError": "core.errors",
    "load_scene": "studies.scene",
    "run_scene": "studies.runner",
    "write_netcdf": "io.netcdf",
    "sensitivity": "analysis.sensitivity.finite_volume",
    "fit": "analysis.fit",
    "FitResult": "analysis.fit",
    "fit_joint": "analysis.fit.joint",
    "JointFitResult": "analysis.fit.joint",
    "FitWarning": "core.errors",
    "IdentifiabilityWarning": "core.errors",
    "stability": "analysis.linear_stability",
    "StabilityError": "core.errors",
    "branch": "analysis.branch",
    "BranchError": "core.errors",
    "trace": "analysis.continuation",
    "ContinuationResult": "analysis.continuation",
}

__all__ = ["__version__", *_EXPORTS]

__getattr__, __dir__ = attach(__name__, _EXPORTS)

# the flat module paths before the subpackages (granpde.collocation, ...):
# importable for one more release, with a DeprecationWarning
install_moved_modules(__name__, _EXPORTS)
del attach, install_moved_modules
