"""The old home of the kernels' warm-up, kept as a re-export: what numba's
cache holds and the compiling notice are :mod:`granpde.core.kernel_cache`
(no numba import: the command line's notice comes before its imports), the
compiling itself :mod:`granpde.studies.warmup` (which :func:`granpde.run_scene`
calls too), loaded here on first use so that ``granpde --help`` imports no
solver. It has no ``__all__``: its names are the other modules'.
"""

from __future__ import annotations

from ..core.kernel_cache import COMPILE_SECONDS as COMPILE_SECONDS
from ..core.kernel_cache import NOTICE as NOTICE
from ..core.kernel_cache import PARTS as PARTS
from ..core.kernel_cache import _source as _source
from ..core.kernel_cache import announce as announce
from ..core.kernel_cache import free_core as free_core
from ..core.kernel_cache import probably_uncached as probably_uncached

#: the names of :mod:`granpde.studies.warmup` offered here too, imported when
#: first touched
_LAZY = ("SIDE", "compile_kernels", "uncached_parts")


def __getattr__(name: str):
    # PEP 562: the solver imports wait until the warm-up is used
    if name in _LAZY:
        from ..studies import warmup

        return getattr(warmup, name)
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)
