"""The one errors module: every exception and warning of granpde.

:class:`NumericalError` is the base of every numerical failure granpde
reports, so that callers (and the command line, which exits with status 1
for them) tell a numerical failure from bad input by its class, never by its
message. :class:`RelaxationInterrupted` and :class:`Terminated` are not
failures: they are the user's Ctrl-C, SIGTERM or SIGHUP, a
``KeyboardInterrupt``. The old homes of the classes (``granpde.core.params``,
``granpde.studies.scene``, ...) import them back, so that old imports still
work.

=======================  ========================  =====================================
class                    bases                     raised (or warned) by
=======================  ========================  =====================================
NumericalError           RuntimeError              base of the numerical failures; a
                                                   collocation branch's start, fits
RelaxationError          NumericalError            ``granpde.relax``: blow-up, stall
FiniteVolumeSteadyError  NumericalError            the finite-volume steady Newton
                                                   (``relaxation.fv_steady``):
                                                   sensitivity, stability, finite-volume
                                                   branches
StabilityError           NumericalError            ``granpde.stability``: ARPACK did not
                                                   converge
SteadyStateError         NumericalError            ``granpde.solve_steady``
                                                   (``steady.solve``); the collocation
                                                   sensitivity
CollocationError         NumericalError             the collocation solver
                                                   (``steady.collocation``)
FallbackBudgetSpent      Exception                 ``steady.bvp.budgeted``: the
                                                   last resort's budget is spent
                                                   (``steady.solve`` makes it a
                                                   SteadyStateError)
BranchError              NumericalError            ``granpde.branch``: the continuation
                                                   failed (``partial`` holds the rest)
RelaxationInterrupted    KeyboardInterrupt         ``granpde.relax`` stopped by Ctrl-C,
                                                   SIGTERM or SIGHUP
Terminated               KeyboardInterrupt         SIGTERM or SIGHUP
                                                   (``core.interrupt``)
SettingsError            ValueError                every check of an argument or setting
                                                   (``core.checks``, the settings,
                                                   ``Params``)
SettingsTypeError        SettingsError, TypeError  the same checks: a value of the wrong
                                                   type
SceneError               ValueError                reading a scene file
                                                   (``studies.scene``)
SweepError               ValueError                a sweep's grid or options
                                                   (``studies.sweeps``)
FolderBusyError          ValueError                another run writes into an output
                                                   folder (``io.files``)
DatasetError             KeyError                  ``granpde.datasets``: an unknown name
DiskFullError            OSError                   writing an output: no room on the
                                                   device (``io.files``, the trackers)
ExecutorError            RuntimeError              the Dask executor of sweeps
                                                   (``studies.executor``)
ParameterWarning         UserWarning               ``Params`` outside the model's
                                                   physical range; sweeps, scenes,
                                                   branches, fits
PhysicalRangeWarning     ParameterWarning          a converged solution with phi outside
                                                   [0, 1]
                                                   (``core.params.check_physical``)
ToleranceWarning         UserWarning               ``granpde.solve_steady``: the error
                                                   estimate stays above ``tol``
IgnoredOptionWarning     UserWarning               the settings: an option that does not
                                                   apply to the chosen method
FitWarning               UserWarning               ``granpde.fit``, ``fit_joint``: a
                                                   suspicious fit, unread data columns
IdentifiabilityWarning   UserWarning               ``granpde.fit``, ``fit_joint``: data
                                                   that cannot determine a free
                                                   parameter
SteadyStateReached       FinishedSimulation        the compiled relaxation solvers: the
                                                   steady state is reached (py-pde's
                                                   end of a run, not a failure; defined
                                                   in ``relaxation.solver_base``: it
                                                   needs py-pde, too heavy here)
=======================  ========================  =====================================

Modules are named under ``granpde``. CollocationError, SteadyStateError,
ToleranceWarning, BranchError, FitWarning, IdentifiabilityWarning,
SettingsError, SettingsTypeError, IgnoredOptionWarning, DiskFullError and
FolderBusyError move here from their modules in the same pass
(``tests/core/test_errors.py`` lists the ones not yet here).

The outcomes (:data:`OUTCOMES`) are the one vocabulary of how a solver ended
on a case: :attr:`RelaxationError.reason` is one of them,
:attr:`SteadyStateError.outcome` maps its status code to one,
and the ``steady_status``/``relax_status`` of a case's row, of ``summary.json``
and of ``sweep.nc`` are them.

This module imports nothing of granpde and nothing heavy, so that ``import
granpde`` and the error handling of the command line stay light (the
modules that raise these classes import them from here, never the reverse).
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "NumericalError",
    "RelaxationError",
    "RelaxationInterrupted",
    "FiniteVolumeSteadyError",
    "StabilityError",
    "Terminated",
    "signal_name",
    "ParameterWarning",
    "PhysicalRangeWarning",
    "DatasetError",
    "ExecutorError",
    "SceneError",
    "SweepError",
    "OUTCOMES",
    "RELAX_FAILURES",
    "CONVERGED",
    "PHI_OUTSIDE",
    "NODE_LIMIT",
    "NO_STEADY_SOLUTION",
    "BLOW_UP",
    "RESIDUAL_STALL",
    "ERROR",
    "SettingsError",
    "SettingsTypeError",
    "IgnoredOptionWarning",
    "DiskFullError",
    "FolderBusyError",
    "FitWarning",
    "IdentifiabilityWarning",
    "BranchError",
    "STATUS_NODE_LIMIT",
    "STATUS_SINGULAR",
    "STATUS_BC",
    "STATUS_NONFINITE",
    "STATUS_UNPHYSICAL",
    "STATUS_OUTCOMES",
    "ToleranceWarning",
    "SteadyStateError",
    "FallbackBudgetSpent",
    "CollocationError",
]

#: a result with phi in [0, 1]
CONVERGED = "converged"
#: a converged result with phi outside [0, 1]: the model's answer, outside its
#: physical range; or a steady solve stopped early because phi left [0, 1]
#: along its continuation (SteadyStateError status 5)
PHI_OUTSIDE = "phi leaves [0, 1]"
#: the steady solver's mesh would need more than ``max_nodes``
NODE_LIMIT = "node limit"
#: any other failure of the steady solver
NO_STEADY_SOLUTION = "no steady solution"
#: the relaxation's state became non-finite, or no step kept phi > 0
BLOW_UP = "blow-up"
#: the relaxation did not become steady (``t_max``, ``max_steps``, a failed
#: implicit step)
RESIDUAL_STALL = "residual stall"
#: any other exception: a bug
ERROR = "error"
#: every outcome a solver can have on a case
OUTCOMES = (
    CONVERGED,
    PHI_OUTSIDE,
    NODE_LIMIT,
    NO_STEADY_SOLUTION,
    BLOW_UP,
    RESIDUAL_STALL,
    ERROR,
)
#: the outcomes a :class:`RelaxationError` can have (its ``reason``)
RELAX_FAILURES = (BLOW_UP, RESIDUAL_STALL)


class NumericalError(RuntimeError):
    """A solver failed numerically: no convergence, blow-up, NaN."""


class RelaxationError(NumericalError):
    """The relaxation failed numerically: a blow-up (NaN, phi <= 0) or a stall.

    Attributes:
        t: time of the failure.
        y: position of the offending value (None if not local).
        quantity: what failed (``"phi"``, ``"U"``, ``"residual"``, ``"time step"``).
        reason: the outcome, one of :data:`RELAX_FAILURES` (``"blow-up"``,
            ``"residual stall"``); the message and ``detail`` say more.
        partial: the frames stored so far, as a Dataset (set by :func:`granpde.relax`).
        partial_path: the file that holds them (None: not written), set by
            :func:`granpde.relax` with ``out``.
    """

    def __init__(
        self, reason: str, t: float, y: float | None, quantity: str, detail=""
    ):
        self.partial_path = None
        if reason not in RELAX_FAILURES:
            msg = (
                f"RelaxationError reason {reason!r} is not an outcome of a failed "
                f"relaxation; allowed: {', '.join(map(repr, RELAX_FAILURES))}"
            )
            raise ValueError(msg)
        self.reason, self.t, self.y, self.quantity = reason, t, y, quantity
        self.partial = None
        where = "" if y is None else f" at y={y:.4g}"
        msg = f"relaxation failed ({reason}): {quantity}{where}, t={t:.6g}"
        if detail:
            msg += f"; {detail}"
        super().__init__(msg)


class FiniteVolumeSteadyError(NumericalError):
    """No steady state of the finite-volume system: Newton's method
    (:func:`granpde.relaxation.fv_steady.newton`) did not converge, or the Jacobian of
    the steady system is singular. The finite-volume counterpart of
    :class:`SteadyStateError`.

    Attributes:
        n: cells of the grid.
        reason: why (no convergence in so many steps, a non-finite iterate,
            phi <= 0 and where, a singular Jacobian).
        last_step: max-norm of the last Newton step (nan if none).
        outcome: always ``"no steady solution"`` (:data:`NO_STEADY_SOLUTION`).
    """

    outcome = NO_STEADY_SOLUTION

    def __init__(self, msg: str, *, n: int, reason: str, last_step=float("nan")):
        self.n, self.reason, self.last_step = int(n), reason, float(last_step)
        super().__init__(msg)


class RelaxationInterrupted(KeyboardInterrupt):
    """The user stopped the relaxation (Ctrl-C, SIGTERM, SIGHUP): not a
    numerical failure.

    Attributes:
        t: time reached.
        signum: the signal that stopped it (2, SIGINT: Ctrl-C).
        partial: the frames stored so far, as a Dataset (set by :func:`granpde.relax`).
        partial_path: the file that holds them (None: not written), set by
            :func:`granpde.relax` with ``out``.
    """

    def __init__(self, t: float, signum: int = 2):
        self.t, self.signum = t, int(signum)
        self.partial = None
        self.partial_path = None
        by = "the user" if self.signum == 2 else signal_name(self.signum)
        super().__init__(f"relaxation interrupted by {by} at t={t:.6g}")


def signal_name(signum: int) -> str:
    """``"SIGTERM"`` for 15 (the number if it has no name)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived: stop like Ctrl-C
    (:mod:`granpde.core.interrupt`).

    Attributes:
        signum: the signal's number.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"{signal_name(signum)} received")


