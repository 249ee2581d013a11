"""The old single module of every figure, kept as a re-export: the figures
now live one kind to a module of :mod:`granpde.plotting` (``profiles``,
``spacetime``, ``animation``, ``sweep``, ``bench``, ``calibration``,
``stability``, ``tracker``; ``backend`` and ``labels`` are shared).

``from granpde.plotting.figures import plot_profiles`` and the rest keep
working; new code imports from :mod:`granpde.plotting`. It has no
``__all__``: its names are the other modules' (each listed there).
"""

from __future__ import annotations

from .animation import ANIMATION_SUFFIXES as ANIMATION_SUFFIXES
from .animation import write_animation as write_animation
from .backend import DPI as DPI
from .backend import has_display as has_display
from .bench import OUTCOME_COLOURS as OUTCOME_COLOURS
from .bench import plot_stress_map as plot_stress_map
from .bench import plot_work_precision as plot_work_precision
from .calibration import plot_fit as plot_fit
from .calibration import plot_sensitivity as plot_sensitivity
from .labels import PHI_LABEL as PHI_LABEL
from .labels import SYMBOLS as SYMBOLS
from .labels import T_LABEL as T_LABEL
from .labels import U_LABEL as U_LABEL
from .labels import Y_LABEL as Y_LABEL
from .labels import all_params_line as all_params_line
from .labels import case_caption as case_caption
from .labels import symbols as symbols
from .profiles import N_MARKERS as N_MARKERS
from .profiles import plot_profiles as plot_profiles
from .spacetime import plot_residual as plot_residual
from .spacetime import plot_spacetime as plot_spacetime
from .stability import plot_branch as plot_branch
from .stability import plot_stability as plot_stability
from .sweep import plot_sweep_maps as plot_sweep_maps
from .tracker import FrameInterrupts as FrameInterrupts
from .tracker import ProfilePlotTracker as ProfilePlotTracker
from .tracker import __getattr__ as _tracker_getattr


def __getattr__(name: str):
    # PEP 562: the deprecated LivePlotTracker (granpde.plotting.tracker)
    if name == "LivePlotTracker":
        return _tracker_getattr(name)
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)
