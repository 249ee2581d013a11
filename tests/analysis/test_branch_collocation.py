"""granpde.analysis.branch.collocation: CollocationSteady, the collocation
steady problem of a branch: its Jacobian and its points.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import granpde
from granpde.analysis.branch import (
    branch,
)
from granpde.core.params import PhysicalRangeWarning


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


def test_a_re_solve_from_a_degree_24_mesh_starts_at_the_cold_degree():
    # the dilute corner (M2 = 94, alpha = 90, G = 10): from 16 elements of
    # degree 24 at N = 0.0911, solve_z's own start from that mesh refined by
    # splitting only, to 448 elements (32261 unknowns; 0.44 s, and each
    # bordered LU of the branch 0.94 s) before the driver capped the degree
    # at the cold solve's (measured: 1349 unknowns, a cold solve 1157); the
    # adapter's re-solve starts on the
    # same edges at the cold solve's degree: 917 unknowns (a cold solve has
    # 1085), its estimate within the mesh tolerance
    from granpde.analysis.branch import CollocationSteady
    from granpde.steady import collocation as col

    p = granpde.Params(M2=94, alpha_deg=90, G=10, N=0.0911)
    q = p.replace(N=0.0933)
    steady = CollocationSteady()
    z = steady.start(p)
    P = steady.problem
    P24 = col.make_problem(p, col.Mesh(P.mesh.edges, 24))
    z24 = col.newton(P24, P.transfer(z, P24), p)
    s = steady.settings.replace(tol=steady.mesh_tol)
    # solve_z's own start from that mesh fits at the cold degree too
    sol = col.solve_z(q, s, initial=(P24, z24))
    assert sol.z.size < 1500 and sol.problem.mesh.degree <= 16
    steady.problem = P24
    zq = steady.start(q, z24)
    assert zq.size < 1500 and steady.problem.mesh.degree <= 24
    assert steady.estimate <= steady.mesh_tol
    ref = granpde.solve_steady(q, y=np.linspace(-1, 1, 101))
    U, phi = steady.profiles(zq, ref["y"].values)
    assert np.max(np.abs(phi - ref["phi"].values)) < 1e-8
    assert np.max(np.abs(U - ref["U"].values)) < 1e-8 * float(ref["U"].max())


def test_the_dilute_corner_branch_in_N_reaches_its_end():
    # issue 27's corner: before, its budget (30 s) was spent after 7 points
    # (meshes of 32261 unknowns, every point by trace); now 139 points by the
    # fast part, 1.2 s CPU against 2.8 s for the independent solves. Points
    # agree with them to 4.6e-11 in U / max U and 2.5e-9 in phi (measured over
    # all points; target 1e-8 as the other branches)
    # (phi exceeds 1 from N = 0.40 on: the points are marked unphysical)
    p = granpde.Params(M2=94, alpha_deg=90, G=10, N=0.05)
    with pytest.warns(PhysicalRangeWarning, match="phi leaves"):
        ds = branch(p, "N", 0.65, stability_n=None)
    N = ds["N"].values
    assert N[-1] == 0.65 and np.all(np.diff(N) > 0) and N.size < 200
    assert float(ds["error_estimate"].max()) < 1e-8
    for i in (1, N.size // 2, N.size - 1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PhysicalRangeWarning)
            ref = granpde.solve_steady(p.replace(N=float(N[i])), y=ds["y"].values)
        scale = float(ref["U"].max())
        assert np.max(np.abs(ds["U"].values[i] - ref["U"].values)) < 1e-8 * scale
        assert np.max(np.abs(ds["phi"].values[i] - ref["phi"].values)) < 1e-8


def test_steady_settings_of_the_bvp_method_are_refused():
    """SteadySettings(method="bvp") was swapped for collocation silently (its
    tol 1e-7, solve_bvp's residual tolerance, taken as the collocation's
    error): a ValueError before any solve, naming the field and the value."""
    bvp = granpde.SteadySettings(method="bvp")
    with pytest.raises(ValueError, match=r"^branch: settings.method='bvp' does not"):
        branch(granpde.Params(), "N", 0.42, settings=bvp, stability_n=None)
