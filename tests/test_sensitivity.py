"""Sensitivities of the steady profiles (granpde.sensitivity)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from test_netcdf_cf import assert_cf_clean

import granpde
from granpde import Params, RelaxSettings
from granpde.cli import main
from granpde.discretization import coefficients
from granpde.sensitivity import (
    bordered_residual,
    parameter_derivatives,
    steady_sensitivities,
    steady_state,
)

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
    stencil = ((1, 2 / 3), (-1, -2 / 3), (2, -1 / 12), (-2, 1 / 12))
    out = {}
    for name in names:
        h = _step(p, name, rel)
        acc = 0.0
        for k, w in stencil:
            q = p.replace(**{name: getattr(p, name) + k * h})
            ds = granpde.solve_steady(q, tol=1e-12, y=y)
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
    from granpde.fv_steady import bordered_jacobian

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
