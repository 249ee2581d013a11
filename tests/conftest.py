"""Shared fixtures: one cached steady solve per parameter set and tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from granpde import Params, solve_steady

#: uniform evaluation grid for profiles (the solver's C1 interpolant is sampled)
FINE_Y = np.linspace(-1.0, 1.0, 4001)


@pytest.fixture(scope="session")
def fine_y() -> np.ndarray:
    return FINE_Y


@pytest.fixture(scope="session")
def steady():
    """``steady(params, tol=None, method=None)``: a steady solution on ``FINE_Y``,
    cached (None: the SteadySettings default).

    Many tests look at the same figure cases; solving each once keeps the
    suite fast. The returned Dataset must not be modified.
    """
    cache: dict[tuple, object] = {}

    def solve(params: Params, tol: float | None = None, method: str | None = None):
        key = (params, tol, method)
        if key not in cache:
            options = {k: v for k, v in (("tol", tol), ("method", method)) if v}
            cache[key] = solve_steady(params, y=FINE_Y, **options)
        return cache[key]

    return solve
