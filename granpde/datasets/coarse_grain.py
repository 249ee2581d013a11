"""Coarse-graining of particle data into profiles across the gap.

Discrete particles (positions, velocities, masses, volumes) and their contact
forces become continuum fields of the wall-normal coordinate: volume fraction,
density, velocity, kinetic and contact stress, granular temperature. The
kernel is a Gaussian of standard deviation ``width`` (Weinhart, Thornton,
Luding & Bokhove, Granular Matter 14, 2012, use Gaussian or Lucy kernels of
width about a particle radius instead of bins).

Boundary treatment (their section 4): a kernel cut off at the plate loses the
mass of the particles next to it, so a material of uniform density would show
an artificial drop of density over one kernel width at each plate. Here the
mass-like fields (volume fraction, density, momentum, kinetic stress) use the
kernel reflected at both plates (the method of images): its integral over the
gap is one for every particle inside, so the coarse-grained volume fraction
integrates to the true mean volume fraction and a uniform material gives a
uniform profile up to the plates. The contact stress uses the unreflected
kernel integrated along each branch vector (the line integral of Goldhirsch
and Weinhart et al.), with the frozen plate grains as contact partners: its
divergence is then exactly the contact force density that the particles
feel, so the momentum balance holds across the gap.

Pure numpy; nothing here knows about the DEM code that made the data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

__all__ = [
    "ProfileAccumulator",
    "gaussian",
    "line_kernel",
    "remove_shear_broadening",
]

_SQRT2PI = np.sqrt(2.0 * np.pi)


def gaussian(z: np.ndarray, width: float) -> np.ndarray:
    """The one-dimensional Gaussian kernel of standard deviation ``width``."""
    return np.exp(-0.5 * (z / width) ** 2) / (_SQRT2PI * width)


def reflected_kernel(
    zg: np.ndarray, zp: np.ndarray, width: float, lo: float, hi: float
) -> np.ndarray:
    """Kernel of particles ``zp`` at grid ``zg``, reflected at ``lo`` and ``hi``.

    Returns an array (len(zg), len(zp)). Two images per plate: enough while
    the gap is wider than a few kernel widths (checked by the caller).
    """
    d = zg[:, None] - zp[None, :]
    k = gaussian(d, width)
    k += gaussian(zg[:, None] + zp[None, :] - 2.0 * lo, width)
    k += gaussian(zg[:, None] + zp[None, :] - 2.0 * hi, width)
    return k


def line_kernel(
    zg: np.ndarray, z1: np.ndarray, z2: np.ndarray, width: float
) -> np.ndarray:
    """The kernel integrated along the segments from ``z2`` to ``z1``.

    ``int_0^1 psi(z - z2 - s (z1 - z2)) ds`` for every grid point and segment:
    (Phi((z - z2)/w) - Phi((z - z1)/w)) / (z1 - z2), and psi(z - z1) where the
    segment is flat (|z1 - z2| below 1e-9 width).
    """
    dz = z1 - z2
    flat = np.abs(dz) < 1e-9 * width
    safe = np.where(flat, 1.0, dz)
    out = (
        ndtr((zg[:, None] - z2[None, :]) / width)
        - ndtr((zg[:, None] - z1[None, :]) / width)
    ) / safe[None, :]
    if np.any(flat):
        out[:, flat] = gaussian(zg[:, None] - z1[None, flat], width)
    return out


#: the six independent components of a symmetric tensor, in this order
COMPONENTS = ("xx", "yy", "zz", "xy", "xz", "yz")
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


@dataclass
class ProfileAccumulator:
    """Sums of kernel-weighted particle data over snapshots.

    The profile is along the third coordinate (index 2) between the plates
    ``lo`` and ``hi``; ``area`` is the area of the periodic cross-section.
    Call :meth:`add_particles` and :meth:`add_contacts` once per snapshot and
    :meth:`finish_snapshot` after both, then :meth:`fields` for the profiles
    averaged over the snapshots added since the last :meth:`reset`.

    Attributes:
        zg: the grid of the profile, inside [lo, hi].
        width: the kernel's standard deviation.
        lo, hi: the plates' positions.
        area: the cross-section's area.
    """

    zg: np.ndarray
    width: float
    lo: float
    hi: float
    area: float

    def __post_init__(self) -> None:
        if not self.hi - self.lo > 4.0 * self.width:
            msg = (
                f"gap {self.hi - self.lo} must exceed 4 kernel widths "
                f"(width={self.width}) for the reflected kernel"
            )
            raise ValueError(msg)
        self.zg = np.asarray(self.zg, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Forget every snapshot added so far."""
        n = self.zg.size
        self.count = 0
        self.vol = np.zeros(n)
        self.mass = np.zeros(n)
        self.mass_plain = np.zeros(n)
        self.mom = np.zeros((3, n))
        self.mvv = np.zeros((6, n))
        self.contact = np.zeros((6, n))

    def add_particles(
        self, z: np.ndarray, v: np.ndarray, mass: np.ndarray, volume: np.ndarray
    ) -> None:
        """Add the mobile particles of one snapshot (heights, velocities (n, 3))."""
        k = reflected_kernel(self.zg, z, self.width, self.lo, self.hi) / self.area
        self.vol += k @ volume
        self.mass += k @ mass
        self.mass_plain += (
            gaussian(self.zg[:, None] - z[None, :], self.width) @ mass
        ) / self.area
        km = k * mass[None, :]
        self.mom += (km @ v).T
        for c, (a, b) in enumerate(_PAIRS):
            self.mvv[c] += km @ (v[:, a] * v[:, b])

    def add_contacts(
        self, z1: np.ndarray, branch: np.ndarray, force: np.ndarray
    ) -> None:
        """Add the contacts of one snapshot.

        Args:
            z1: height of the first particle of each contact.
            branch: r1 - r2, the branch vectors (n, 3), periodic images resolved.
            force: the force on particle 1 from particle 2 (n, 3).
        """
        if len(z1) == 0:
            return
        lk = line_kernel(self.zg, z1, z1 - branch[:, 2], self.width) / self.area
        for c, (a, b) in enumerate(_PAIRS):
            # symmetrised f_a r_b: the contact stress of a pair is symmetric
            # only on average when tangential forces carry torque
            fr = 0.5 * (force[:, a] * branch[:, b] + force[:, b] * branch[:, a])
            self.contact[c] += lk @ fr

    def finish_snapshot(self) -> None:
        """Count one snapshot (after its particles and contacts were added)."""
        self.count += 1

    def fields(self) -> dict[str, np.ndarray]:
        """The profiles averaged over the snapshots added.

        Returns a dict: ``phi`` (volume fraction), ``rho`` (mass density),
        ``rho_plain`` (density with the unreflected kernel, the one whose
        weight balances the contact stress), ``u`` (3, n) velocity,
        ``stress_kinetic``, ``stress_contact``, ``stress`` (6, n; Cauchy,
        tension positive, components in :data:`COMPONENTS`), ``temperature``
        (granular temperature, a third of the trace of the velocity
        fluctuations' covariance).
        """
        if self.count == 0:
            msg = "no snapshot added: nothing to average"
            raise ValueError(msg)
        c = float(self.count)
        mass = self.mass / c
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(mass > 0, self.mom / c / mass, np.nan)
        kin = np.empty((6, self.zg.size))
        for i, (a, b) in enumerate(_PAIRS):
            kin[i] = -(self.mvv[i] / c - mass * u[a] * u[b])
        cont = -self.contact / c
        with np.errstate(invalid="ignore", divide="ignore"):
            temp = -(kin[0] + kin[1] + kin[2]) / (3.0 * mass)
        return {
            "phi": self.vol / c,
            "rho": mass,
            "rho_plain": self.mass_plain / c,
            "u": u,
            "stress_kinetic": kin,
            "stress_contact": cont,
            "stress": kin + cont,
            "temperature": temp,
        }


