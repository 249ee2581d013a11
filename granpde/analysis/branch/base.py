"""The common parts of a branch: the steady-problem adapters' interface
(:data:`METHODS`, :func:`make_steady_problem`), the time and memory budget,
and the parameters at a point of the branch.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from ...core.checks import (
    AVAILABLE_FRACTION,
    BRANCH_TIME,
    available_bytes,
    real,
)
from ...core.errors import IgnoredOptionWarning
from ...core.params import (
    ParameterWarning,
    Params,
    caller_stacklevel,
)
from ...settings.steady import SteadySettings
from ..continuation import (
    ContinuationResult,
)
from .collocation import CollocationSteady
from .finite_volume import FiniteVolumeSteady

__all__ = [
    "METHODS",
    "MAX_TIME",
    "TRACE_SHARE",
    "make_steady_problem",
]

#: the default time budget of a branch in seconds (limits.BRANCH_TIME)
MAX_TIME = BRANCH_TIME
#: the share of ``max_time`` the tracing may take; the growth rates of its
#: points (about 10 ms each at n = 128) have the rest
TRACE_SHARE = 0.8


#: the steady discretisations :func:`branch` can follow
METHODS = ("auto", "collocation", "finite-volume")
#: the methods of a steady problem object (the adapter interface)
_INTERFACE = (
    "start",
    "residual",
    "jacobian",
    "profiles",
    "error_estimate",
    "needs_remesh",
)


def make_steady_problem(
    method="auto", *, settings: SteadySettings | None = None, n: int | None = None
):
    """The continuation problem of ``method`` (see :data:`METHODS`), or
    ``method`` itself if it is a problem object (it has ``start``,
    ``residual``, ``jacobian``, ``profiles``, ``error_estimate`` and
    ``needs_remesh`` like :class:`FiniteVolumeSteady`).

    ``settings`` applies to collocation only and ``n`` (cells; default 256)
    to finite volumes only; given where it does not apply (a problem object
    takes neither), it is dropped with an
    :class:`~granpde.core.errors.IgnoredOptionWarning` naming it.
    """
    if not isinstance(method, str):
        missing = [a for a in _INTERFACE if not callable(getattr(method, a, None))]
        if missing:
            msg = (
                f"method={method!r} is neither one of {', '.join(METHODS)} nor a "
                f"steady problem (it lacks {', '.join(missing)})"
            )
            raise TypeError(msg)
        _ignored(_name(method), settings=settings, n=n)
        return method
    if method not in METHODS:
        msg = f"method={method!r} is not allowed: one of {', '.join(METHODS)}"
        raise ValueError(msg)
    if method in ("collocation", "auto"):
        _ignored("collocation", n=n)
        return CollocationSteady(settings)
    _ignored("finite-volume", settings=settings)
    return FiniteVolumeSteady(256 if n is None else n)


def _ignored(method: str, **options) -> None:
    """An IgnoredOptionWarning for the ``options`` given (not None) that the
    steady problem of ``method`` does not take: never dropped silently."""
    given = [name for name, value in options.items() if value is not None]
    if given:
        msg = (
            f"branch: option(s) {', '.join(given)} do not apply to method "
            f"{method!r} and are ignored"
        )
        warnings.warn(msg, IgnoredOptionWarning, stacklevel=caller_stacklevel())


class _Budget:
    """The time and memory budget of a branch: :meth:`spent` says whether it
    is spent and keeps the first reason (:attr:`reason`). The tracing may
    use :data:`TRACE_SHARE` of the time, the growth rates the rest."""

    def __init__(self, t0: float, max_time, max_memory):
        self.t0 = t0
        self.max_time = real("max_time", max_time, 0.0, math.inf, "(]", "branch")
        rss = _rss()
        if max_memory is None:
            max_memory = rss + AVAILABLE_FRACTION * available_bytes()
        self.max_memory = real("max_memory", max_memory, 0.0, math.inf, "(]", "branch")
        self.reason: str | None = None
        self._memory_spent = False
        self._checked = -math.inf  # when the resident memory was last read

    def spent(self, share: float = TRACE_SHARE) -> bool:
        """Whether ``share`` of the time, or the memory, is spent (the memory
        read at most ten times a second: the check runs at every residual of
        a corrector)."""
        if self._memory_spent:
            return True
        now = time.perf_counter()
        if now - self.t0 > share * self.max_time:
            self.reason = self.reason or (
                f"its time budget was spent (max_time={self.max_time:g} s, "
                f"{TRACE_SHARE:.0%} of it for the tracing)"
            )
            return True
        if now - self._checked > 0.1:
            self._checked = now
            rss = _rss()
            if rss > self.max_memory:
                self._memory_spent = True
                self.reason = self.reason or (
                    f"its memory budget was spent (max_memory="
                    f"{self.max_memory / 1e9:.3g} GB, {rss / 1e9:.3g} GB resident)"
                )
        return self._memory_spent


def _rss() -> float:
    """The resident memory of this process in bytes."""
    import psutil

    return float(psutil.Process().memory_info().rss)


def _failed(message: str) -> ContinuationResult:
    """A failure of the branch as a ContinuationResult without points (as
    trace's status 2), carrying ``message``."""
    return ContinuationResult(*(np.zeros(0),) * 9, 2, message, False)


class _ParameterAt:
    """``at(value)``: the start parameters with the branch's parameter set to
    ``value`` (their ParameterWarnings silenced), kept for the values asked
    again (Params checks every field: worth keeping)."""

    def __init__(self, params: Params, name: str):
        self.params, self.name = params, name
        self.cache: dict[float, Params] = {}

    def __call__(self, value: float) -> Params:
        value = float(value)
        if value not in self.cache:
            if len(self.cache) > 64:
                self.cache.clear()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ParameterWarning)
                self.cache[value] = self.params.replace(**{self.name: value})
        return self.cache[value]


def _name(problem) -> str:
    return str(getattr(problem, "name", type(problem).__name__))
