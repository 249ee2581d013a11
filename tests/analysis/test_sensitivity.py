"""Sensitivities of the steady profiles (granpde.sensitivity)."""

from __future__ import annotations

import importlib
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from helpers.cf import assert_cf_clean

import granpde
from granpde import (
    Params,
    RelaxSettings,
    SettingsError,
    SteadySettings,
)
from granpde.analysis.sensitivity import (
    bordered_residual,
    collocation_sensitivities,
    parameter_derivatives,
    steady_sensitivities,
    steady_state,
)
from granpde.cli import main
from granpde.core.errors import IgnoredOptionWarning, PhysicalRangeWarning
from granpde.io.netcdf import netcdf_bytes
from granpde.relaxation.discretization import coefficients
from granpde.studies import cases

ALL = Params.names()


@pytest.fixture(scope="module")
def sens64():
    return steady_sensitivities(Params(), n=64)


def _step(p: Params, name: str, rel: float) -> float:
    v = getattr(p, name)
    return rel * (abs(v) if v != 0 else 1.0)


def test_integral_and_plate_constraints(sens64):
    dy = 2.0 / sens64.n
    integrals = dict(zip(ALL, sens64.dphi.sum(axis=1) * dy, strict=True))
    assert integrals["N"] == pytest.approx(2.0, abs=1e-12)
    for name in ALL:
        if name != "N":
            assert abs(integrals[name]) < 1e-12, name
    assert np.all(sens64.dU[:, [0, -1]] == 0.0)
    assert sens64.U[0] == sens64.U[-1] == 0.0


def test_newton_polish_reaches_roundoff(sens64):
    # the rows scale like 1/dy^2 times a stress of order 1
    assert sens64.residual < 1e3 * np.finfo(float).eps * (sens64.n / 2) ** 2
    assert np.mean(sens64.phi) == pytest.approx(Params().N, rel=1e-14)


def test_parameter_derivatives_match_differences_of_the_system(sens64):
    """dF/dp (analytic, complex step, chain rule) against central differences."""
    p, z = Params(), sens64.z
    dF = parameter_derivatives(z, p, ALL)
    for i, name in enumerate(ALL):
        h = _step(p, name, 1e-5)
        F = [
            bordered_residual(z, coefficients(q), q.N)
            for q in (p.replace(**{name: getattr(p, name) + s * h}) for s in (1, -1))
        ]
        fd = (F[0] - F[1]) / (2 * h)
        scale = np.max(np.abs(dF[i]))
        assert np.max(np.abs(fd - dF[i])) < 1e-6 * scale, name


def test_implicit_function_theorem_matches_resolving_the_discrete_system(sens64):
    """dz/dp from one linear solve equals differences of re-solved steady states."""
    p, n = Params(), sens64.n
    for name in ("B32", "Br", "phi_c", "alpha_deg", "N"):
        i = ALL.index(name)
        h = _step(p, name, 1e-5)
        z = [
            steady_state(
                p.replace(**{name: getattr(p, name) + s * h}),
                RelaxSettings(n=n),
                sens64.z,
            )[0]
            for s in (1, -1)
        ]
        fd = (z[0] - z[1]) / (2 * h)
        dU = fd[1::2]
        dphi = fd[0::2]
        assert np.max(np.abs(dU - sens64.dU[i, 1:-1])) < 1e-6 * np.max(np.abs(dU))
        assert np.max(np.abs(dphi - sens64.dphi[i])) < 1e-6 * np.max(np.abs(dphi))


def test_chain_rule_of_the_normal_stress_split(sens64):
    i, j = ALL.index("M1"), ALL.index("M2")
    np.testing.assert_allclose(sens64.dU[i], 2 * sens64.dU[j], rtol=1e-13, atol=0)
    np.testing.assert_allclose(sens64.dphi[i], 2 * sens64.dphi[j], rtol=1e-13, atol=0)


def _steady_differences(p, names, y, rel):
    """Five-point central differences of solve_steady (tol 1e-12) at positions y.

    The reference must be far more accurate than the errors it measures (down to
    ~3e-7 at n = 1024): solve_steady's tol divided by the step is its noise, and
    with tol 1e-10 and a step of 1e-3 that noise (~1e-7) bent the observed order
    of dphi/dB31 to 1.79 between n = 256 and 512 on one machine (1.997 with the
    clean reference). tol 1e-12 with a relative step of 3e-4 leaves ~3e-9 of
    noise and a truncation error O(step^4) below 1e-10; a step of 1e-3 is too
    large for phi_c and N, whose derivatives live in the compaction front
    (their fitted phi order was 1.92 with it, 1.99 with 3e-4).
    """
    return _differences(p, names, y, rel, tol=1e-12)


