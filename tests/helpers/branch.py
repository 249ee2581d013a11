"""A toy steady problem with a closed-form branch, for granpde.branch's tests."""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp


class CircleInG:
    """A toy steady problem with a closed-form branch in G: a state z (one
    number) on the circle z^2 + (G - 3)^2 = 1, folds at G = 2 and G = 4;
    profiles U = z (1 - y^2), phi = 0.5 + 0.1 z y."""

    name = "circle"

    def __init__(self, nan_above=math.inf, remesh_at=None):
        self.nan_above, self.remesh_at, self.starts = nan_above, remesh_at, []

    def start(self, params, z0=None):
        self.starts.append(params.G)
        z = math.sqrt(max(1 - (params.G - 3) ** 2, 0.0))
        return np.array([-z if not self.starts[1:] else self._side * z])

    def residual(self, z, params):
        if params.G > self.nan_above:
            return np.array([np.nan])
        return np.array([z[0] ** 2 + (params.G - 3) ** 2 - 1])

    def jacobian(self, z, params):
        return sp.csr_matrix([[2 * z[0]]])

    def profiles(self, z, y):
        return z[0] * (1 - y**2), 0.5 + 0.1 * z[0] * y

    def error_estimate(self, z, params):
        return math.nan

    def needs_remesh(self, z, params):
        if self.remesh_at is not None and z[0] > self.remesh_at:
            self._side = 1.0
            self.remesh_at = None  # once
            return True
        return False
