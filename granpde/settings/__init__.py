"""Solver settings: :class:`SteadySettings` (`steady`) and
:class:`RelaxSettings` (`relax`), frozen and validated, each field declared
once by a ``FieldSpec`` (`fields`: the specs, their rules and the one
coercion of a settings value, ``check_field``; ``resolve``, the one way an
entry point turns its ``settings`` and keyword overrides into a settings
object); py-pde's solvers as relaxation methods (`pypde`).

The public names are offered here, loaded on first use; the other names of
the old ``granpde.settings.specs`` through it.
"""

from ..core.lazy import attach

#: each public name and the module that defines it
EXPORTS = {
    "SteadySettings": "steady",
    "STEADY_METHODS": "steady",
    "RelaxSettings": "relax",
    "RELAX_METHODS": "relax",
    "FieldSpec": "fields",
    "SettingsBase": "fields",
    "pypde_methods": "pypde",
    "solver_class": "pypde",
    "solver_option_names": "pypde",
}

__getattr__, __dir__ = attach(__name__, EXPORTS, modules=("specs",))
