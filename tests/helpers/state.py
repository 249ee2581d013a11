"""Random staggered states of the relaxation (phi at cell centres, U at
faces, U = 0 at the bottom plate), for the tests of its grid and PDE."""

from __future__ import annotations

import numpy as np


def random_data(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    data = np.empty((2, n))
    data[0] = rng.uniform(0.2, 0.6, n)
    data[1] = rng.uniform(-0.1, 0.1, n)
    data[1, 0] = 0.0
    return data
