"""The one error measure of two profiles (granpde.core.norms)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granpde.core.norms import combined_error, profile_error, relative


def test_known_differences():
    U_ref = np.array([0.0, 2.0, 1.0])
    eU, ephi = profile_error(U_ref + [0.0, 0.4, -0.2], [0.5, 0.5, 0.6], U_ref, 0.5)
    assert math.isclose(eU, 0.4 / 2.0, rel_tol=1e-15)  # 2.4 - 2 in round-off
    assert math.isclose(ephi, 0.1, rel_tol=1e-15)
    worst = combined_error(U_ref + [0.0, 0.4, 0.0], 0.5, U_ref, 0.5)
    assert math.isclose(worst, 0.2, rel_tol=1e-15)


def test_zero_velocity_convention():
    # U* = 0: 0 where U equals it, else an unbounded relative error
    assert profile_error([0.0, 0.0], [0.3, 0.4], [0.0, 0.0], [0.3, 0.4]) == (0.0, 0.0)
    assert profile_error([0.0, 1e-300], [0.3, 0.4], [0.0, 0.0], [0.3, 0.4])[0] == (
        math.inf
    )
    assert relative(0.0, 0.0) == 0.0 and relative(1.0, 0.0) == math.inf
    rows = relative(np.array([0.0, 2.0]), 0.0)
    assert rows.tolist() == [0.0, math.inf]
    # per row: the phi part of a row without velocity difference stays
    U = np.zeros((2, 3))
    U[1, 1] = 1.0
    phi = np.full((2, 3), 0.5)
    d = combined_error(U, phi + [[0.0], [0.1]], np.zeros((2, 3)), phi, axis=1)
    assert d[0] == 0.0 and d[1] == math.inf


def test_compare_uses_it():
    from granpde.analysis import comparison

    assert comparison.profile_error is profile_error


def test_profile_error_on_known_differences():
    U_ref = np.array([0.0, 2.0, 4.0])
    eU, ephi = profile_error(U_ref + [0.0, 0.4, -0.2], [0.5, 0.5, 0.6], U_ref, 0.5)
    assert eU == pytest.approx(0.1) and ephi == pytest.approx(0.1)
    # U_ref = 0: no error where U is 0 too, an unbounded one where it is not
    assert profile_error([0.0], [0.3], [0.0], [0.3]) == (0.0, 0.0)
    assert profile_error([1.0], [0.3], [0.0], [0.3]) == (math.inf, 0.0)
