"""granpde.datasets.coarse_grain on synthetic particle sets whose profiles are known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import trapezoid

from granpde.datasets.coarse_grain import (
    COMPONENTS,
    ProfileAccumulator,
    gaussian,
    line_kernel,
    remove_shear_broadening,
)

H, AREA, W = 10.0, 4.0, 0.5


def uniform_layer(m: int = 4000, phi: float = 0.4):
    """Particles on a fine uniform ladder of heights: density uniform in [0, H]."""
    z = (np.arange(m) + 0.5) * H / m
    volume = np.full(m, phi * AREA * H / m)
    return z, volume


def accumulator(dz: float = 0.05) -> ProfileAccumulator:
    return ProfileAccumulator(np.arange(0.0, H + dz / 2, dz), W, 0.0, H, AREA)


def test_uniform_density_gives_constant_phi_up_to_the_plates():
    z, vol = uniform_layer()
    acc = accumulator()
    v = np.zeros((z.size, 3))
    acc.add_particles(z, v, vol, vol)  # mass = volume: density 1
    acc.finish_snapshot()
    f = acc.fields()
    # measured max |phi/0.4 - 1| = 2e-8 (ladder spacing 2.5e-3 << width); the
    # unreflected kernel gives 0.5 at the plates, so the test can fail
    assert np.max(np.abs(f["phi"] / 0.4 - 1.0)) < 1e-6
    assert f["rho_plain"][0] / 0.4 == pytest.approx(0.5, abs=1e-3)
    # the mean over the gap is N exactly (mass kept by the images)
    assert trapezoid(f["phi"], acc.zg) / H == pytest.approx(0.4, rel=1e-6)


def test_mean_volume_fraction_is_kept_for_particles_near_the_plates():
    rng = np.random.default_rng(3)
    z = np.concatenate([rng.uniform(0.0, 0.6, 300), rng.uniform(H - 0.6, H, 300)])
    vol = rng.uniform(0.4, 0.6, z.size)
    acc = accumulator(0.01)
    acc.add_particles(z, np.zeros((z.size, 3)), vol, vol)
    acc.finish_snapshot()
    phi = acc.fields()["phi"]
    # measured relative error 3e-7 (trapezoid on dz = 0.01); without images
    # about 40% of these particles' volume would fall outside the gap
    assert trapezoid(phi, acc.zg) == pytest.approx(vol.sum() / AREA, rel=1e-5)


def test_linear_velocity_and_temperature_in_the_interior():
    z, vol = uniform_layer()
    v = np.zeros((z.size, 3))
    v[:, 0] = 2.0 * z
    # fluctuations +-a in y alternate along the ladder: variance a^2 in y
    a = 0.3
    v[:, 1] = a * np.where(np.arange(z.size) % 2 == 0, 1.0, -1.0)
    acc = accumulator()
    acc.add_particles(z, v, vol, vol)
    acc.finish_snapshot()
    f = acc.fields()
    inner = (acc.zg > 6 * W) & (acc.zg < H - 6 * W)
    # a symmetric kernel reproduces a linear profile away from the plates
    # (measured 2e-9 beyond 6 widths, 9e-6 at 4: the images decay as
    # exp(-(2z/w)^2 / 2)); near a plate they bias U towards |z|
    assert np.max(np.abs(f["u"][0][inner] - 2.0 * acc.zg[inner])) < 1e-6
    # the shear 2z inside the kernel looks like a temperature of (2 w)^2 / 3
    # until removed
    assert np.allclose(f["temperature"][inner], (a**2 + 4 * W**2) / 3, rtol=1e-6)
    f = remove_shear_broadening(f, acc.zg, W)
    # kinetic stress: -rho <v'v'>
    i = COMPONENTS.index("yy")
    assert np.allclose(f["stress_kinetic"][i][inner], -0.4 * a**2, rtol=1e-3)
    assert np.allclose(f["temperature"][inner], a**2 / 3, rtol=1e-3)
    j = COMPONENTS.index("xx")
    assert np.max(np.abs(f["stress_kinetic"][j][inner])) < 1e-6


def test_line_kernel_integrates_to_one_and_matches_a_point_for_flat_pairs():
    zg = np.linspace(-5.0, 15.0, 4001)
    z1 = np.array([3.0, 4.0, 5.0])
    z2 = np.array([2.2, 4.0, 6.0])
    lk = line_kernel(zg, z1, z2, W)
    assert np.allclose(trapezoid(lk, zg, axis=0), 1.0, atol=1e-9)
    assert np.allclose(lk[:, 1], gaussian(zg - 4.0, W))


def test_contact_stress_balances_the_weight_of_a_column():
    """A static column of n unit grains: contact stress against weight."""
    n, m, g = 12, 1.0, 1.0
    zp = 0.5 + np.arange(n, dtype=float)  # grain i at 0.5 + i, touching
    # contact of grain i+1 (1) on grain i (2): branch r1 - r2 = +1 in z, force
    # on the upper grain from the lower one = weight of the grains above it
    z1 = zp[1:]
    branch = np.zeros((n - 1, 3))
    branch[:, 2] = 1.0
    force = np.zeros((n - 1, 3))
    force[:, 2] = m * g * (n - 1 - np.arange(n - 1))
    zg = np.linspace(0.0, float(n), 961)
    acc = ProfileAccumulator(zg, 0.4, 0.0, float(n), 1.0)
    acc.add_particles(zp, np.zeros((n, 3)), np.full(n, m), np.full(n, 0.5))
    acc.add_contacts(z1, branch, force)
    acc.finish_snapshot()
    f = acc.fields()
    szz = f["stress_contact"][COMPONENTS.index("zz")]
    # integral identity: int sigma dz = -(1/A) sum f r (the virial)
    total = -float(np.sum(force[:, 2] * branch[:, 2]))
    full = ProfileAccumulator(np.linspace(-6, n + 6, 3001), 0.4, -6.0, n + 6.0, 1.0)
    full.add_contacts(z1, branch, force)
    full.finish_snapshot()
    assert trapezoid(-full.contact[2], full.zg) == pytest.approx(total, rel=1e-6)
    # momentum balance d(sigma_zz)/dz = rho g with the unreflected density,
    # more than 2.5 widths from the column's ends, where the floor's reaction
    # and the free top are (measured max error 9e-5 of rho g: np.gradient)
    dsdz = np.gradient(szz, zg)
    inner = (zg > 3.0) & (zg < n - 3.0)
    rho = f["rho_plain"]
    assert np.max(np.abs(dsdz[inner] - rho[inner] * g)) < 1e-3 * g


def test_bad_width_and_no_snapshot_are_errors():
    with pytest.raises(ValueError, match="4 kernel widths"):
        ProfileAccumulator(np.linspace(0, 1, 5), 0.5, 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="no snapshot"):
        accumulator().fields()
