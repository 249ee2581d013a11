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


def _steady_differences(p, names, y, rel, points):
    """Central differences of solve_steady (tol 1e-10) at positions y."""
    stencil = {2: ((1, 0.5), (-1, -0.5)), 4: ((1, 2 / 3), (-1, -2 / 3))}
    stencil[4] += ((2, -1 / 12), (-2, 1 / 12))
    out = {}
    for name in names:
        h = _step(p, name, rel)
        acc = 0.0
        for k, w in stencil[points]:
            q = p.replace(**{name: getattr(p, name) + k * h})
            ds = granpde.solve_steady(q, tol=1e-10, y=y)
            acc = acc + w * np.stack([ds["U"].values, ds["phi"].values])
        out[name] = acc / h
    return out


def _errors(p, names, ns, rel, points):
    faces = {n: np.linspace(-1, 1, n + 1) for n in ns}
    cells = {n: -1 + (np.arange(n) + 0.5) * 2 / n for n in ns}
    y = np.unique(np.concatenate([*faces.values(), *cells.values()]))
    ref = _steady_differences(p, names, y, rel, points)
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


def _check_second_order(err, names, ns, phi_from=256):
    """Observed order > 1.8 between successive n: U from the coarsest grid, phi
    once the grid resolves the compaction step (width ~ 1/S = 0.01)."""
    for name in names:
        for a, b in zip(ns[:-1], ns[1:], strict=True):
            order = np.log2(np.array(err[name, a]) / np.array(err[name, b]))
            assert order[0] > 1.8, (name, "U", a, b, order)
            if a >= phi_from:
                assert order[1] > 1.8, (name, "phi", a, b, order)
        # and the error constant is moderate: relative error below 32 / n^2.
        # The largest constant, about 22 (docs/calibration.md), is that of S:
        # dU/dS lives in the compaction front, whose width is only 1/S = 0.01
        assert max(err[name, ns[-1]]) < 32 / ns[-1] ** 2, name


def test_agrees_with_the_steady_solver_at_second_order():
    """dU/dp, dphi/dp -> derivatives of solve_steady's profiles as O(1/n^2)."""
    names, ns = ("B31", "alpha_deg"), (64, 128, 256, 512, 1024)
    _check_second_order(_errors(Params(), names, ns, 1e-3, 2), names, ns)


@pytest.mark.slow
def test_every_parameter_agrees_with_the_steady_solver_at_second_order():
    ns = (128, 256, 512, 1024)
    _check_second_order(_errors(Params(), ALL, ns, 1e-3, 4), ALL, ns)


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
