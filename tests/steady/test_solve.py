"""The steady boundary-value solver: exact limits, residuals, accuracy, the paper.

Accuracy tests compare solutions through the solver's C1 interpolant evaluated
at common points (``solve_steady(p, y=...)``), never through mesh values.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
import xarray as xr
from helpers.steady import (
    BASE,
    LINEAR,
    NO_PROGRESS,
    STALLED,
    case,
    exact_linear,
    record_solve_bvp,
)
from scipy.integrate import cumulative_simpson, simpson

import granpde
from granpde import Params, PhysicalRangeWarning, SteadyStateError, solve_steady
from granpde.core import model
from granpde.core.errors import CollocationError
from granpde.steady import collocation as C
from granpde.steady import solve as front
from granpde.steady.bvp import make_first_order_system
from granpde.studies.cases import CASES, EXTREME_CASES
from granpde.studies.scene import load_scene
from granpde.studies.stress import case_params

RNG = np.random.default_rng(7)


def leaving_unit_interval(leaves: bool):
    """A context asserting the PhysicalRangeWarning of a solve where phi
    leaves [0, 1] (``leaves``), else nothing."""
    if leaves:
        return pytest.warns(PhysicalRangeWarning, match=r"phi leaves \[0, 1\]")
    return contextlib.nullcontext()


# ----------------------------------------------------------------------------------
# helpers on profiles sampled on a uniform grid
# ----------------------------------------------------------------------------------
def rel_err(ds, ref) -> tuple[float, float]:
    """Max error in U / max(U) and in phi between two solutions on one grid."""
    scale = max(float(np.abs(ref.U).max()), 1e-300)
    eU = float(np.abs(ds.U - ref.U).max()) / scale
    ephi = float(np.abs(ds.phi - ref.phi).max())
    return eU, ephi


def mean_phi(ds) -> float:
    """(1/2) * integral of phi by Simpson's rule on the (uniform, fine) sample."""
    return simpson(ds.phi.values, x=ds.y.values) / 2


def umax(ds) -> float:
    return float(ds.U.max())


def peak(ds) -> float:
    """Position of the velocity maximum: the sign change of U', interpolated."""
    y, d = ds.y.values, ds.dU_dy.values
    i = int(np.argmax(ds.U.values))
    i = min(max(i, 1), y.size - 2)
    j = i - 1 if d[i] < 0 else i  # U' changes sign in [y_j, y_j+1]
    assert d[j] >= 0 >= d[j + 1]
    return y[j] - d[j] * (y[j + 1] - y[j]) / (d[j + 1] - d[j])


def layer(ds, threshold) -> float:
    """Thickness of the region where phi > threshold (sedimentation layer)."""
    y = ds.y.values
    return float(np.count_nonzero(ds.phi.values > threshold)) * (y[1] - y[0])


def rms_nonuniformity(ds, N) -> float:
    return math.sqrt(simpson((ds.phi.values - N) ** 2, x=ds.y.values) / 2)


def decreasing(values) -> bool:
    return bool(np.all(np.diff(values) < 0))


def increasing(values) -> bool:
    return bool(np.all(np.diff(values) > 0))


# ----------------------------------------------------------------------------------
# 1. a closed-form limit
# ----------------------------------------------------------------------------------


def test_exact_linear_solution_is_a_solution():
    """The closed form itself: balances (by differencing), BCs and mean."""
    p = case(**LINEAR)
    y = np.linspace(-1, 1, 20001)
    U, phi = exact_linear(p, y)
    assert abs(U[0]) < 1e-14 and abs(U[-1]) < 1e-14
    assert simpson(phi, x=y) / 2 == pytest.approx(p.N, abs=1e-12)
    dU = np.gradient(U, y, edge_order=2)
    tau = 2 * p.B31 * (phi + phi**2) * dU
    res_x = np.gradient(tau, y, edge_order=2) + phi * p.g_x
    res_y = p.Bp * np.gradient(phi, y, edge_order=2) - phi * p.g_y
    assert np.abs(res_x[5:-5]).max() < 1e-6 * p.g_x
    assert np.abs(res_y[5:-5]).max() < 1e-6 * p.g_y


