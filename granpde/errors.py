"""The base of every numerical failure granpde reports.

:class:`~granpde.steady.SteadyStateError`, :class:`~granpde.pde.RelaxationError`
and the failures of the sensitivity and fit solvers derive from
:class:`NumericalError`, so that callers (and the command line, which exits
with status 1 for them) tell a numerical failure from bad input by its class,
never by its message.
"""

from __future__ import annotations

__all__ = ["NumericalError"]


class NumericalError(RuntimeError):
    """A solver failed numerically: no convergence, blow-up, NaN."""