# --- errors module, sensitivity/stability, studies, datasets, params (wco) ---


class StabilityError(NumericalError):
    """The eigen-solver of :func:`granpde.stability` did not converge (a failed
    steady state is a :class:`FiniteVolumeSteadyError`)."""


class ParameterWarning(UserWarning):
    """Parameters are valid but outside the model's physical range."""


class PhysicalRangeWarning(ParameterWarning):
    """A converged solution leaves the physical range (phi outside [0, 1])."""


class DatasetError(KeyError):
    """An unknown data set name (:mod:`granpde.datasets`)."""

    def __str__(self) -> str:  # KeyError quotes its message otherwise
        return str(self.args[0])


class ExecutorError(RuntimeError):
    """The scheduler could not be reached, the cluster not started, or its
    workers died running a task again and again (``KilledWorker``)."""


class SceneError(ValueError):
    """A scene file is invalid; the message names the file and the key."""


class SweepError(ValueError):
    """The sweep's grid or options are invalid."""


# --- settings, checks and files (granpde.core.checks, granpde.settings,
# granpde.io) ---
class SettingsError(ValueError):
    """An argument or solver setting has a bad value; the message names it,
    the value and what is allowed.

    Raised by the one validation of :mod:`granpde.core.checks` (and the
    settings fields' rules, which call it), with the message
    ``"owner: name=value is not allowed: must be ..."``.

    Attributes:
        name: the argument or field (None for an unknown-option error).
        value: the value given.
        allowed: what it allows.
    """

    def __init__(self, msg: str, name=None, value=None, allowed: str = ""):
        super().__init__(msg)
        self.name, self.value, self.allowed = name, value, allowed