def _differences(p, names, y, rel, **options):
    """4-point central differences of solve_steady(**options) at y: the
    derivative of (U, phi) with respect to each name, relative step rel."""
    stencil = ((1, 2 / 3), (-1, -2 / 3), (2, -1 / 12), (-2, 1 / 12))
    out = {}
    for name in names:
        h = _step(p, name, rel)
        acc = 0.0
        for k, w in stencil:
            q = p.replace(**{name: getattr(p, name) + k * h})
            ds = granpde.solve_steady(q, y=y, **options)
            acc = acc + w * np.stack([ds["U"].values, ds["phi"].values])
        out[name] = acc / h
    return out


def _errors(p, names, ns, rel=3e-4):
    faces = {n: np.linspace(-1, 1, n + 1) for n in ns}
    cells = {n: -1 + (np.arange(n) + 0.5) * 2 / n for n in ns}
    y = np.unique(np.concatenate([*faces.values(), *cells.values()]))
    ref = _steady_differences(p, names, y, rel)
    err = {}
    for n in ns:
        s = steady_sensitivities(p, names, n=n)
        for i, name in enumerate(names):
            dU = ref[name][0][np.searchsorted(y, faces[n])]
            dphi = ref[name][1][np.searchsorted(y, cells[n])]
            eU = np.max(np.abs(s.dU[i] - dU)) / np.max(np.abs(dU))
            ephi = np.sqrt(np.mean((s.dphi[i] - dphi) ** 2)) / np.max(np.abs(dphi))
            err[name, n] = (eU, ephi)
    return err


def _fitted_order(ns, errors):
    """Observed order: minus the least-squares slope of log(error) on log(n)."""
    return -np.polyfit(np.log(ns), np.log(errors), 1)[0]


def _check_second_order(err, names, ns, phi_from=256):
    """Observed order, fitted over all levels, above 1.9: U from the coarsest
    grid, phi once the grid resolves the compaction step (width ~ 1/S = 0.01;
    below n = 256 the phi orders are pre-asymptotic, 1.46 and 1.63 for B31).

    Measured (numpy 2.4.6, scipy 1.17.1, numba 0.68.1, 2026-12-22): fitted
    orders 1.98-2.02 for U and phi of all twelve parameters; the margin to 1.9
    covers fits over as few as three levels, as the reference noise is ~1e-9
    against errors >= 3e-7 (round-off differences between machines are 1e-13).
    """
    for name in names:
        order_U = _fitted_order(ns, [err[name, n][0] for n in ns])
        assert order_U > 1.9, (name, "U", ns, order_U)
        fine = [n for n in ns if n >= phi_from]
        order_phi = _fitted_order(fine, [err[name, n][1] for n in fine])
        assert order_phi > 1.9, (name, "phi", fine, order_phi)
        # and the error constant is moderate: relative error below 32 / n^2.
        # The largest constant, 22.5 (measured; docs/calibration.md: about 22),
        # is that of S: dU/dS lives in the compaction front, whose width is only
        # 1/S = 0.01
        assert max(err[name, ns[-1]]) < 32 / ns[-1] ** 2, name


def test_agrees_with_the_steady_solver_at_second_order():
    """dU/dp, dphi/dp -> derivatives of solve_steady's profiles as O(1/n^2)."""
    names, ns = ("B31", "alpha_deg"), (64, 128, 256, 512, 1024)
    _check_second_order(_errors(Params(), names, ns), names, ns)


@pytest.mark.slow
def test_every_parameter_agrees_with_the_steady_solver_at_second_order():
    ns = (128, 256, 512, 1024)
    _check_second_order(_errors(Params(), ALL, ns), ALL, ns)


