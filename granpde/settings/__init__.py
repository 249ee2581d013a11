"""Solver settings: :class:`SteadySettings` and :class:`RelaxSettings`, frozen
and validated, each field declared once by a ``FieldSpec`` (`specs`).

The public names of ``granpde.settings.specs`` are offered here, loaded on
first use.
"""

from ..core.lazy import attach

__getattr__, __dir__ = attach(__name__, {}, modules=("specs",))
