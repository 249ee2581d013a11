"""Every figure (`figures`): profiles, animations, space-time, residual, sweep
maps, stress map, work-precision, sensitivities, fits, and the live tracker.

The public names of ``granpde.plotting.figures`` are offered here, loaded on
first use.
"""

from ..core.lazy import attach

__getattr__, __dir__ = attach(__name__, {}, modules=("figures",))
