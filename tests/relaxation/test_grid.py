"""The staggered grid (granpde.relaxation.grid): the state storage and the
interleaved unknowns, the faces."""

from __future__ import annotations

import numpy as np
from helpers.state import random_data

from granpde.relaxation.grid import (
    face_position,
    face_values,
    face_velocity,
    faces,
    state_to_z,
    z_to_state,
)


def test_state_and_unknowns_round_trip():
    data = random_data(9)
    z = state_to_z(data)
    assert z.shape == (17,)
    np.testing.assert_array_equal(z[0::2], data[0])
    np.testing.assert_array_equal(z[1::2], data[1, 1:])
    back = np.full_like(data, np.nan)
    z_to_state(z, back)
    np.testing.assert_array_equal(back, data)


def test_face_position_is_the_face_coordinate():
    n = 7
    np.testing.assert_allclose(
        [face_position(i, n) for i in range(n + 1)], faces(n), rtol=0, atol=1e-15
    )


def test_face_values_are_the_state_face_velocity():
    """U at the n + 1 faces from z is what the state storage gives: 0 at both
    plates, the interior faces' values between."""
    data = random_data(9)
    data[1, 0] = 0.0  # the bottom plate's stored value
    U = face_values(state_to_z(data))
    assert U.shape == (10,) and U[0] == U[-1] == 0.0
    np.testing.assert_array_equal(U, face_velocity(data))