class SettingsTypeError(SettingsError, TypeError):
    """A value of the wrong kind (None, a bool or text for a number, ...): a
    :class:`SettingsError` that is a ``TypeError`` too."""


class IgnoredOptionWarning(UserWarning):
    """An option was given that does not apply to the chosen method."""


def free_space(folder: str | os.PathLike) -> int | None:
    """Bytes free for this user in ``folder`` (None if it cannot be measured)."""
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def format_bytes(nbytes: float) -> str:
    """Bytes as every message writes them, to a tenth of the unit without a
    trailing ``.0``: 512 B, 8.2 kB, 820 MB, 1 GB, 3.2 GB, 1.1 TB; the unit
    is chosen after the rounding (999,950 bytes: 1 MB, not 1000 kB)."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        # this unit where the one below would write 1000 or more (bytes are
        # written whole, the others to a tenth)
        if round(nbytes / scale * 1e3, 0 if unit == "kB" else 1) >= 1000:
            return f"{nbytes / scale:.1f}".removesuffix(".0") + f" {unit}"
    return f"{nbytes:.0f} B"


class DiskFullError(OSError):
    """No room on the device for an output (``errno`` ENOSPC).

    ``filename`` is the output, ``strerror`` says how much room it needs (when
    known) and how much is free, so the command line's one line names both.

    Args:
        path: the output that did not fit.
        need: its size in bytes (None: not known).
        free: free bytes in its folder (default: measured now).
        more_than: ``need`` is a lower bound (a file whose size is known only
            once written, such as a figure, did not fit in ``need`` bytes).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        need: int | None,
        free: int | None = None,
        more_than: bool = False,
    ):
        if free is None:
            free = free_space(Path(path).parent)
        room = "?" if free is None else format_bytes(free)
        size = None if need is None else format_bytes(need)
        if need is None:
            text = f"no space left on device ({room} free)"
        elif more_than:
            text = f"no space left on device: it needs more than the {size} left"
        else:
            text = f"no space left on device: it needs {size}, {room} free"
        super().__init__(errno.ENOSPC, text, str(path))
        self.need, self.free, self.more_than = need, free, more_than

    def __reduce__(self):  # OSError pickles its args, not these
        return (type(self), (self.filename, self.need, self.free, self.more_than))


