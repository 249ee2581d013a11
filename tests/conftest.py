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
    """``steady(params, tol=1e-7)``: a steady solution on ``FINE_Y``, cached.

    Many tests look at the same figure cases; solving each once keeps the
    suite fast. The returned Dataset must not be modified.
    """
    cache: dict[tuple[Params, float], object] = {}

    def solve(params: Params, tol: float = 1e-7):
        key = (params, tol)
        if key not in cache:
            cache[key] = solve_steady(params, tol=tol, y=FINE_Y)
        return cache[key]

    return solve