def test_dataset_is_cf_style_and_normalised():
    p = Params(B31=0.0, Br=-8.0)
    ds = granpde.sensitivity(p, "B31,Br,alpha_deg", n=32)
    assert list(ds["param"].values) == ["B31", "Br", "alpha_deg"]
    assert ds["param"].dtype.kind == "U"
    assert ds["dU_dp"].dims == ("param", "y_face")
    assert ds["dphi_dp"].dims == ("param", "y")
    assert ds.sizes["y_face"] == ds.sizes["y"] + 1 == 33
    for name in list(ds.variables):
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs, name
    # B31 = 0 is scaled by its base-case magnitude 1, the others by |p|
    np.testing.assert_array_equal(ds["scale"].values, [1.0, 8.0, 20.0])
    expected = ds["scale"] * ds["dU_dp"] / np.abs(ds["U"]).max()
    xr.testing.assert_allclose(
        ds["dU_dp_normalised"], expected.transpose(*ds["dU_dp"].dims)
    )
    assert ds.attrs["Br"] == -8.0 and ds.attrs["n"] == 32
    assert "normalisation" in ds.attrs


def test_bad_names_are_refused():
    with pytest.raises(ValueError, match="'B3'"):
        granpde.sensitivity(Params(), ["B31", "B3"], n=16)
    with pytest.raises(ValueError, match="n="):
        granpde.sensitivity(Params(), ["B31"], n=2)


def test_cli_writes_netcdf_and_figure(tmp_path, capsys):
    out = tmp_path / "s"
    argv = ["sensitivity", "--names", "B31,Br", "--n", "32", "--out", str(out)]
    assert main(argv) == 0
    ds = xr.load_dataset(out / "sensitivity.nc")
    # CF: the string coordinate is stored as the auxiliary label variable
    assert list(ds["param_label"].values) == ["B31", "Br"]
    assert_cf_clean(out / "sensitivity.nc")
    assert (out / "sensitivity.png").stat().st_size > 0
    assert main(argv) == 2  # no overwrite without --overwrite
    assert "exists" in capsys.readouterr().err
    assert main([*argv, "--overwrite", "--B31", "2"]) == 0
    assert xr.load_dataset(out / "sensitivity.nc").attrs["B31"] == 2.0
    other = str(tmp_path / "other")
    assert main(["sensitivity", "--names", "B31,nope", "--out", other]) == 2
    assert "nope" in capsys.readouterr().err


def test_derivatives_are_the_dense_solve_of_the_implicit_function_theorem(sens64):
    # dz/dp = -B^-1 dF/dp with numpy's dense solve of the same Jacobian: the
    # banded factorisation's answer (B's condition number 1.6e6 at n = 64;
    # measured relative differences 4e-13 in U, 2.6e-12 in phi)
    from granpde.relaxation.fv_steady import bordered_jacobian

    p = Params()
    dF = parameter_derivatives(sens64.z, p, ALL)
    B = bordered_jacobian(sens64.z, coefficients(p)).toarray()
    dz = -np.linalg.solve(B, dF.T).T
    np.testing.assert_allclose(
        sens64.dphi, dz[:, 0::2], rtol=0, atol=1e-10 * np.abs(dz).max()
    )
    np.testing.assert_allclose(
        sens64.dU[:, 1:-1], dz[:, 1::2], rtol=0, atol=1e-10 * np.abs(dz).max()
    )


# -- method="collocation" -----------------------------------------------------------
#: the dilute case of issue 27 (phi far below phi_c, h(phi) ~ e^-10): the
#: finite-volume dU/dBr, dU/dphi_c, dU/dS are 13-16 % off at n = 256
DILUTE = cases.DILUTE
FIG5 = Params(alpha_deg=80, M2=94)


@pytest.fixture(scope="module")
def colloc_base():
    from granpde.steady.collocation import solve_z

    sol = solve_z(Params())
    return sol.problem, sol.z


def test_collocation_jacobian_is_the_problems(colloc_base):
    from granpde.analysis.sensitivity import collocation_jacobian

    problem, z = colloc_base
    A = collocation_jacobian(problem, z, Params())
    B = problem.jacobian(z)
    # its old home gives the one exact Jacobian (checked against differences
    # of the residual in tests/test_collocation.py): the same CSC matrix
    assert A.format == B.format == "csc" and A.shape == B.shape
    assert (A != B).nnz == 0 and np.array_equal(A.indptr, B.indptr)


def test_collocation_parameter_derivatives_match_differences_of_the_residual(
    colloc_base,
):
    from granpde.analysis.sensitivity import collocation_parameter_derivatives

    problem, z = colloc_base
    p = Params()
    dF = collocation_parameter_derivatives(problem, z, p, ALL)
    for i, name in enumerate(ALL):
        h = _step(p, name, 1e-6)
        up = problem.residual(z, p.replace(**{name: getattr(p, name) + h}))
        down = problem.residual(z, p.replace(**{name: getattr(p, name) - h}))
        fd = (up - down) / (2 * h)
        # central differences: O(h^2) truncation plus round-off 1e-16 |F| / h;
        # measured max differences 3e-9 of max|dF/dp| (S, through h(phi))
        scale = np.max(np.abs(fd))
        np.testing.assert_allclose(dF[i], fd, rtol=0, atol=1e-6 * scale, err_msg=name)


