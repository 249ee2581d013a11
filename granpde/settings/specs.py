"""The old single module of the solver settings, kept as a re-export: the
field machinery lives in :mod:`granpde.settings.fields`,
:class:`SteadySettings` in :mod:`granpde.settings.steady`,
:class:`RelaxSettings` in :mod:`granpde.settings.relax`, py-pde's solvers as
methods in :mod:`granpde.settings.pypde`, and the exceptions and
:class:`IgnoredOptionWarning` in :mod:`granpde.core.errors`.

``from granpde.settings.specs import RelaxSettings`` and the rest keep
working; new code imports from :mod:`granpde.settings`. It has no
``__all__``: its names are the other modules' (each listed there).
"""

from __future__ import annotations

from ..core.errors import IgnoredOptionWarning as IgnoredOptionWarning
from ..core.errors import SettingsError as SettingsError
from ..core.errors import SettingsTypeError as SettingsTypeError
from .fields import FAMILIES as FAMILIES
from .fields import FieldSpec as FieldSpec
from .fields import SettingsBase as SettingsBase
from .fields import method_family as method_family
from .pypde import pypde_methods as pypde_methods
from .pypde import solver_class as solver_class
from .pypde import solver_option_names as solver_option_names
from .relax import MAX_STEPS as MAX_STEPS
from .relax import RELAX_METHODS as RELAX_METHODS
from .relax import RelaxSettings as RelaxSettings
from .steady import FALLBACK_TIME as FALLBACK_TIME
from .steady import STEADY_METHODS as STEADY_METHODS
from .steady import SteadySettings as SteadySettings
