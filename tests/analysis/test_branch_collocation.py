"""granpde.analysis.branch.collocation: CollocationSteady, the collocation
steady problem of a branch: its Jacobian and its points.
"""

from __future__ import annotations

import numpy as np

import granpde
from granpde.analysis.branch import (
    branch,
)


def test_collocation_adapter_jacobian_matches_the_exact_one():
    # the adapter's cheap Jacobian (constant rows once per mesh, node-local
    # rows by differences) against the collocation problem's exact one
    from granpde.analysis.branch import CollocationSteady

    p = granpde.Params(alpha_deg=35)
    col = CollocationSteady()
    z = col.start(p)
    exact = col.problem.jacobian(z, p).toarray()
    cheap = col.jacobian(z, p).toarray()
    assert np.max(np.abs(cheap - exact)) < 1e-7 * np.max(np.abs(exact))
    # and at another parameter value on the same mesh (alpha enters the rows)
    q = p.replace(alpha_deg=60)
    assert np.max(
        np.abs(col.jacobian(z, q).toarray() - col.problem.jacobian(z, q).toarray())
    ) < (1e-7 * np.max(np.abs(exact)))


def test_collocation_branch_points_match_independent_solves():
    p = granpde.Params()
    ds = branch(
        p, "alpha_deg", 40.0, method="collocation", stability_n=None, points=101
    )
    assert ds.attrs["method"] == "collocation" and ds.sizes["point"] >= 5
    assert float(ds["error_estimate"].max()) < 1e-8
    for i in (1, ds.sizes["point"] - 1):
        q = p.replace(alpha_deg=float(ds["alpha_deg"].values[i]))
        ref = granpde.solve_steady(q, y=ds["y"].values)
        scale = float(ref["U"].max())
        assert np.max(np.abs(ds["U"].values[i] - ref["U"].values)) < 1e-8 * scale
        assert np.max(np.abs(ds["phi"].values[i] - ref["phi"].values)) < 1e-8
