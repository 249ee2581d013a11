"""The compiled solvers' base (granpde.relaxation.solver_base): its
logging filter and the deferred Ctrl-C."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading

import pytest
from helpers import ROOT
from pde.solvers import EulerSolver

from granpde import Params
from granpde.core.interrupt import DeferredInterrupt
from granpde.relaxation.grid import make_grid, make_state
from granpde.relaxation.pde import GranularFlowPDE
from granpde.relaxation.solvers import BandedRosenbrockSolver

CONTROLLER = "pde.solvers.controller"
TRACKER_TIME = "Spent more time on handling trackers (1.0 s) than on the simulation"


def controller_filters_after(code: str) -> int:
    """Number of filters on py-pde's controller logger after ``code`` ran in a
    fresh interpreter."""
    probe = (
        f"import logging\n{code}\nprint(len(logging.getLogger({CONTROLLER!r}).filters))"
    )
    # a process: a fresh interpreter (what importing does to logging)
    out = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        check=True,
        timeout=120,
    )
    return int(out.stdout.split()[-1])


def test_importing_the_solvers_leaves_py_pde_logging_alone():
    assert (
        controller_filters_after("import granpde.relaxation.solvers, granpde.relax")
        == 0
    )


def test_a_compiled_solver_quiets_the_tracker_time_warning_once():
    p = Params()
    solver = BandedRosenbrockSolver(GranularFlowPDE(p))
    state = make_state(make_grid(16), p)
    logger = logging.getLogger(CONTROLLER)
    solver.make_stepper(state)
    solver.make_stepper(state)
    ours = [
        f
        for f in logger.filters
        if type(f).__module__ == "granpde.relaxation.solver_base"
    ]
    assert len(ours) == 1
    record = logging.LogRecord(
        CONTROLLER, logging.WARNING, "", 0, TRACKER_TIME, (), None
    )
    other = logging.LogRecord(CONTROLLER, logging.WARNING, "", 0, "other", (), None)
    assert not ours[0].filter(record)
    assert ours[0].filter(other)


needs_default_sigint = pytest.mark.skipif(
    threading.current_thread() is not threading.main_thread()
    or signal.getsignal(signal.SIGINT) is not signal.default_int_handler,
    reason="needs Python's default SIGINT handler in the main thread",
)


@needs_default_sigint
def test_ctrl_c_is_deferred_for_a_compiled_solver_only():
    p = Params()
    compiled = BandedRosenbrockSolver(GranularFlowPDE(p))
    with DeferredInterrupt(compiled) as ctrl_c:
        assert compiled.interrupt is ctrl_c
        assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    assert compiled.interrupt is None
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    explicit = EulerSolver(GranularFlowPDE(p))
    with DeferredInterrupt(explicit):
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert not hasattr(explicit, "interrupt")


# --- moved from test_input_edges.py ---
