"""The steady boundary-value problem: `solve` (:func:`solve_steady`, the
dispatch by method and scipy's ``solve_bvp`` path), `collocation` (the default
method: spectral elements with Newton's method and an error estimate) and
`homotopy` (the easy neighbour of a hard parameter set and the path to it).

The public names of ``granpde.steady.solve`` (``solve_steady``,
``SteadyStateError``, ...) are offered here too, loaded on first use.
"""

from ..core.lazy import attach

__getattr__, __dir__ = attach(__name__, {}, modules=("solve",))