#: relative steps of the reference differences: the tiny dilute derivatives
#: (max|dU/dBr| = 8.6e-9, max|dU/dS| = 1e-9 against max|U| = 0.45) need steps
#: up to 1e-2 to rise above the steady solves' noise, dU/dphi_c (in the
#: compaction front) steps below 3e-4 to keep the truncation small
_LADDER = tuple(3e-4 * 2**k for k in range(-3, 8))


def _resolvable_reference(p, names, y):
    """solve_steady differences (tol 1e-12, the 4-point stencil) on the
    ladder of steps; per derivative the two neighbouring steps that agree
    best. It is resolvable where they agree to 5e-5 of their maximum (half
    the tolerance of the comparison), and then both are returned."""
    refs = [_steady_differences(p, names, y, rel) for rel in _LADDER]
    out = {}
    for name in names:
        for k, var in enumerate(("U", "phi")):
            pairs = [
                (a[name][k], b[name][k])
                for a, b in zip(refs[:-1], refs[1:], strict=True)
            ]
            gaps = [np.max(np.abs(a - b)) / np.max(np.abs(a)) for a, b in pairs]
            best = int(np.argmin(gaps))
            if gaps[best] < 5e-5:
                out[name, var] = pairs[best]
    return out


def _check_against_steady_differences(p, names, n=256):
    """The default's (collocation) derivatives against the resolvable
    differences of solve_steady: 1e-4 relative (max|error| / max|ref| on
    the n-cell grid), the bound of issue 27."""
    ds = granpde.sensitivity(p, names, n=n)
    assert ds.attrs["method"] == "collocation"
    yf, yc = ds["y_face"].values, ds["y"].values
    y = np.unique(np.concatenate([yf, yc]))
    ref = _resolvable_reference(p, names, y)
    checked = []
    for (name, var), pair in ref.items():
        grid = yf if var == "U" else yc
        value = ds[f"d{var}_dp"].sel(param=name).values
        for r in pair:
            exact = r[np.searchsorted(y, grid)]
            err = np.max(np.abs(value - exact)) / np.max(np.abs(exact))
            assert err < 1e-4, (name, var, err)
        checked.append((name, var))
    return checked


@pytest.mark.parametrize(
    ("p", "names"),
    [
        (Params(), ("B31", "Br", "N")),
        (FIG5, ("M2", "alpha_deg")),
        (DILUTE, ("Br", "phi_c", "S")),
    ],
    ids=["base", "fig5", "dilute"],
)
def test_the_default_agrees_with_differences_of_solve_steady(p, names):
    """The default, the collocation method. Measured (numpy 2.4.6, scipy
    1.17.1, 2026-12-22; max|error| / max|ref| on the n = 256 grid): base
    case at most 6.5e-10 in U and 6.3e-8 in phi,
    Fig. 5 3.0e-10 and 5.2e-9, dilute dU/dBr, dU/dphi_c, dU/dS 5.5e-6,
    5.3e-6, 2.2e-6 (finite volume at n = 256: 16 %, 16 %, 13 %) and their
    dphi 1.2e-5 at most: tiny derivatives (max|dU/dBr| = 8.6e-9), whose
    absolute errors are those of the tol = 1e-10 solve and equal to their
    estimates (dphi/dBr 9e-12 against 8.8e-12). The reference's two best
    steps agree to 5.2e-6 at worst: the margin to 1e-4 is 8x over the worst
    measured value."""
    checked = _check_against_steady_differences(p, names)
    # the derivatives of U are resolvable and checked
    assert {(q, "U") for q in names} <= set(checked), checked


@pytest.mark.slow
@pytest.mark.parametrize(
    "p",
    [*cases.FIGURE_CASES.values(), DILUTE],
    ids=[*cases.FIGURE_CASES, "dilute"],
)
def test_the_default_agrees_with_differences_of_solve_steady_everywhere(p):
    """Every resolvable derivative (all twelve parameters, U and phi) of
    every figure case and the dilute case: all 24 resolvable on each.
    Measured (2026-12-22, n = 256; worst max|error| / max|ref| of a case):
    figure cases 1.1e-9 (fig7_k100) to 6.4e-8 (fig2, dphi/dS), dilute
    1.2e-5 (dphi/dBr, a derivative of 1e-8 whose error is the tol = 1e-10
    solve's): 8x below 1e-4 at worst. The finite-volume method's worst:
    5.3e-4 to 3.1e-3 on the figure cases (dphi/dS mostly), 0.16 dilute
    (dU/dBr). About 10-30 s a case."""
    checked = _check_against_steady_differences(p, ALL)
    assert len({q for q, _ in checked}) >= 10, checked