class FolderBusyError(ValueError):
    """Another running granpde process writes into the output folder."""


# --- analysis: fit, branch ---
class IdentifiabilityWarning(UserWarning):
    """The data cannot determine some of the free parameters."""


class FitWarning(UserWarning):
    """A fit that converged but looks suspicious (at a bound, starts that
    disagree, a chi-square too large or too small for the given sigma), or
    data columns that are not read."""


class BranchError(NumericalError):
    """The continuation failed; ``partial`` holds the branch up to the last
    good point (a Dataset, ``status = "failed"``), or None if no point
    converged."""

    def __init__(self, msg: str, partial: xr.Dataset | None = None):
        super().__init__(msg)
        self.partial = partial


# --- steady ---
#: status codes of a failed steady solve, as in scipy's ``BVPResult.status``
STATUS_NODE_LIMIT = 1  # the mesh would need more than max_nodes
STATUS_SINGULAR = 2  # singular Jacobian in the Newton iteration
STATUS_BC = 3  # the boundary conditions could not be met to tolerance
STATUS_NONFINITE = 4  # the iterate became non-finite (granpde's own code)
#: the continuation failed after phi had left [0, 1] along it (collocation)
STATUS_UNPHYSICAL = 5
#: the outcome (:data:`OUTCOMES`) of each status code
STATUS_OUTCOMES = {
    STATUS_NODE_LIMIT: NODE_LIMIT,
    STATUS_SINGULAR: NO_STEADY_SOLUTION,
    STATUS_BC: NO_STEADY_SOLUTION,
    STATUS_NONFINITE: NO_STEADY_SOLUTION,
    STATUS_UNPHYSICAL: PHI_OUTSIDE,
}


