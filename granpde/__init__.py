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

import importlib
import sys
import types

from ._version import __version__

#: every public name of the package and the module that defines it
_EXPORTS = {
    "Params": "params",
    "ParameterWarning": "params",
    "PhysicalRangeWarning": "params",
    "SteadySettings": "settings",
    "RelaxSettings": "settings",
    "SettingsError": "limits",
    "SettingsTypeError": "limits",
    "IgnoredOptionWarning": "settings",
    "solve_steady": "steady",
    "SteadyStateError": "steady",
    "ToleranceWarning": "steady",
    "relax": "relax",
    "RelaxationError": "errors",
    "RelaxationInterrupted": "errors",
    "NumericalError": "errors",
    "FiniteVolumeSteadyError": "errors",
    "compare": "compare",
    "run_case": "case",
    "CaseResult": "case",
    "sweep": "sweeps",
    "SweepError": "sweeps",
    "Executor": "executor",
    "ExecutorError": "executor",
    "Scene": "scene",
    "SceneError": "scene",
    "load_scene": "scene",
    "run_scene": "runner",
    "write_netcdf": "storage",
    "sensitivity": "sensitivity",
    "fit": "fit",
    "FitResult": "fit",
    "fit_joint": "fit_joint",
    "JointFitResult": "fit_joint",
    "FitWarning": "fit",
    "IdentifiabilityWarning": "fit",
    "stability": "stability",
    "StabilityError": "stability",
    "branch": "branch",
    "BranchError": "branch",
    "trace": "continuation",
    "ContinuationResult": "continuation",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    """Load a public name (or a submodule) on first use."""
    module = _EXPORTS.get(name)
    if module is not None:
        value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
        globals()[name] = value
        return value
    if not name.startswith("_"):
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"{__name__}.{name}":
                raise  # the submodule exists but an import inside it failed
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


class _Package(types.ModuleType):
    """The package's module type: a public name wins over a submodule's.

    Importing a submodule binds it as an attribute of the package. Seven of
    them share their name with the function they define (``relax``,
    ``compare``, ``sensitivity``, ``fit``, ``fit_joint``, ``stability``,
    ``branch``); without
    this guard, importing
    ``granpde.relax`` from anywhere would shadow :func:`granpde.relax` by the
    module. The submodule stays in ``sys.modules`` as usual.
    """

    def __setattr__(self, name: str, value) -> None:
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