def _bvp_differences(p, names, y, rel=1e-3):
    """4-point central differences of solve_steady(method="bvp", tol=1e-10)
    (scipy's solve_bvp on the ODE form: another discretisation and solver
    than the collocation's) at positions y, relative step ``rel``."""
    return _differences(p, names, y, rel, method="bvp", tol=1e-10)


def _check_against_bvp(p, names) -> dict:
    ds = granpde.sensitivity(p, names)
    yf, yc = ds["y_face"].values, ds["y"].values
    y = np.unique(np.concatenate([yf, yc]))
    ref = _bvp_differences(p, names, y)
    errors = {}
    for name in names:
        for k, (var, grid) in enumerate((("U", yf), ("phi", yc))):
            exact = ref[name][k][np.searchsorted(y, grid)]
            value = ds[f"d{var}_dp"].sel(param=name).values
            err = np.max(np.abs(value - exact)) / np.max(np.abs(exact))
            assert err < 1e-4, (name, var, err)
            errors[name, var] = err
    return errors


def test_the_default_agrees_with_differences_of_the_bvp_solver_dilute():
    """The dilute case against an independent solver (solve_bvp, about 1 s a
    derivative there). Measured (2026-12-22; max|error| / max|ref|, n = 256):
    dU/dB31 1.9e-11, dphi/dB31 1.5e-9, dU/dalpha_deg 1.9e-11, dphi 1.4e-9,
    dU/dN 1.2e-10, dphi/dN 1.3e-9: the bvp reference's noise (tol 1e-10
    over a step of 1e-3). The tiny dilute derivatives (dU/dBr, dU/dphi_c,
    dU/dS: max 1e-9 to 1e-6) are below that noise; the ladder of solve_steady
    differences above resolves them."""
    errors = _check_against_bvp(DILUTE, ("B31", "alpha_deg", "N"))
    assert max(errors.values()) < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize(
    ("p", "names"),
    [(Params(), ("B31", "Br", "N")), (FIG5, ("M2", "alpha_deg"))],
    ids=["base", "fig5"],
)
def test_the_default_agrees_with_differences_of_the_bvp_solver(p, names):
    """The base case and Fig. 5 against solve_bvp (about 8-10 s a
    derivative). Measured (2026-12-22): base dU/dB31 2.4e-12, dphi/dB31
    3.6e-9, dU/dBr 2.5e-11, dphi/dBr 3.2e-8, dU/dN 1.7e-7, dphi/dN 2.4e-5
    (the truncation of the reference's step 4e-4 in N across the compaction
    front: the collocation ladder measures 6.3e-8 at most there); Fig. 5
    dU/dM2 1.1e-10, dphi/dM2 4.1e-9, dU/dalpha_deg 1.3e-7, dphi 3.7e-6.
    The worst, 2.4e-5, is 4x below the bound."""
    _check_against_bvp(p, names)


def _refined_derivatives(p, names, n):
    """An independent reference: the converged mesh's elements halved at
    degree + 8, Newton re-solved there, the same implicit-function solve."""
    from granpde.analysis.sensitivity import (
        collocation_derivatives,
        profile_derivatives,
    )
    from granpde.relaxation.grid import cell_centres, faces
    from granpde.steady.collocation import Mesh, make_problem, newton, solve_z

    sol = solve_z(p)
    mesh = sol.problem.mesh
    mids = 0.5 * (mesh.edges[:-1] + mesh.edges[1:])
    edges = np.sort(np.concatenate([mesh.edges, mids]))
    fine = make_problem(p, Mesh(edges, mesh.degree + 8))
    zf = newton(fine, sol.problem.transfer(sol.z, fine), p)
    dz = collocation_derivatives(fine, zf, p, names)
    return profile_derivatives(fine, dz, cell_centres(n), faces(n))