def remove_shear_broadening(fields: dict, zg: np.ndarray, width: float) -> dict:
    """The kinetic stress and temperature without the kernel's shear broadening.

    The kinetic stress of :meth:`ProfileAccumulator.fields` takes velocity
    fluctuations about the coarse-grained velocity at the kernel's centre, so
    a mean shear inside the kernel counts as fluctuation: for a locally linear
    U and a Gaussian of width w it adds rho w^2 U_a' U_b' to <rho v_a v_b>
    (a granular temperature of w^2 U'^2 / 3 in a flow with none). This
    subtracts that term, with U' from the profile (np.gradient), and returns
    new ``stress_kinetic``, ``stress`` and ``temperature`` (other fields as
    given). Exact for a linear profile away from the plates; within a kernel
    width of a plate the images make it approximate.
    """
    out = dict(fields)
    u, rho = fields["u"], fields["rho"]
    du = np.gradient(u, zg, axis=1)
    kin = fields["stress_kinetic"].copy()
    for i, (a, b) in enumerate(_PAIRS):
        kin[i] = kin[i] + rho * width**2 * du[a] * du[b]
    out["stress_kinetic"] = kin
    out["stress"] = kin + fields["stress_contact"]
    with np.errstate(invalid="ignore", divide="ignore"):
        out["temperature"] = -(kin[0] + kin[1] + kin[2]) / (3.0 * rho)
    return out
