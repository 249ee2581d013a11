"""The relaxation as a py-pde PDE (granpde.relaxation.pde): its rate is the
compiled operator in py-pde's state storage."""

from __future__ import annotations

import numpy as np
from helpers.state import random_data

from granpde import Params
from granpde.relaxation.discretization import coefficients, evaluate
from granpde.relaxation.grid import make_grid, make_state, state_to_z, z_to_state
from granpde.relaxation.pde import GranularFlowPDE, rate_data


def test_rate_data_is_the_operator_in_the_state_storage():
    n = 16
    data = random_data(n, 1)
    coef = coefficients(Params(alpha_deg=80.0, M2=94.0))
    z = state_to_z(data)
    f = np.empty_like(z)
    evaluate(z, coef, f, np.empty((2, n - 1)))
    expected = np.zeros_like(data)
    z_to_state(f, expected)
    np.testing.assert_array_equal(rate_data(data, coef), expected)
    pde = GranularFlowPDE(Params(alpha_deg=80.0, M2=94.0))
    state = make_state(make_grid(n), pde.params)
    state.data[...] = data
    np.testing.assert_array_equal(pde.evolution_rate(state).data, expected)