@pytest.mark.parametrize("p", [Params(), FIG5, DILUTE], ids=["base", "fig5", "dilute"])
def test_collocation_error_estimate_against_the_true_error(p):
    """The estimate (difference to degree + 4) against the error measured
    on a refined mesh (elements halved, degree + 8). Measured (2026-12-22):
    estimate / true error 0.97-1.17 on all 24 derivatives of each case (the
    true error is above 1e-13 of the derivative's maximum on all of them);
    the bounds 0.5 and 100 are those issue 27 asks of the steady estimate."""
    ds = granpde.sensitivity(p, method="collocation", n=64)
    dU, dphi = _refined_derivatives(p, ALL, 64)
    for var, ref in (("U", dU), ("phi", dphi)):
        value = ds[f"d{var}_dp"].values
        est = ds[f"d{var}_dp_error"].values
        for i, name in enumerate(ALL):
            true = np.max(np.abs(value[i] - ref[i]))
            floor = 1e-13 * np.max(np.abs(ref[i]))
            if true < floor:
                assert est[i] < 1e3 * floor, (name, var, est[i], true)
                continue
            assert 0.5 * true <= est[i] <= 100 * true, (name, var, est[i], true)


def test_collocation_dataset_has_the_finite_volume_layout(tmp_path):
    fv = granpde.sensitivity(Params(), "B31,alpha_deg", n=32, method="finite-volume")
    ds = granpde.sensitivity(Params(), "B31,alpha_deg", n=32)
    assert set(fv.data_vars) | {"dU_dp_error", "dphi_dp_error"} == set(ds.data_vars)
    for name in fv.variables:
        assert ds[name].dims == fv[name].dims, name
    xr.testing.assert_equal(ds["y_face"], fv["y_face"])
    assert fv.attrs["method"] == "finite-volume"
    assert ds.attrs["method"] == "collocation" and ds.attrs["n"] == 32
    assert ds["U"].values[0] == ds["U"].values[-1] == 0.0
    # the finite-volume answer is second order: 1e-3 apart at n = 32
    np.testing.assert_allclose(ds["dU_dp"], fv["dU_dp"], rtol=0, atol=2e-2)
    path = tmp_path / "s.nc"
    path.write_bytes(netcdf_bytes(ds))
    assert_cf_clean(path)


def test_collocation_options_that_do_not_apply_are_refused():
    with pytest.raises(ValueError, match="mobility"):
        granpde.sensitivity(Params(), "B31", method="collocation", mobility=2.0)
    with pytest.raises(TypeError, match="SteadySettings"):
        granpde.sensitivity(Params(), "B31", RelaxSettings(), method="collocation")
    with pytest.raises(ValueError, match="method='spectral'"):
        granpde.sensitivity(Params(), "B31", method="spectral")
    with pytest.raises(ValueError, match="n="):
        granpde.sensitivity(Params(), "B31", n=2, method="collocation")


def test_cli_collocation_method(tmp_path, capsys):
    out = tmp_path / "c"
    argv = ["sensitivity", "--names", "B31", "--n", "32", "--method", "collocation"]
    assert main([*argv, "--out", str(out)]) == 0
    assert "(collocation)" in capsys.readouterr().out
    assert xr.load_dataset(out / "sensitivity.nc").attrs["method"] == "collocation"
    # the default is collocation, --method finite-volume the second opinion
    for method, command in (
        ("collocation", argv[:-2]),
        ("finite-volume", [*argv[:-1], "finite-volume"]),
    ):
        out = tmp_path / method
        assert main([*command, "--out", str(out)]) == 0
        assert f"({method})" in capsys.readouterr().out
        assert xr.load_dataset(out / "sensitivity.nc").attrs["method"] == method


def test_collocation_failure_is_a_steady_state_error(monkeypatch):
    # a failed collocation solve is reported as such (status, no Dataset)

    from granpde.steady.collocation import CollocationError

    S = importlib.import_module("granpde.analysis.sensitivity.collocation")

    def fail(*args, **kwargs):
        err = CollocationError("Newton did not converge", 3)
        err.nodes, err.continuation_steps = 181, 0
        raise err

    monkeypatch.setattr(S, "solve_z", fail)
    with pytest.raises(granpde.SteadyStateError, match="Newton did not converge") as e:
        granpde.sensitivity(Params(), "B31", method="collocation")
    assert e.value.status == 3 and e.value.nodes == 181


