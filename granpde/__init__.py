"""granpde: gravity-driven granular flow between inclined plates.

The continuum model of Wu, Aubry, Antaki & Massoudi, solved two independent
ways: :func:`solve_steady` (a steady boundary-value solver, scipy) and
:func:`relax` (a transient relaxation on a py-pde grid), compared with
:func:`compare`. Solver settings are :class:`SteadySettings` and
:class:`RelaxSettings`; :func:`run_case` is the per-case pipeline that scenes,
sweeps and the stress harness share.
"""

__version__ = "0.2.0"

from .case import CaseResult, run_case  # noqa: E402
from .compare import compare  # noqa: E402
from .errors import NumericalError  # noqa: E402
from .fit import FitResult, FitWarning, IdentifiabilityWarning, fit  # noqa: E402
from .params import ParameterWarning, Params  # noqa: E402
from .pde import RelaxationError, RelaxationInterrupted  # noqa: E402
from .relax import relax  # noqa: E402
from .sensitivity import sensitivity  # noqa: E402
from .settings import (  # noqa: E402
    IgnoredOptionWarning,
    RelaxSettings,
    SettingsError,
    SteadySettings,
)
from .steady import SteadyStateError, solve_steady  # noqa: E402
from .sweeps import SweepError, sweep  # noqa: E402

__all__ = [
    "Params",
    "ParameterWarning",
    "SteadySettings",
    "RelaxSettings",
    "SettingsError",
    "IgnoredOptionWarning",
    "solve_steady",
    "SteadyStateError",
    "relax",
    "RelaxationError",
    "NumericalError",
    "RelaxationInterrupted",
    "compare",
    "run_case",
    "CaseResult",
    "sweep",
    "SweepError",
    "sensitivity",
    "fit",
    "FitResult",
    "FitWarning",
    "IdentifiabilityWarning",
]