class ToleranceWarning(UserWarning):
    """A collocation result whose error estimate stays above ``tol``: Newton's
    corrections stalled at round-off amplified by the conditioning and the
    estimate stopped falling (``docs/steady.md``). The result and its honest
    ``attrs["error_estimate"]`` are returned."""


class SteadyStateError(NumericalError):
    """The steady boundary-value problem could not be solved.

    Attributes:
        params: the parameters of the failed solve.
        reason: scipy's message or the continuation's failure.
        status: why, as a code: 1 node limit, 2 singular Jacobian, 3 boundary
            conditions not met (scipy's ``BVPResult.status``; also the
            collocation's last resort out of its budget, ``fallback_solves``
            or ``fallback_time``), 4
            non-finite iterate, 5 the continuation stopped after phi had left
            [0, 1] along it (collocation's early stop).
        nodes: mesh size of the last attempt.
        continuation_steps: solves of the continuation (0 if none was tried).
        outcome: the status as an outcome (:data:`STATUS_OUTCOMES`):
            ``"node limit"``, ``"no steady solution"`` or (status 5)
            ``"phi leaves [0, 1]"``.
    """

    def __init__(
        self,
        params,
        reason: str,
        status: int = STATUS_SINGULAR,
        nodes: int = 0,
        continuation_steps: int = 0,
    ):
        self.params = params
        self.reason = reason
        self.status = int(status)
        self.nodes = int(nodes)
        self.continuation_steps = int(continuation_steps)
        if self.status not in STATUS_OUTCOMES:
            msg = (
                f"SteadyStateError status {self.status} unknown; "
                f"allowed: {sorted(STATUS_OUTCOMES)}"
            )
            raise ValueError(msg)
        self.outcome = STATUS_OUTCOMES[self.status]
        super().__init__(f"solve_steady did not converge for {params!r}: {reason}")


class FallbackBudgetSpent(Exception):
    """The budget of collocation's last resort
    (:class:`granpde.steady.bvp.FallbackBudget`: ``fallback_solves`` runs or
    ``fallback_time`` seconds) is spent; the message names the setting.
    Raised inside :func:`granpde.steady.bvp.budgeted` and turned into a
    :class:`SteadyStateError` (status 3) by :func:`granpde.solve_steady`:
    not a numerical failure of its own."""


class CollocationError(NumericalError):
    """A collocation solve (:mod:`granpde.steady.collocation`) did not
    converge; :func:`granpde.solve_steady` reports it as a
    :class:`SteadyStateError` with the same status.

    Args:
        msg: why.
        status: 1 node limit, 2 singular Jacobian, 3 no convergence, 4
            non-finite iterate or no local solution, 5 the continuation's
            early stop (phi left [0, 1]); the codes of
            :class:`SteadyStateError`.
        nodes: nodes of the mesh it failed on (None: not known where it was
            raised, e.g. inside one Newton solve; the adaptive solve fills it
            in).
        continuation_steps: continuation solves before it.
        correction: the size of Newton's last correction where a Newton
            iteration failed (None: not a Newton failure); how far from
            converging it stopped.

    Attributes:
        status, nodes, continuation_steps, correction: as the arguments.
    """

    def __init__(
        self,
        msg: str,
        status: int,
        nodes: int | None = None,
        continuation_steps: int = 0,
        correction: float | None = None,
    ):
        super().__init__(msg)
        self.status = int(status)
        self.nodes = None if nodes is None else int(nodes)
        self.continuation_steps = int(continuation_steps)
        self.correction = None if correction is None else float(correction)