# --- moved from test_input_edges.py ---
# -- 16. sensitivity's n and mobility -------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("mobility", 0.0, "positive"),
        ("mobility", -1.0, "positive"),
        ("mobility", math.nan, "positive"),
        ("n", 3, "[4, 1000000]"),
        ("n", 32.5, "an integer"),
        ("n", "64", "an integer"),
    ],
)
def test_sensitivity_checks_n_and_mobility_like_relax_settings(field, value, allowed):
    # mobility=0 used to raise SuperLU's RuntimeError, mobility=-1 was
    # accepted; mobility is the finite-volume method's (collocation refuses it)
    method = "finite-volume" if field == "mobility" else "collocation"
    with pytest.raises(SettingsError) as info:
        granpde.sensitivity(Params(), "B31", method=method, **{field: value})
    assert info.value.name == field
    assert f"sensitivity: {field}=" in str(info.value) and allowed in str(info.value)


def test_sensitivity_takes_numpy_n():
    ds = granpde.sensitivity(
        Params(), "B31", n=np.int64(16), mobility=np.float32(2), method="finite-volume"
    )
    assert ds.attrs["n"] == 16
    assert granpde.sensitivity(Params(), "B31", n=np.int64(16)).attrs["n"] == 16


# -- 5. sensitivity where U is identically 0 ------------------------------------------


def test_sensitivity_at_zero_angle_is_finite_and_says_why(monkeypatch, tmp_path):
    import granpde.plotting.figures as plotting

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's divide-by-zero warnings
        ds = granpde.sensitivity(Params(alpha_deg=0.0), n=64)
    assert float(np.abs(ds["U"]).max()) == 0.0
    for name in ds.data_vars:
        assert np.all(np.isfinite(ds[name].values)), name
    nU = ds["dU_dp_normalised"]
    xr.testing.assert_allclose(nU, (ds["scale"] * ds["dU_dp"]).transpose(*nU.dims))
    assert nU.attrs["max_abs_profile"] == 0.0 and "identically 0" in nU.attrs["comment"]
    # only the angle makes it flow: its curve is the panel's content
    peak = np.abs(nU).max("y_face")
    assert float(peak.sel(param="alpha_deg")) > 0
    assert float(peak.drop_sel(param="alpha_deg").max()) == 0.0
    assert "comment" not in ds["dphi_dp_normalised"].attrs
    assert ds["dphi_dp_normalised"].attrs["max_abs_profile"] > 0
    # the figure says the velocity curves are not divided by max|U|
    from matplotlib.figure import Figure

    figures = []

    def savefig(fig, path, *args, **kwargs) -> None:
        figures.append(fig)
        open(path, "wb").close()  # the figure's file, for the atomic write

    monkeypatch.setattr(Figure, "savefig", savefig)
    plotting.plot_sensitivity(ds, tmp_path / "unused.png")
    ax_U, ax_phi = figures[0].axes[:2]
    assert "max" not in ax_U.get_ylabel() and "max" in ax_phi.get_ylabel()
    assert any(np.ptp(line.get_ydata()) > 0 for line in ax_U.get_lines())


def test_sensitivity_cli_zero_angle_no_warnings_no_nan(tmp_path, capsys):
    # in-process: main() shows every warning on stderr, as the command does
    code = main(
        ["sensitivity", "--alpha_deg", "0", "--n", "64", "--out", str(tmp_path)]
    )
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "warning" not in err and "divide" not in err, err
    table = out.split("max|norm. dphi|")[1].split("note:")[0]
    assert "nan" not in table and "inf" not in table, out
    assert "note:" in out and "identically 0" in out
    with xr.open_dataset(Path(tmp_path) / "sensitivity.nc") as ds:
        for name in ds.data_vars:
            assert np.all(np.isfinite(ds[name].values)), name


# --- moved from test_settings_spec.py ---


def test_sensitivity_takes_relax_settings():
    p = Params()
    fv = {"method": "finite-volume"}
    by_settings = granpde.sensitivity(p, ["B31"], RelaxSettings(n=32), **fv)
    by_keyword = granpde.sensitivity(p, ["B31"], n=32, **fv)
    assert by_settings.sizes["y"] == 32
    assert (by_settings["dU_dp"] == by_keyword["dU_dp"]).all()
    override = granpde.sensitivity(p, ["B31"], RelaxSettings(n=64), n=32, **fv)
    assert override.sizes["y"] == 32
    with pytest.raises(SettingsError, match="sensitivity: n=2"):
        granpde.sensitivity(p, ["B31"], RelaxSettings(n=32), n=2, **fv)
    with pytest.raises(TypeError, match="RelaxSettings"):
        granpde.sensitivity(p, ["B31"], {"n": 32}, **fv)
    # with the default (collocation) a RelaxSettings is refused, not ignored
    with pytest.raises(TypeError, match='pass method="finite-volume"'):
        granpde.sensitivity(p, ["B31"], RelaxSettings(n=32))
    with pytest.raises(TypeError, match="got a SteadySettings"):
        granpde.sensitivity(p, ["B31"], SteadySettings(), **fv)


