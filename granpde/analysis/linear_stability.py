"""Linear stability of the steady flow: the spectrum of the relaxation.

The relaxation integrates ``dz/dt = f(z)`` on the staggered grid
(:mod:`granpde.relaxation.discretization`): the U rows are the x-momentum
balance divided by the face volume fraction (the mass matrix ``phi_f``, in physical
time), the phi rows the divergence of the mobility flux (pseudo-time, scaled by the
mobility). A small perturbation ``dz`` of the steady state ``z*`` therefore evolves
as ``d(dz)/dt = J dz`` with ``J = df/dz(z*)``, the exact banded Jacobian
:func:`~granpde.relaxation.discretization.jacobian_analytic` that ros2 and ptc
factor at every step. The eigenvalues of ``J`` are the growth rates of the
relaxation's modes, in the time ``t`` of :func:`granpde.relax`; their real parts say
how fast each mode decays, the slowest one how long the relaxation takes near its
end.

**The conserved-mass mode.** The phi rows are a flux divergence, so the sum
of the phi entries of ``J dz`` is 0 for every ``dz``: ``e^T J = 0`` with ``e``
1 at every phi unknown. ``J`` has the eigenvalue 0, whose eigenvector is the
change of the steady state with the mean volume fraction N (a neighbouring
steady state, not a mode that decays), and every other eigenvector has
``e . v = 0``. This mode is excluded exactly: shift-invert works with the
bordered operator ``b -> x``, ``J x + c e mu = b``, ``e . x = 0``, which is
``J^-1`` on the mass-conserving subspace and maps the mass direction to 0
(eigenvalue infinity, never among the ones found).

**Eigen-solver.** :func:`scipy.sparse.linalg.eigs` in shift-invert mode at
sigma = 0 on that operator
(:meth:`granpde.relaxation.fv_steady.SteadyJacobian.conserving`:
one banded LU of the steady system's Jacobian, reused at every ARPACK
iteration): the eigenvalues nearest 0, which for this dissipative operator
are the slowest ones; they are sorted by growth rate. The left eigenvectors
(the pseudo-time share) come from inverse iteration at each eigenvalue, and
so does the 2n check (:func:`leading_2n`: the eigenvalue of the 2n-cell
Jacobian nearest the n-cell one, from its mode interpolated). At
n = 256 the eigen-solve takes about 2 ms, a dense eigen-decomposition of the
511 x 511 matrix about 200 ms (measured on the shared 2-core machine,
medians); ``tests/analysis/test_linear_stability.py`` checks the modes and the shares
against the dense spectrum at small n.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np
import xarray as xr
from scipy.sparse.linalg import (
    ArpackError,
    ArpackNoConvergence,
    LinearOperator,
    eigs,
)

from ..core.checks import check_stability, flag
from ..core.deprecation import renamed_keyword
from ..core.errors import StabilityError
from ..core.params import Params
from ..io.netcdf import dimensionless, param_attrs, var_attrs
from ..relaxation import discretization as disc
from ..relaxation import fv_steady as fv
from ..relaxation.fv_steady import jacobian_sparse  # noqa: F401  (its old home: kept importable)
from ..relaxation.grid import cell_centres, face_values, faces, prolong
from ..relaxation.run import relax
from ..settings.relax import RelaxSettings

__all__ = [
    "stability",
    "Spectrum",
    "spectrum",
    "steady_point",
    "MASS_MODE",
    "decay_rate",
    "leading_2n",
]

#: what the excluded zero mode is (the attribute ``excluded_mode``)
MASS_MODE = (
    "the conserved-mass mode: eigenvalue 0, eigenvector dz/dN (the change of "
    "the steady state with the mean volume fraction N, a neighbouring steady "
    "state, not a decaying mode); excluded exactly by the constraint "
    "sum(dphi) = 0"
)


def steady_point(
    params: Params,
    settings: RelaxSettings | None = None,
    *,
    initial: np.ndarray | None = None,
    z0: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """The discrete steady state of the relaxation, polished to round-off.

    From ``initial`` (interleaved unknowns, any number of cells: it is
    interpolated) by Newton's method if given and if that converges, else by
    ``relax(method="ptc", keep_trajectory=False)`` with ``settings`` and then
    Newton's method (:func:`granpde.relaxation.fv_steady.steady_state`). ``z0`` is the
    deprecated name of ``initial``.

    Returns:
        the interleaved steady state on ``settings.n`` cells and max |f| there.
    Raises:
        FiniteVolumeSteadyError: neither way converged.
        RelaxationError: the ptc relaxation failed.
    """
    initial = renamed_keyword("steady_point", "z0", z0, "initial", initial)
    res = fv.steady_state(params, settings, initial)
    return res.z, res.rate_residual


class Spectrum:
    """Leading eigenvalues and eigenvectors of the relaxation at a steady state.

    Attributes:
        values: complex eigenvalues, by decreasing real part, shape (k,).
        vectors: unit eigenvectors (root-mean-square norm 1, largest entry
            real and positive) in the interleaved layout, shape (m, k).
        mass_check: max |e . v| over the modes (0 up to round-off: none of
            them is the mass mode).
        pseudo_time_share: d ln(growth rate) / d ln(mobility) of each mode:
            1 for a mode of the phi (pseudo-time) relaxation, 0 for one of
            the U equation (physical time).
    """

    def __init__(self, values, vectors, mass_check, pseudo_time_share):
        self.values, self.vectors, self.mass_check = values, vectors, mass_check
        self.pseudo_time_share = pseudo_time_share

    @property
    def leading(self) -> complex:
        """The eigenvalue of largest real part."""
        return complex(self.values[0])


def spectrum(
    z: np.ndarray,
    coef: np.ndarray,
    modes: int = 6,
    *,
    lu: fv.SteadyJacobian | None = None,
    share: bool = True,
    v0: np.ndarray | None = None,
) -> Spectrum:
    """The ``modes`` slowest modes of the relaxation's linearisation at ``z``.

    Args:
        z: a steady interleaved state.
        coef: :func:`granpde.relaxation.discretization.coefficients` of its parameters.
        modes: number of eigenvalues (the mass mode is never among them).
        lu: the factored Jacobian of the steady system at z
            (:class:`granpde.relaxation.fv_steady.SteadyJacobian`), if known.
        share: also compute the pseudo-time share of each mode (a second
            eigen-solve, for the left eigenvectors); NaN otherwise.
        v0: ARPACK's start vector (real, length m; default random), e.g. a
            mode of a coarser grid interpolated.

    Raises:
        StabilityError: ARPACK did not converge.
        FiniteVolumeSteadyError: the Jacobian of the steady system is singular.
    """
    m = z.size
    n = (m + 1) // 2
    if not (isinstance(modes, (int, np.integer)) and 1 <= modes <= m - 3):
        msg = f"modes={modes!r} must be an integer in [1, {m - 3}] at n={n}"
        raise ValueError(msg)
    if lu is None:
        lu = fv.SteadyJacobian.at(z, coef)
    # eigs takes the matrix for its shape only: in shift-invert mode at a
    # real sigma it applies OPinv alone
    J = LinearOperator((m, m), matvec=lu.matvec, dtype=float)
    OP = LinearOperator((m, m), matvec=lu.conserving, dtype=float)
    try:
        w, V = eigs(
            J, k=modes, sigma=0.0, OPinv=OP, which="LM", ncv=_ncv(modes, m), v0=v0
        )
    except (ArpackNoConvergence, ArpackError) as err:
        msg = f"the eigen-solver did not converge at n={n}: {err}"
        raise StabilityError(msg) from err
    order = np.lexsort((-w.imag, -w.real))
    w, V = w[order], V[:, order]
    V = V / np.sqrt(np.sum(np.abs(V) ** 2, axis=0) / m)
    big = np.argmax(np.abs(V), axis=0)
    V = V * (np.abs(V[big, range(V.shape[1])]) / V[big, range(V.shape[1])])
    e = np.zeros(m)
    e[0::2] = 1.0
    mass_check = float(np.max(np.abs(e @ V)) / math.sqrt(m))
    shares = _pseudo_time_share(lu, w, V) if share else np.full(w.size, np.nan)
    return Spectrum(w, V, mass_check, shares)


def _ncv(modes: int, m: int) -> int | None:
    """ARPACK's Krylov dimension: 8 for the leading mode alone (the 2n check,
    a branch's growth rates), whose default 20 costs four times as much for
    the same eigenvalue (1.0-1.4 ms against 1.9-4.0 ms at n = 512, base, G =
    10 and S = 3000, values within 1e-12 relative); ARPACK's default
    otherwise."""
    return min(8, m - 1) if modes == 1 else None


def _pseudo_time_share(lu: fv.SteadyJacobian, w, V) -> np.ndarray:
    """d ln(lambda) / d ln(mobility) of each mode, from the left eigenvectors.

    The mobility multiplies the phi rows of J and leaves the steady state
    alone, so ``mob dlambda/dmob = u^T P v / u^T v`` with ``u`` the left
    eigenvector and ``P`` the projection on the phi unknowns (the
    eigenvalue's first-order perturbation). Each left eigenvector comes from
    inverse iteration on ``(J - lambda I)^T`` at the eigenvalue found (two
    steps; one banded LU each, complex for a complex lambda: 0.1 ms at n =
    256, against 2 ms for a shift-invert eigen-solve of J^T); for lambda != 0
    it needs no mass constraint. NaN where that matrix is exactly singular or
    the vector not finite.
    """
    band_t = fv.transposed_band(lu.band)
    share = np.full(w.size, np.nan)
    for i, lam in enumerate(w):
        u = fv.left_eigenvector(band_t, complex(lam))
        if u is None:
            continue
        v = V[:, i]
        share[i] = float(np.real((u[0::2] @ v[0::2]) / (u @ v)))
    return share


def stability(
    params: Params | None = None,
    *,
    settings: RelaxSettings | None = None,
    n: int | None = None,
    modes: int = 6,
    check_convergence: bool = True,
    initial: np.ndarray | None = None,
    z0: np.ndarray | None = None,
) -> xr.Dataset:
    """The leading eigenvalues of the relaxation's linearisation at its steady state.

    Args:
        params: the model parameters (default: the base case).
        settings: relaxation settings: ``n`` (cells), ``mobility`` (the
            pseudo-time scale of phi) and the tolerances of the ptc solve of the
            steady state (the method is always ptc, without a trajectory;
            another ``method`` warns
            :class:`~granpde.core.errors.IgnoredOptionWarning`).
        n: the number of cells, instead of ``settings.n``.
        modes: how many eigenvalues (the slowest ones).
        check_convergence: also compute the leading eigenvalue at 2n and
            report the change in the attributes.
        initial: a guess of the steady state (interleaved, any n), e.g. a
            neighbour on a branch; Newton's method from it replaces the ptc
            solve.
        z0: deprecated name of ``initial``.

    Returns:
        Dataset with ``growth_rate`` and ``frequency`` (real and imaginary
        parts of the eigenvalues) along ``mode``; the eigenmodes ``U_mode``
        (at the faces) and ``phi_mode`` (at the cells), real parts, with
        ``U_mode_imag`` and ``phi_mode_imag``; ``U_share`` (the fraction of
        each mode's norm in U); the steady ``U`` and ``phi``;
        ``relaxation_time`` = 1/|leading growth rate|. The attributes hold the
        parameters, ``n``, ``mobility``, ``excluded_mode``, ``stable``,
        ``leading_growth_rate`` and (with ``check_convergence``)
        ``leading_growth_rate_2n``, ``growth_rate_change_2n`` (relative) and
        ``check_2n`` (how the 2n value was found: :func:`leading_2n`).

    Raises:
        StabilityError: the eigen-solver failed.
        FiniteVolumeSteadyError: no steady state (Newton's method failed;
            a NumericalError, as StabilityError).
        RelaxationError: the ptc relaxation to the steady state failed.
        ValueError, TypeError: bad arguments.
    """
    initial = renamed_keyword("stability", "z0", z0, "initial", initial)
    start = time.perf_counter()
    p = Params.or_default(params)
    if n is not None:
        n = RelaxSettings.check_field("n", n, "stability")
    s = fv.ptc_settings(settings, "stability", **({} if n is None else {"n": n}))
    fv.warn_not_ptc(settings, "stability", "stability")
    check_convergence = flag("check_convergence", check_convergence, "stability")
    modes = check_stability(s.n, modes, check_convergence)
    coef = disc.coefficients(p, s.mobility)
    initial = None if initial is None else np.asarray(initial, dtype=float)
    res = fv.steady_state(p, s, initial)
    t_steady = time.perf_counter() - start
    z = res.z
    spec = spectrum(z, coef, modes, lu=fv.SteadyJacobian.at(z, coef))
    ds = make_stability_dataset(p, s, z, spec, res.rate_residual)
    ds.attrs["steady_wall_time"] = t_steady
    if check_convergence:
        lead2, how = leading_2n(p, s, z, spec)
        lead = spec.leading
        ds.attrs["leading_growth_rate_2n"] = lead2.real
        ds.attrs["growth_rate_change_2n"] = abs(lead2 - lead) / abs(lead)
        ds.attrs["check_2n"] = how
    ds.attrs["wall_time"] = time.perf_counter() - start
    return ds


def leading_2n(
    p: Params, s: RelaxSettings, z: np.ndarray, spec: Spectrum
) -> tuple[complex, str]:
    """The leading eigenvalue on 2n cells, computed there afresh: the 2n check.

    The steady state on 2n cells by Newton's method from z interpolated
    (:func:`granpde.relaxation.fv_steady.steady_state`), then the eigenvalue of its
    Jacobian J nearest the n-cell one, by inverse iteration
    (:func:`granpde.relaxation.fv_steady.eigenpair_near`: shift the n-cell eigenvalue,
    start its eigenvector interpolated, until ``||x - mu v|| <= 1e-10 |mu|``
    for ``x = (J - shift I)^-1 v``, ``mu = v^H x``, or below 1e-8 and no
    longer halving (the round-off floor of a fine grid); 2-4 solves of one
    banded LU). Accepted if it converged and is nearer the n-cell leading
    eigenvalue than half the gap to the next (so that it is the same mode);
    otherwise ARPACK's shift-invert at 0 on 2n cells, from the same start.

    Returns:
        the eigenvalue, and how it was found (the attribute ``check_2n``).
    """
    n2 = 2 * s.n
    coef = disc.coefficients(p, s.mobility)
    z2 = fv.steady_state(p, s, z, n=n2).z
    lead = spec.leading
    mode = spec.vectors[:, 0]
    start = prolong(mode.real, n2, None)
    if lead.imag != 0.0:
        start = start + 1j * prolong(mode.imag, n2, None)
    band = fv.jacobian_band(z2, coef)
    it = fv.eigenpair_near(band, lead, start)
    gap = abs(spec.values[1] - lead) if spec.values.size > 1 else math.inf
    if it.converged and abs(it.value - lead) < 0.5 * gap:
        how = (
            f"inverse iteration at the n-cell eigenvalue: {it.steps} steps, "
            f"residual {it.residual:.1e}"
        )
        return it.value, how
    lu2 = fv.SteadyJacobian(band)
    lead2 = spectrum(z2, coef, 1, lu=lu2, share=False, v0=start.real).leading
    return lead2, "scipy.sparse.linalg.eigs, shift-invert at sigma = 0"


def make_stability_dataset(
    p: Params, s: RelaxSettings, z: np.ndarray, spec: Spectrum, residual: float
) -> xr.Dataset:
    """The Dataset of :func:`stability` from a steady state and its spectrum."""
    n = (z.size + 1) // 2
    k = spec.vectors.shape[1]
    lead = spec.leading
    data = {
        **_spectrum_variables(spec),
        **_mode_variables(spec.vectors, n),
        "U": ("y_face", face_values(z), var_attrs("U")),
        "phi": ("y", z[0::2].copy(), var_attrs("phi")),
        "relaxation_time": (
            (),
            1.0 / abs(lead.real),
            dimensionless("relaxation time 1 / |leading growth rate| (time of relax)"),
        ),
    }
    attrs = {
        "title": "granpde linear stability of the steady flow",
        **param_attrs(p),
        "solver": "granpde (stability: ptc, Newton, shift-invert eigs)",
        "n": s.n,
        "mobility": s.mobility,
        "tol": s.tol,
        "excluded_mode": MASS_MODE,
        "mass_check": spec.mass_check,
        "steady_residual": residual,
        "leading_growth_rate": lead.real,
        "leading_frequency": lead.imag,
        "stable": int(lead.real < 0),
        "eigen_solver": "scipy.sparse.linalg.eigs, shift-invert at sigma = 0",
    }
    # a shallow copy of the cached coordinates: their indexes are built once
    # (the Dataset 0.9 -> 0.5 ms at n = 256; index values are read-only, and
    # a copy's attributes its own)
    return xr.Dataset(data, coords=_coordinates(n, k).copy(), attrs=attrs)


@functools.lru_cache(maxsize=8)
def _coordinates(n: int, k: int) -> xr.Coordinates:
    """The coordinates of :func:`make_stability_dataset`: k modes on n cells."""
    return xr.Coordinates(
        {
            "mode": xr.IndexVariable(
                "mode", np.arange(k), {"long_name": "mode number, slowest first"}
            ),
            "y": xr.IndexVariable("y", cell_centres(n), var_attrs("y")),
            "y_face": xr.IndexVariable("y_face", faces(n), var_attrs("y_face")),
        }
    )


def _spectrum_variables(spec: Spectrum) -> dict:
    """The variables along ``mode``: growth rate, frequency, the shares of U
    and of the pseudo-time."""
    V = spec.vectors
    share = np.sum(np.abs(V[1::2]) ** 2, axis=0) / np.sum(np.abs(V) ** 2, axis=0)
    rate = "growth rate of the mode: real part of the eigenvalue"
    return {
        "growth_rate": ("mode", spec.values.real, dimensionless(rate)),
        "frequency": (
            "mode",
            spec.values.imag,
            dimensionless(
                "angular frequency of the mode: imaginary part of the eigenvalue"
            ),
        ),
        "U_share": (
            "mode",
            share,
            dimensionless("fraction of the mode's squared norm in U (rest: phi)"),
        ),
        "pseudo_time_share": (
            "mode",
            spec.pseudo_time_share,
            dimensionless(
                "d ln(growth rate) / d ln(mobility): 1 for a mode of the phi "
                "pseudo-time relaxation, 0 for one of U in physical time (from "
                "left and right eigenvectors, so it may leave [0, 1] a little)"
            ),
        ),
    }


def _mode_variables(V: np.ndarray, n: int) -> dict:
    """The eigenmodes of U (at the faces, 0 at the plates) and of phi (at the
    cells), real and imaginary parts, from the interleaved eigenvectors."""
    k = V.shape[1]
    U_mode = np.zeros((k, n + 1), dtype=complex)
    U_mode[:, 1:-1] = V[1::2].T
    phi_mode = V[0::2].T
    return {
        "U_mode": (
            ("mode", "y_face"),
            U_mode.real,
            dimensionless("eigenmode of U, real part (rms norm of U and phi: 1)"),
        ),
        "U_mode_imag": (
            ("mode", "y_face"),
            U_mode.imag,
            dimensionless("eigenmode of U, imaginary part"),
        ),
        "phi_mode": (
            ("mode", "y"),
            phi_mode.real,
            dimensionless("eigenmode of phi, real part (rms norm of U and phi: 1)"),
        ),
        "phi_mode_imag": (
            ("mode", "y"),
            phi_mode.imag,
            dimensionless("eigenmode of phi, imaginary part"),
        ),
    }


def decay_rate(
    params: Params,
    reference: xr.Dataset,
    *,
    n: int,
    rtol: float = 1e-8,
    window: tuple[float, float] = (1e-7, 1e-3),
) -> tuple[float, int]:
    """Late-time decay rate of a ros2 relaxation towards ``reference``: the
    slope of ln(max distance) in t while that distance falls through
    ``window``, and the number of frames in the window. The check of the
    spectrum against the time evolution (the tests and
    ``benchmarks/stability.py``).

    The trajectory must be time-accurate down to the window's lower end: at
    the default rtol = 1e-3 the step error, not the model, sets the tail (the
    slope of the base case at n = 64 is -0.909 there, -1.0568 at rtol = 1e-8,
    against the eigenvalue -1.0565).

    Args:
        params: the model parameters.
        reference: the steady state (``U`` on ``y_face``, ``phi`` on ``y`` at
            ``n`` cells), e.g. a :func:`stability` Dataset.
        n: cells of the relaxation.
        rtol: ros2's relative tolerance (atol = 1e-4 rtol).
        window: (low, high) distances between which the slope is fitted.
    """
    ds = relax(
        params,
        n=n,
        method="ros2",
        tol=1e-11,
        rtol=rtol,
        atol=rtol * 1e-4,
        frames_per_decade=40,
        max_frames=5000,
        progress=False,
    )
    dU = np.abs(ds["U"].values - reference["U"].values).max(axis=1)
    dphi = np.abs(ds["phi"].values - reference["phi"].values).max(axis=1)
    dist = np.maximum(dU, dphi)
    sel = (dist < window[1]) & (dist > window[0])
    if sel.sum() < 2:
        return float("nan"), int(sel.sum())
    slope = np.polyfit(ds["t"].values[sel], np.log(dist[sel]), 1)[0]
    return float(slope), int(sel.sum())
