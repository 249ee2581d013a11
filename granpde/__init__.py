"""granpde: gravity-driven granular flow between inclined plates.

The continuum model of Wu, Aubry, Antaki & Massoudi, solved two independent
ways: :func:`solve_steady` (a steady boundary-value solver, scipy) and
:func:`relax` (a transient relaxation on a py-pde grid), compared with
:func:`compare`.
"""

from .compare import compare
from .fit import FitResult, FitWarning, IdentifiabilityWarning, fit
from .params import ParameterWarning, Params
from .pde import RelaxationError
from .relax import relax
from .sensitivity import sensitivity
from .steady import SteadyStateError, solve_steady
from .sweeps import SweepError, sweep

__all__ = [
    "Params",
    "ParameterWarning",
    "solve_steady",
    "SteadyStateError",
    "relax",
    "RelaxationError",
    "compare",
    "sweep",
    "SweepError",
    "sensitivity",
    "fit",
    "FitResult",
    "FitWarning",
    "IdentifiabilityWarning",
]
__version__ = "0.1.0"
