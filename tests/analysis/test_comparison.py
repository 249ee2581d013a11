"""granpde.analysis.comparison: compare, on the one error measure of two profiles."""

from __future__ import annotations

import numpy as np
import pytest

import granpde
from granpde import Params, RelaxSettings, SteadySettings, run_case
from granpde.core.norms import profile_error
from granpde.studies.cases import (
    CASES,
)

# --- moved from test_vocabulary.py ---


SMALL = RelaxSettings(n=32, keep_trajectory=False)


@pytest.fixture(scope="module")
def both():
    """One case with both solvers (the row has every entry)."""
    return run_case(Params(), SteadySettings(), SMALL)


def test_profile_error_is_the_one_measure_of_compare(both):
    relaxed, steady = both.relaxed, both.steady
    c = granpde.compare(relaxed, steady)
    spline = granpde.steady.solve.SteadyInterpolant(steady)
    last = relaxed.isel(t=-1)
    eU, ephi = profile_error(
        last.U.values,
        last.phi.values,
        spline.U(last.y_face.values),
        spline.phi(last.y.values),
        U_scale=np.max(np.abs(steady.U.values)),
    )
    assert (eU, ephi) == (float(c.diff_max_rel_U), float(c.diff_max_phi))


def test_compare_at_zero_velocity_is_exact_not_nan():
    # alpha = 0: U = 0 in both solutions; the old measure gave NaN here
    case = run_case(CASES["alpha0"], SteadySettings(), SMALL)
    assert case.row["diff_max_rel_U"] == 0.0
