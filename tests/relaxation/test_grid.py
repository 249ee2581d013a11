"""The staggered grid (granpde.relaxation.grid): the state storage and the
interleaved unknowns, the faces."""

from __future__ import annotations

import numpy as np
from helpers.state import random_data

from granpde.relaxation.grid import face_position, faces, state_to_z, z_to_state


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
