"""Every figure, one kind to a module: profiles (`profiles`), space-time and
residual (`spacetime`), animations (`animation`), sweep maps (`sweep`), the
stress map and work-precision (`bench`), sensitivities and fits
(`calibration`), spectra and branches (`stability`), and the live tracker
(`tracker`); `backend` (the Agg figure and its atomic save) and `labels`
(axis labels, the paper's symbols, captions) are shared.

Every function that writes a file draws on a bare
:class:`matplotlib.figure.Figure` with an Agg canvas, so it never touches
pyplot's global state and works without a display; only
:class:`ProfilePlotTracker` with ``show=True`` uses pyplot. matplotlib is
imported inside the functions, so ``import granpde`` stays fast.

The public names are offered here, loaded on first use (each from its own
module); the other names of the old ``granpde.plotting.figures`` through it.
"""

from ..core.lazy import attach

#: each public name and the module that defines it
EXPORTS = {
    "plot_profiles": "profiles",
    "plot_spacetime": "spacetime",
    "plot_residual": "spacetime",
    "write_animation": "animation",
    "plot_sweep_maps": "sweep",
    "plot_stress_map": "bench",
    "plot_work_precision": "bench",
    "plot_sensitivity": "calibration",
    "plot_fit": "calibration",
    "plot_stability": "stability",
    "plot_branch": "stability",
    "ProfilePlotTracker": "tracker",
    "FrameInterrupts": "tracker",
    "has_display": "backend",
    "symbols": "labels",
    "case_caption": "labels",
    "all_params_line": "labels",
}

__getattr__, __dir__ = attach(__name__, EXPORTS, modules=("figures",))