@pytest.mark.parametrize("alpha_deg", [10.0, 20.0, 45.0, 80.0])
@pytest.mark.parametrize("tol", [1e-7, 1e-9])
def test_matches_closed_form_limit(alpha_deg, tol):
    p = case(alpha_deg=alpha_deg, **LINEAR)
    y = np.linspace(-1, 1, 2001)
    U, phi = exact_linear(p, y)
    with leaving_unit_interval(phi.max() > 1):  # no compaction stress: phi > 1
        ds = solve_steady(p, tol=tol, y=y)
    eU = np.abs(ds.U.values - U).max() / U.max()
    ephi = np.abs(ds.phi.values - phi).max()
    bound = 1e-8 if tol == 1e-7 else 1e-10
    assert eU < bound and ephi < bound, (eU, ephi)


# ----------------------------------------------------------------------------------
# 2. the residual function and its Jacobian
# ----------------------------------------------------------------------------------
RHS_CASES = [
    BASE,
    case(alpha_deg=80, c=100),
    case(B31=0.5, B32=1.0, k=100.0, Br=-100.0, S=300.0),
    case(c=0.0, alpha_deg=45, k=0.0),
]


def random_states(p: Params, m: int = 60) -> np.ndarray:
    U = RNG.uniform(0, 0.1, m)
    w = RNG.uniform(-1.0, 1.0, m)
    # phi spread over the range, with many points inside the compaction step
    phi = np.concatenate(
        [RNG.uniform(0.02, 0.9, m // 2), p.phi_c + RNG.uniform(-2, 2, m - m // 2) / p.S]
    )
    Q = RNG.uniform(0, 2 * p.N, m)
    return np.array([U, w, phi, Q])


#: velocity scales s of the solver's scaled state [U/s, U'/s, phi, Q]: slow
#: (B32 = 20, G = 0.5 flows peak near 0.01), the base case (~0.1) and fast ones
SCALES = [0.003, 0.1, 1.0, 30.0]


def scaled_system(z, p: Params, scale: float, want_jac: bool = True):
    """f and df/dz (None without ``want_jac``) of the system the solver hands
    to ``solve_bvp`` (:func:`granpde.steady.bvp.make_first_order_system`)."""
    fun, jac = make_first_order_system(p, scale)
    z = np.ascontiguousarray(z, dtype=float)
    return fun(None, z), jac(None, z) if want_jac else None


def scaled(z, scale):
    """[U, U', phi, Q] -> the solver's state [U/s, U'/s, phi, Q]."""
    return z / np.array([scale, scale, 1.0, 1.0])[:, None]


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("p", RHS_CASES, ids=range(len(RHS_CASES)))
def test_rhs_satisfies_both_balances(p, scale):
    """Along the direction z' = f(z), d(tau)/dy and d(Tyy)/dy (differenced from
    the stress *values* only) balance gravity at random states."""
    z = random_states(p)
    f, _ = scaled_system(scaled(z, scale), p, scale, want_jac=False)
    assert np.all(np.isfinite(f))
    np.testing.assert_allclose(f[0] * scale, z[1], rtol=1e-15)  # U' = w
    np.testing.assert_array_equal(f[3], z[2])  # Q' = phi
    w, phi, dw, dphi = z[1], z[2], f[1] * scale, f[2]

    def tau(s):
        return model.tau(w + s * dw, phi + s * dphi, p.B31, p.B32, p.k)

    def Tyy(s):
        return model.Tyy(
            w + s * dw, phi + s * dphi, p.Bp, p.Br, p.c_normal, p.S, p.phi_c
        )

    e = 1e-7 / max(1.0, np.abs(dw).max(), np.abs(dphi).max())
    dtau = (tau(e) - tau(-e)) / (2 * e)
    dTyy = (Tyy(e) - Tyy(-e)) / (2 * e)
    size = np.abs(phi) * p.G + 1e-3
    assert np.all(np.abs(dtau + phi * p.g_x) < 1e-5 * size)
    assert np.all(np.abs(dTyy - phi * p.g_y) < 1e-5 * size)


@pytest.mark.parametrize("p", RHS_CASES, ids=range(len(RHS_CASES)))
def test_system_determinant_negative_for_nonnegative_c(p):
    """det[[tau_w, tau_phi], [Tyy_w, Tyy_phi]] < 0 whenever 2 M1 + M2 >= 0."""
    z = random_states(p, 400)
    w, phi = 4 * z[1], z[2]
    t = model.tau_derivs(w, phi, p.B31, p.B32, p.k)
    T = model.Tyy_derivs(w, phi, p.Bp, p.Br, p.c_normal, p.S, p.phi_c)
    det = t[1] * T[2] - t[2] * T[1]
    assert np.all(det < 0)


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("p", RHS_CASES, ids=range(len(RHS_CASES)))
def test_jacobian_matches_finite_differences(p, scale):
    """The kernel's Jacobian against central differences of its own f, in the
    scaled state the solver works in."""
    z = scaled(random_states(p), scale)
    f0, J = scaled_system(z, p, scale)
    for j in range(4):
        # phi steps resolve the compaction step, of width 1/S
        e = 1e-6 * (1.0 if j != 2 else 1.0 / max(1.0, p.S / 100.0))
        zp, zm = z.copy(), z.copy()
        zp[j] += e
        zm[j] -= e
        fd = (scaled_system(zp, p, scale)[0] - scaled_system(zm, p, scale)[0]) / (2 * e)
        size = np.abs(fd).max(axis=1, keepdims=True) + np.abs(f0).max() * 1e-3
        assert np.all(np.abs(J[:, j] - fd) <= 1e-5 * size), (
            j,
            np.abs(J[:, j] - fd).max(),
        )


# ----------------------------------------------------------------------------------
# 3. accuracy against tighter tolerances
# ----------------------------------------------------------------------------------
ACCURACY_CASES = {
    name: CASES[name] for name in ("fig2", "fig6", "fig7_k100", "fig9_G5")
}


@pytest.mark.parametrize("name", list(ACCURACY_CASES))
def test_error_decreases_with_tol_and_default_is_below_1e_8(name, steady):
    # solve_bvp's tolerance (method="bvp"): a residual, 10x above the error.
    # The reference is the other discretisation (collocation) at 1e-12: it
    # agrees with bvp at 1e-10 to 4e-13 on these cases, in 5-40 ms, not 0.5 s
    p = ACCURACY_CASES[name]
    ref = steady(p, 1e-12)
    loose, tight = steady(p, 1e-5, "bvp"), steady(p, 1e-7, "bvp")
    e5, e7 = rel_err(loose, ref), rel_err(tight, ref)
    assert e7[0] < e5[0] and e7[1] < e5[1]
    assert max(e7) < 1e-8, e7
    # the tighter tolerance is met by refining the mesh
    assert tight.attrs["nodes"] > loose.attrs["nodes"]


# ----------------------------------------------------------------------------------
# 4. the Dataset
# ----------------------------------------------------------------------------------
def test_dataset_contents_on_solver_mesh():
    ds = solve_steady(BASE)
    for v in (
        "U",
        "phi",
        "dU_dy",
        "dphi_dy",
        "viscosity",
        "tau",
        "Tyy",
        "N1",
        "N2",
        "h",
    ):
        assert ds[v].dims == ("y",)
        assert np.all(np.isfinite(ds[v].values))
    for name, value in BASE.as_dict().items():
        assert ds.attrs[name] == value
    for key in ("solver", "tol", "nodes", "max_residual", "converged", "wall_time"):
        assert key in ds.attrs
    assert "continuation_steps" in ds.attrs
    assert ds.attrs["converged"] == 1 and ds.attrs["tol"] == 1e-10  # the default
    assert ds.attrs["nodes"] == ds.sizes["y"]
    assert ds.attrs["max_residual"] < 1e-7
    assert ds.y.values[0] == -1.0 and ds.y.values[-1] == 1.0
    assert Params.from_attrs(ds.attrs) == BASE


def test_dataset_on_requested_points_and_derived_fields(steady, fine_y):
    ds = steady(BASE)
    np.testing.assert_array_equal(ds.y.values, fine_y)
    w, phi, p = ds.dU_dy.values, ds.phi.values, BASE
    np.testing.assert_allclose(ds.tau, model.tau(w, phi, p.B31, p.B32, p.k))
    np.testing.assert_allclose(
        ds.Tyy, model.Tyy(w, phi, p.Bp, p.Br, p.c_normal, p.S, p.phi_c)
    )
    np.testing.assert_allclose(ds.N1, -2 * p.M1 * (phi + phi**2) * w**2)
    np.testing.assert_allclose(ds.h, model.h(phi, p.S, p.phi_c))
    np.testing.assert_allclose(ds.viscosity * w, ds.tau, atol=1e-14)
    # dU_dy is the derivative of U (the interpolant is C1)
    np.testing.assert_allclose(
        np.gradient(ds.U.values, fine_y, edge_order=2), w, atol=1e-6 * np.abs(w).max()
    )


@pytest.mark.parametrize("p", [BASE, case(alpha_deg=80, c=100)], ids=["base", "c100"])
def test_integrated_balances_hold_on_the_profiles(p, steady):
    """tau(y) - tau(-1) = -G sin(a) Q(y) and Tyy(y) - Tyy(-1) = G cos(a) Q(y),
    with Q integrated independently of the solver's own Q.

    The stresses come from the interpolant's derivative U', accurate to about
    the collocation tolerance (1e-7) relative; 1e-6 leaves room for that."""
    ds = steady(p)
    y = ds.y.values
    Q = cumulative_simpson(ds.phi.values, x=y, initial=0.0)
    tau, Tyy = ds.tau.values, ds.Tyy.values
    assert np.abs(tau - tau[0] + p.g_x * Q).max() < 1e-6 * np.abs(tau).max()
    assert np.abs(Tyy - Tyy[0] - p.g_y * Q).max() < 1e-6 * np.abs(Tyy).max()


# ----------------------------------------------------------------------------------
# 5. symmetry, no flow, mean
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("c", [3.0, 100.0])
def test_vertical_channel_is_symmetric(c, steady):
    ds = steady(case(alpha_deg=90, c=c))
    U, phi = ds.U.values, ds.phi.values
    assert np.abs(U - U[::-1]).max() < 1e-8 * U.max()
    assert np.abs(phi - phi[::-1]).max() < 1e-8
    assert abs(peak(ds)) < 1e-6
    assert phi[0] > phi[phi.size // 2]  # particles move to the walls, not the centre


def test_horizontal_channel_has_no_flow(steady):
    ds = steady(case(alpha_deg=0))
    assert np.abs(ds.U.values).max() < 1e-12
    assert np.abs(ds.tau.values).max() < 1e-12
    assert np.all(ds.dphi_dy.values < 0)  # pure sedimentation: phi decreases upward


#: the figure cases where phi exceeds 1 at the bottom plate (Br = -0.1: a weak
#: compaction stress, outside the model's physical range)
WEAK = {case(Br=-0.1)}
MEAN_CASES = {
    "base": CASES["fig2"],
    "fig2-Br-0.1": case(Br=-0.1),
    "fig5-c100": CASES["fig5"],
    "fig10-N0.2": case(N=0.2),
    "fig10-N0.5": CASES["fig10_N0.5"],
    "alpha90": CASES["alpha90"],
}


@pytest.mark.parametrize("name", list(MEAN_CASES))
def test_mean_volume_fraction_is_N(name):
    # Simpson on 20001 points of the C1 interpolant: quadrature error < 1e-11
    # even in the S = 100 compaction step; the solution itself is accurate to
    # ~1e-9 at the default tolerance, so 1e-9 is the honest bound.
    p = MEAN_CASES[name]
    with leaving_unit_interval(p in WEAK):
        ds = solve_steady(p, y=np.linspace(-1, 1, 20001))
    assert mean_phi(ds) == pytest.approx(p.N, abs=1e-9)
    assert ds.U.values[0] == pytest.approx(0, abs=1e-14)
    assert ds.U.values[-1] == pytest.approx(0, abs=1e-14)


# ----------------------------------------------------------------------------------
# 6. convergence on every figure case and hard corners
# ----------------------------------------------------------------------------------
def _figure_cases() -> dict[str, Params]:
    """Every curve of the paper's figures: the cases of the packaged scenes."""
    out = {}
    for n in range(2, 11):
        scene = load_scene(f"fig{n}")
        for i, p in enumerate(scene.cases):
            out[f"fig{n}-{scene.label(i).replace(' ', '')}"] = p
    return out


FIGURES = _figure_cases()

HARD = {
    "c100-alpha80": CASES["fig5"],
    **{name: CASES[name] for name in ("G10", "alpha0", "alpha90")},
    **EXTREME_CASES,
}


def check_solution(ds, p):
    assert ds.attrs["converged"] == 1
    U, phi = ds.U.values, ds.phi.values
    assert np.all(np.isfinite(U)) and np.all(np.isfinite(phi))
    assert abs(U[0]) < 1e-12 and abs(U[-1]) < 1e-12
    assert np.all(phi > 0)
    if p.alpha_deg > 0:
        assert np.all(U[1:-1] > 0)  # the material flows down the incline
    assert mean_phi(ds) == pytest.approx(p.N, abs=1e-7)


@pytest.mark.parametrize("name", list(FIGURES))
def test_every_figure_case_converges(name, steady):
    with leaving_unit_interval(FIGURES[name] in WEAK):
        ds = steady(FIGURES[name])
    check_solution(ds, FIGURES[name])


@pytest.mark.parametrize("name", list(HARD))
def test_hard_corners_converge(name, steady):
    check_solution(steady(HARD[name]), HARD[name])


@pytest.mark.slow
def test_S_3000_with_G_10_converges():
    """The hardest corner combined, on a fine output grid. It once needed
    continuation; since the dilute layer's elements are split and R scaled
    (issue 27), it converges from the uniform start (0 continuation steps,
    measured), so the test asserts the solution, not the path."""
    p = case(S=3000.0, G=10.0)
    ds = solve_steady(p, y=np.linspace(-1, 1, 200001))
    check_solution(ds, p)


def test_S_3000_converges_on_a_moderate_mesh():
    p = case(S=3000.0)
    ds = solve_steady(p, y=np.linspace(-1, 1, 200001))
    check_solution(ds, p)
    # re-meshing from the iterate keeps the mesh small (170,000 nodes without)
    assert ds.attrs["nodes"] < 20_000
    # the sharper step caps phi closer to phi_c than S = 100 does
    assert abs(ds.phi.values.max() - p.phi_c) < 0.002


# ----------------------------------------------------------------------------------
# 7. failures and bad options
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("continuation", [False, True])
def test_unconvergeable_raises(continuation):
    p = BASE
    with pytest.raises(SteadyStateError) as err:
        solve_steady(p, max_nodes=41, continuation=continuation)
    assert err.value.params == p
    assert "nodes" in err.value.reason
    assert isinstance(err.value, RuntimeError)


@pytest.mark.parametrize("tol", [0.0, -1e-7, 1.0, 2.0])
def test_bad_tol(tol):
    with pytest.raises(ValueError, match="tol"):
        solve_steady(BASE, tol=tol)


def test_params_must_be_params():
    with pytest.raises(TypeError, match="Params"):
        solve_steady(BASE.as_dict())  # type: ignore[arg-type]


def test_default_params_are_base_case():
    ds = solve_steady(y=np.linspace(-1, 1, 11))
    assert Params.from_attrs(ds.attrs) == BASE


@pytest.mark.parametrize(
    "y", [[-1.5, 0.0, 1.0], [-1.0, 0.0, 1.2], [0.5, 0.0], np.zeros((2, 2))]
)
def test_bad_y(y):
    with pytest.raises(ValueError, match="y"):
        solve_steady(BASE, y=y)


def test_bad_max_nodes():
    with pytest.raises(ValueError, match="max_nodes"):
        solve_steady(BASE, max_nodes=5)


# ----------------------------------------------------------------------------------
# 8. the paper's qualitative claims (section 5, listed in docs/model.md)
# ----------------------------------------------------------------------------------
def sweep(steady, name, values, **fixed):
    return [steady(case(**{name: v}, **fixed)) for v in values]


def test_fig2_compaction(steady):
    Brs = (-0.1, -1.0, -10.0, -100.0)
    with leaving_unit_interval(True):  # Br = -0.1 (WEAK)
        sols = sweep(steady, "Br", Brs)
    # larger |Br|: lower phi at the bottom plate, larger peak velocity
    assert decreasing([s.phi.values[0] for s in sols])
    assert increasing([umax(s) for s in sols])
    for s in sols:
        # particles accumulate at the bottom; phi decreases from bottom to top;
        # the velocity peak is nearer the top plate
        assert np.all(s.dphi_dy.values < 0)
        assert peak(s) > 0
    # with Br = -10 the maximum phi near the bottom is (close to) phi_c
    phi10 = sols[2].phi.values
    assert phi10.argmax() == 0
    assert abs(phi10.max() - BASE.phi_c) < 0.01


def test_fig3_critical_fraction(steady):
    pcs = (0.6, 0.64, 0.68, 0.72)
    sols = sweep(steady, "phi_c", pcs)
    assert decreasing([umax(s) for s in sols])  # larger phi_c, slower
    # thinner sedimentation region (phi within 0.02 of phi_c) for larger phi_c
    assert decreasing([layer(s, pc - 0.02) for s, pc in zip(sols, pcs, strict=True)])
    for s, pc in zip(sols, pcs, strict=True):
        assert abs(s.phi.values[0] - pc) < 0.01


def test_fig4_normal_stresses_alpha20(steady):
    sols = sweep(steady, "c", (0.0, 3.0, 10.0, 30.0))
    assert decreasing([umax(s) for s in sols])
    assert increasing([s.phi.values[-1] for s in sols])  # more particles at the top
    bottom = [s.phi.values[0] for s in sols]
    assert max(bottom) - min(bottom) < 0.005  # bottom hardly changes


def test_fig5_normal_stresses_alpha80(steady):
    cs = (0.0, 3.0, 30.0, 100.0)
    sols = sweep(steady, "c", cs, alpha_deg=80)
    assert decreasing([umax(s) for s in sols])
    # more particles move towards both plates
    assert increasing([s.phi.values[0] for s in sols])
    assert increasing([s.phi.values[-1] for s in sols])
    # with 2M1 + M2 = 100, phi at the plate approaches phi_c (0.672, docs/model.md)
    s100 = sols[-1]
    assert abs(max(s100.phi.values[0], s100.phi.values[-1]) - BASE.phi_c) < 0.01
    # "more symmetric" than at 20 deg (Fig. 4): every velocity peak lies nearer
    # the centre line than the base case's peak at 20 deg
    assert all(abs(peak(s)) < abs(peak(steady(BASE))) for s in sols)


FIG6 = ((0.5, 1.0), (1.0, 1.0), (1.0, 5.0), (1.5, 20.0))  # increasing viscosity


def fig6(steady):
    return [steady(case(B31=a, B32=b, alpha_deg=80)) for a, b in FIG6]


def test_fig6_viscosity(steady):
    sols = fig6(steady)
    assert decreasing([umax(s) for s in sols])  # smaller viscosity, faster
    assert decreasing([s.phi.values[0] for s in sols])  # less at the bottom
    # near the top plate, for small viscosities phi rises towards the plate
    top_slope = [s.dphi_dy.values[-1] for s in sols]
    assert decreasing(top_slope)
    assert top_slope[0] > 0 and top_slope[1] > 0
    # (1.5, 20) stays clearly below phi_c (h(max phi) negligible) ...
    hi = sols[-1]
    assert model.h(hi.phi.values.max(), BASE.S, BASE.phi_c) < 1e-4
    # ... while the two least viscous cases reach the compaction step
    for s in sols[:2]:
        assert model.h(s.phi.values.max(), BASE.S, BASE.phi_c) > 0.01


def test_fig6_base_viscosity_also_stays_below_phi_c(steady):
    """Where granpde disagrees with the paper's text (documented in docs/model.md).

    The text says only the (1.5, 20) curve stays below phi_c. In the model the
    base viscosity (1, 5) at alpha = 80 deg stays below it too: max phi = 0.633
    at the bottom plate, where h is about 8e-5, i.e. outside the compaction
    step. The step is reached only by the two least viscous curves (0.672 and
    0.667): the threshold lies between (1, 1) and (1, 5).
    """
    sols = fig6(steady)
    base = sols[2]
    assert (base.attrs["B31"], base.attrs["B32"]) == (1.0, 5.0)
    phi_max = base.phi.values.max()
    assert base.phi.values.argmax() == 0
    assert phi_max == pytest.approx(0.633, abs=5e-4)  # the value docs/model.md gives
    assert model.h(phi_max, BASE.S, BASE.phi_c) < 1e-4
    assert model.h(sols[1].phi.values.max(), BASE.S, BASE.phi_c) > 0.01


def test_fig7_shear_thinning(steady):
    ks = (0.0, 1.0, 10.0, 100.0)
    sols = sweep(steady, "k", ks, alpha_deg=80)
    assert increasing([umax(s) for s in sols])  # smaller k, slower
    # larger k: more non-uniform volume fraction
    assert increasing([rms_nonuniformity(s, BASE.N) for s in sols])


def test_fig8_inclination(steady):
    alphas = (10.0, 20.0, 45.0, 80.0)
    sols = sweep(steady, "alpha_deg", alphas)
    assert increasing([umax(s) for s in sols])
    assert decreasing([peak(s) for s in sols])  # peak moves towards the bottom
    # smaller alpha: more accumulation at the bottom, thicker sediment near phi_c
    assert decreasing([s.phi.values[0] for s in sols])
    assert decreasing([layer(s, 0.6) for s in sols])
    assert abs(sols[0].phi.values.max() - BASE.phi_c) < 0.01


def test_fig9_gravity(steady):
    Gs = (0.5, 1.0, 2.5, 5.0)
    sols = sweep(steady, "G", Gs)
    assert increasing([umax(s) for s in sols])
    assert increasing([peak(s) for s in sols])  # peak moves towards the top
    assert increasing([layer(s, 0.6) for s in sols])  # thicker sediment


def test_fig10_mean_fraction(steady):
    Ns = (0.2, 0.3, 0.4, 0.5)
    sols = sweep(steady, "N", Ns)
    assert increasing([s.phi.values[0] for s in sols])  # more at the bottom
    assert increasing([layer(s, 0.6) for s in sols])
    assert increasing([umax(s) for s in sols])  # and faster


# --- moved from test_faults.py ---
@pytest.mark.parametrize("method", ["collocation", "bvp"])
@pytest.mark.parametrize(
    ("y", "match"), [([0.0, math.nan], "finite"), ([2.0], r"\[-1, 1\]"), ([], "empty")]
)
def test_solve_steady_bad_y_refused_before_solving(method, y, match):
    # a solve would first refuse the initial guess, which is no steady result
    with pytest.raises(ValueError, match=match):
        granpde.solve_steady(method=method, y=y, initial=xr.Dataset())


# ----------------------------------------------------------------------------------
# issue 28: the last resort's budget and its early stops
# ----------------------------------------------------------------------------------


@pytest.fixture
def bvp_runs(monkeypatch):
    """The tolerance of every scipy solve_bvp run that ran, in order."""
    return record_solve_bvp(monkeypatch, "tol")


def test_the_last_resort_stops_at_its_budget_of_runs(bvp_runs):
    """fallback_solves=2: the last resort ends after two solve_bvp runs, a
    SteadyStateError of status 3 ("no steady solution") naming the budget."""
    with pytest.raises(SteadyStateError, match="fallback_solves=2 solve_bvp") as err:
        solve_steady(case_params(NO_PROGRESS), max_nodes=50_000, fallback_solves=2)
    assert err.value.status == 3
    assert err.value.outcome == "no steady solution"
    assert len(bvp_runs) == 2


@pytest.mark.filterwarnings("ignore::granpde.PhysicalRangeWarning")
def test_no_tighter_guess_where_newton_made_no_progress(bvp_runs):
    """Newton from the 1e-4 answer stops far from converging (correction
    1.7e-1 >= 1e-2): the solve ends there with that reason, without the 1e-6
    answer (measured: 9 solve_bvp runs, 1e-4 all: 3 of the continuation
    resumed where collocation's stalled, then 6 of the direct solve and the
    path from the easy end)."""
    with pytest.raises(SteadyStateError, match="made no progress") as err:
        solve_steady(case_params(NO_PROGRESS), max_nodes=50_000)
    assert err.value.status == 3
    assert "the cold solve before it" in err.value.reason
    assert set(bvp_runs) == {1e-4}
    # the continuation resumed where collocation's stalled (s = 0.66): the
    # solve there, the target and its refinement; Newton makes no progress
    # from that answer either, so then one direct run and the path from the
    # easy end (measured 3 + 6; 6 before the resumed continuation)
    assert len(bvp_runs) <= 10


@pytest.mark.filterwarnings("ignore::granpde.ToleranceWarning")
def test_the_last_resort_resumes_where_the_continuation_stalled(bvp_runs):
    """solve_bvp's continuation starts from collocation's last solution
    (s = 0.875), not from the easy end again, and without the direct solve
    first: 4 runs (measured; 18 before: the direct run, then the easy end's
    path repeated what collocation had done, its failed steps grown to
    4000-5000 nodes), and the same converged profile (3105 nodes both
    ways)."""
    ds = solve_steady(case_params(STALLED), max_nodes=50_000)
    assert ds.attrs["converged"] == 1 and ds.attrs["status"] == "converged"
    # measured 8.8e-9 (5.2e-9 from the other first guess), above tol 1e-10
    # at round-off: the ToleranceWarning of both
    assert ds.attrs["error_estimate"] < 1e-8
    assert ds.attrs["nodes"] < 6000  # measured 3105
    assert len(bvp_runs) <= 6


@pytest.mark.parametrize(
    ("failure", "tols"),
    [
        (CollocationError("stub: Newton stopped", 3, correction=1.0e-3), [1e-4, 1e-6]),
        (CollocationError("stub: Newton stopped", 3, correction=1.7e-1), [1e-4]),
        (CollocationError("stub: no local solution", 4), [1e-4, 1e-6]),
    ],
    ids=["close", "far", "not-judged"],
)
def test_the_tighter_guess_only_after_progress(monkeypatch, failure, tols):
    """The 1e-6 answer is tried where Newton from the 1e-4 one came close
    (correction below 1e-2; the documented case stops at 1.0e-3 and
    converges from the 1e-6 answer) or failed otherwise (a local solve, not
    judged), not where it stopped far away. Stubbed: the collocation start
    fails, solve_bvp's answer is the base case's, Newton from it fails."""
    answer = solve_steady(Params(), method="bvp")
    asked = []

    def bvp(params, settings, y, initial, *, last_resort=False, resume=None):
        assert last_resort
        assert resume is None  # the stubbed start stalled nowhere
        asked.append(settings.tol)
        return answer

    def failed_start(self, initial=None):
        raise CollocationError("stub: the start failed", 3)

    def newton(problem, z, params=None, **kwargs):
        raise failure

    monkeypatch.setattr(front.AdaptiveSolve, "start", failed_start)
    monkeypatch.setattr(front, "solve_bvp_steady", bvp)
    monkeypatch.setattr(front, "newton", newton)
    with pytest.raises(SteadyStateError, match="the cold solve before it"):
        solve_steady(Params())
    assert asked == tols


def test_after_the_resumed_answer_only_the_direct_one_is_tried(monkeypatch):
    """Newton fails close from the resumed answer and solve_bvp's tighter
    answer fails: then the direct answer (no continuation from the easy
    end, Bp = -1 here), and where Newton fails from that too, the resumed
    failure's reason and status with the other's after it. Stubbed: the
    collocation start stalls at s = 0.5, solve_bvp's answers are the base
    case's, Newton always fails (correction 1e-3)."""
    from granpde.steady.collocation.driver import Stalled

    answer = solve_steady(Params(), method="bvp")
    asked = []

    def bvp(params, settings, y, initial, *, last_resort=False, resume=None):
        asked.append((settings.tol, resume is not None, settings.continuation))
        if initial is not None:
            raise SteadyStateError(params, "stub: no tighter answer", 3)
        return answer

    sol = C.solve_z(Params())

    def stalled_start(self, initial=None):
        self.stalled = Stalled(self.params, 0.5, sol.problem, sol.z)
        raise CollocationError("stub: the start failed", 3)

    def newton(problem, z, params=None, **kwargs):
        raise CollocationError("stub: Newton stopped", 3, correction=1.0e-3)

    monkeypatch.setattr(front.AdaptiveSolve, "start", stalled_start)
    monkeypatch.setattr(front, "solve_bvp_steady", bvp)
    monkeypatch.setattr(front, "newton", newton)
    with pytest.raises(SteadyStateError) as err:
        solve_steady(Params())
    # the resumed answer, its failed refinement, the direct answer alone and
    # its refinement (which the stub refuses too)
    assert asked == [
        (1e-4, True, True),
        (1e-6, False, True),
        (1e-4, False, False),
        (1e-6, False, False),
    ]
    reason = err.value.reason
    assert reason.startswith("stub: Newton stopped; solve_bvp's tighter answer failed")
    assert "from solve_bvp's other answer" in reason
    assert err.value.status == 3
