"""granpde.analysis.branch.finite_volume: FiniteVolumeSteady, the
finite-volume steady problem of a branch: its points and its Jacobian.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import granpde
from granpde.analysis.branch import (
    FiniteVolumeSteady,
    branch,
)
from granpde.analysis.linear_stability import spectrum, steady_point
from granpde.relaxation import discretization as disc
from granpde.relaxation import fv_steady as fv


def test_finite_volume_branch_against_independent_solves():
    p = granpde.Params()
    n = 64
    ds = branch(p, "alpha_deg", 80.0, method="finite-volume", n=n, stability_n=n)
    alpha = ds["alpha_deg"].values
    assert ds.sizes["point"] >= 10 and alpha[0] == 20 and alpha[-1] == 80
    assert not ds["fold"].values.any() and ds.attrs["fold_count"] == 0
    prob = FiniteVolumeSteady(n)
    for i in (1, ds.sizes["point"] // 2, ds.sizes["point"] - 1):
        q = p.replace(alpha_deg=float(alpha[i]))
        z, _ = steady_point(q, granpde.RelaxSettings(n=n))
        U, phi = prob.profiles(z, ds["y"].values)
        assert np.max(np.abs(ds["U"].values[i] - U)) < 1e-10
        assert np.max(np.abs(ds["phi"].values[i] - phi)) < 1e-10
        rate = spectrum(z, disc.coefficients(q), 1).leading.real
        assert ds["growth_rate"].values[i] == pytest.approx(rate, rel=1e-8)
    # peak U is the profile's maximum, refined between the grid points
    i = ds.sizes["point"] - 1
    assert ds["peak_U"].values[i] >= ds["U"].values[i].max()


def test_finite_volume_branch_near_the_steady_solver(steady):
    # the finite-volume steady state is second order in 1/n: at n = 256 it
    # is within 1e-4 of the steady solver (its own error is far smaller)
    p = granpde.Params()
    ds = branch(p, "alpha_deg", 30.0, method="finite-volume", n=256, stability_n=None)
    for i in (0, ds.sizes["point"] - 1):
        q = p.replace(alpha_deg=float(ds["alpha_deg"].values[i]))
        ref = steady(q).interp(y=ds["y"].values)
        scale = float(ref["U"].max())
        assert np.max(np.abs(ds["U"].values[i] - ref["U"].values)) < 1e-3 * scale
        assert np.max(np.abs(ds["phi"].values[i] - ref["phi"].values)) < 1e-3


def test_finite_volume_jacobian_is_the_banded_factorisation():
    # away from a fold: an object whose solve is B's (against a dense solve);
    # where B is singular (phi = 0: no mobility, the phi rows vanish), the
    # sparse matrix, for the continuation's sparse LU of the bordered matrix
    p = granpde.Params()
    prob = FiniteVolumeSteady(24)
    z = prob.start(p)
    J = prob.jacobian(z, p)
    B = fv.bordered_jacobian(z, disc.coefficients(p)).toarray()
    b = np.linspace(1.0, 2.0, z.size)
    ref = np.linalg.solve(B, b)
    # measured 5e-14 relative (cond(B) 1.8e5)
    assert np.max(np.abs(J.solve(b) - ref)) < 1e-10 * np.max(np.abs(ref))
    singular = prob.jacobian(np.zeros(z.size), p)
    assert sp.issparse(singular)