def test_the_default_is_collocation_with_steady_settings():
    p = Params()
    ds = granpde.sensitivity(p, ["B31"], n=32)
    assert ds.attrs["method"] == "collocation" and "dU_dp_error" in ds
    loose = granpde.sensitivity(p, ["B31"], SteadySettings(tol=1e-6), n=32)
    assert loose.attrs["steady_error_estimate"] <= 1e-6
    assert loose.attrs["nodes"] <= ds.attrs["nodes"]


def test_steady_settings_of_another_method_are_refused_not_swapped():
    """A SteadySettings(method="bvp") was solved by collocation instead (its
    tol, solve_bvp's residual tolerance, taken as the collocation's error):
    an option ignored. Now a ValueError naming the field, the value and what
    is allowed, from sensitivity and from collocation_sensitivities."""
    bvp = SteadySettings(method="bvp", tol=1e-6)
    with pytest.raises(ValueError, match="sensitivity: settings.method='bvp'") as e:
        granpde.sensitivity(Params(), ["B31"], bvp)
    assert 'method="collocation"' in str(e.value)
    assert 'method="finite-volume"' in str(e.value)
    with pytest.raises(ValueError, match="collocation_sensitivities: settings"):
        collocation_sensitivities(Params(), ["B31"], bvp, n=32)


def test_the_dataset_records_the_steady_settings_and_its_title(tmp_path):
    """The collocation Dataset records the tol, max_nodes and continuation it
    was solved with (as solve_steady's does), and both methods' files are
    titled for what they are: the NetCDF default for a Dataset along y_face
    was "granpde relaxed (steady) states" (no relaxation in a collocation
    sensitivity)."""
    loose = SteadySettings(tol=1e-6, max_nodes=5000, continuation=False)
    ds = granpde.sensitivity(Params(), ["B31"], loose, n=32)
    assert (ds.attrs["tol"], ds.attrs["max_nodes"], ds.attrs["continuation"]) == (
        1e-6,
        5000,
        0,
    )
    fv = granpde.sensitivity(Params(), ["B31"], n=32, method="finite-volume")
    assert "tol" not in fv.attrs  # the relaxation's tol is not the state's
    for d, method in ((ds, "collocation"), (fv, "finite-volume")):
        path = tmp_path / f"{method}.nc"
        path.write_bytes(netcdf_bytes(d))
        title = xr.load_dataset(path).attrs["title"]
        assert title == f"granpde sensitivities of the steady profiles ({method})"
        assert_cf_clean(path)


def test_the_default_warns_where_phi_leaves_the_unit_interval():
    """N = 0.95 packs phi beyond 1 (max 1.062): solve_steady and the finite
    volume's relaxation warn of it, the collocation default said nothing."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", granpde.ParameterWarning)  # N > phi_c
        p = Params(N=0.95)
        with pytest.warns(PhysicalRangeWarning, match=r"^sensitivity: converged"):
            ds = granpde.sensitivity(p, ["N"], n=32)
        assert float(ds["phi"].max()) > 1.0
        with warnings.catch_warnings():
            warnings.simplefilter("error", PhysicalRangeWarning)
            granpde.sensitivity(Params(), ["N"], n=32)  # in [0, 1]: no warning


def test_a_relaxation_method_that_is_not_used_warns():
    """RelaxSettings(method="ros2") was switched to ptc silently: the finite
    volume's steady state is ptc's and Newton's whatever the method."""
    ros2 = RelaxSettings(method="ros2", n=32)
    with pytest.warns(IgnoredOptionWarning, match=r"settings.method='ros2' does"):
        ds = granpde.sensitivity(Params(), ["N"], ros2, method="finite-volume")
    same = granpde.sensitivity(Params(), ["N"], n=32, method="finite-volume")
    np.testing.assert_array_equal(ds["dphi_dp"], same["dphi_dp"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", IgnoredOptionWarning)
        ptc = RelaxSettings(method="ptc", n=32)
        granpde.sensitivity(Params(), ["N"], ptc, method="finite-volume")
