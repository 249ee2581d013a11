"""Linear stability of the steady flow: the spectrum of the relaxation.

The relaxation integrates ``dz/dt = f(z)`` on the staggered grid
(:mod:`granpde.discretization`): the U rows are the x-momentum balance divided
by the face volume fraction (the mass matrix ``phi_f``, in physical time), the
phi rows the divergence of the mobility flux (pseudo-time, scaled by the
mobility). A small perturbation ``dz`` of the steady state ``z*`` therefore
evolves as ``d(dz)/dt = J dz`` with ``J = df/dz(z*)``, the exact banded
Jacobian :func:`~granpde.discretization.jacobian_analytic` that ros2 and ptc
factor at every step. The eigenvalues of ``J`` are the growth rates of the
relaxation's modes, in the time ``t`` of :func:`granpde.relax`; their real
parts say how fast each mode decays, the slowest one how long the relaxation
takes near its end.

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
sigma = 0 on that operator (one sparse LU of the bordered matrix): the
eigenvalues nearest 0, which for this dissipative operator are the slowest
ones; they are sorted by growth rate. At n = 256 this takes about 10 ms, a
dense eigen-decomposition of the 511 x 511 matrix about 0.3-0.7 s (measured
on the shared 2-core machine, medians); ``tests/test_stability.py`` checks
the modes against the dense spectrum at small n.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import scipy.sparse as sp
import xarray as xr
from scipy.sparse.linalg import (
    ArpackError,
    ArpackNoConvergence,
    LinearOperator,
    eigs,
    splu,
)

from . import discretization as disc
from .deprecation import renamed_keyword
from .errors import NumericalError
from .grid import cell_centres, faces, interleave
from .params import Params
from .relax import relax
from .settings import IgnoredOptionWarning, RelaxSettings
from .storage import dimensionless, param_attrs, var_attrs

__all__ = [
    "stability",
    "StabilityError",
    "Spectrum",
    "spectrum",
    "steady_point",
    "jacobian_sparse",
    "MASS_MODE",
    "decay_rate",
]

#: what the excluded zero mode is (the attribute ``excluded_mode``)
MASS_MODE = (
    "the conserved-mass mode: eigenvalue 0, eigenvector dz/dN (the change of "
    "the steady state with the mean volume fraction N, a neighbouring steady "
    "state, not a decaying mode); excluded exactly by the constraint "
    "sum(dphi) = 0"
)


class StabilityError(NumericalError):
    """The steady state or its spectrum could not be computed."""


def jacobian_sparse(z: np.ndarray, coef: np.ndarray) -> sp.csc_matrix:
    """The exact Jacobian ``df/dz`` of the relaxation's rate as a CSC matrix."""
    m = z.size
    n = (m + 1) // 2
    band = np.zeros((m, 2 * disc.KL + disc.KU + 1))
    disc.jacobian_analytic(z, coef, band, np.empty((4, n)))
    rows, offs = np.nonzero(band)
    cols = rows + offs - disc.KL
    return sp.csc_matrix((band[rows, offs], (rows, cols)), shape=(m, m))


def _bordered(J: sp.csc_matrix, n: int):
    """Sparse LU of ``[[J, c e], [c e^T, 0]]``: J with the mass constraint.

    ``c = n / 4`` gives the border the size of J's entries' neighbours (as in
    :func:`granpde.sensitivity.bordered_jacobian`). Assembled from J's
    entries and the border's in one conversion (``sp.bmat`` of the same
    matrix took 0.77 ms against 0.46 ms here, LU included, at n = 128).
    """
    m = J.shape[0]
    C = J.tocoo()
    phi = np.arange(0, m, 2)
    rows = np.concatenate([C.row, phi, np.full(phi.size, m)])
    cols = np.concatenate([C.col, np.full(phi.size, m), phi])
    vals = np.concatenate([C.data, np.full(2 * phi.size, n / 4.0)])
    A = sp.csc_matrix((vals, (rows, cols)), shape=(m + 1, m + 1))
    try:
        return splu(A)
    except RuntimeError as err:  # "Factor is exactly singular"
        msg = f"the mass-constrained Jacobian is singular: {err}"
        raise StabilityError(msg) from err


def _rate(z: np.ndarray, coef: np.ndarray) -> np.ndarray:
    f = np.empty(z.size)
    disc.evaluate(z, coef, f, np.empty((2, (z.size - 1) // 2)))
    return f


def _polish(z: np.ndarray, coef: np.ndarray, N: float, max_iter: int = 20):
    """Newton on ``f(z) = 0``, ``mean(phi) = N`` until round-off.

    Returns:
        z, the max-norm of f at z, and the LU of the last bordered matrix.
    Raises:
        StabilityError: no convergence, phi <= 0 or a non-finite iterate.
    """
    z = z.copy()
    n = (z.size + 1) // 2
    scale = float(np.max(np.abs(z)))
    last = math.inf
    for _ in range(max_iter):
        f = _rate(z, coef)
        lu = _bordered(jacobian_sparse(z, coef), n)
        rhs = np.append(-f, -(n / 4.0) * (z[0::2].sum() - n * N))
        dz = lu.solve(rhs)[:-1]
        z += dz
        step = float(np.max(np.abs(dz)))
        if not (np.all(np.isfinite(z)) and np.all(z[0::2] > 0)):
            break
        if step <= 1e-15 * scale or (step < 1e-11 * scale and step >= 0.5 * last):
            return z, float(np.max(np.abs(_rate(z, coef)))), lu
        last = step
    msg = f"Newton polish of the steady state did not converge (last step {last:.3g})"
    raise StabilityError(msg)


def _prolong(z: np.ndarray, n_new: int, N: float) -> np.ndarray:
    """z on n cells interpolated onto ``n_new`` cells, phi rescaled to mean N."""
    n = (z.size + 1) // 2
    phi = np.interp(cell_centres(n_new), cell_centres(n), z[0::2])
    U = np.interp(faces(n_new), faces(n), np.concatenate([[0.0], z[1::2], [0.0]]))
    phi *= N / phi.mean()
    return interleave(phi, U)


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
    Newton's method. ``z0`` is the deprecated name of ``initial``.

    Returns:
        the interleaved steady state on ``settings.n`` cells and max |f| there.
    Raises:
        StabilityError: neither way converged.
        RelaxationError: the ptc relaxation failed.
    """
    initial = renamed_keyword("steady_point", "z0", z0, "initial", initial)
    s = _ptc_settings(settings)
    coef = disc.coefficients(params, s.mobility)
    if initial is not None:
        try:
            z, res, _ = _polish(
                _prolong(np.asarray(initial, float), s.n, params.N), coef, params.N
            )
            return z, res
        except StabilityError:
            pass
    ds = relax(params, s, progress=False)
    z = interleave(ds["phi"].values[-1], ds["U"].values[-1])
    z, res, _ = _polish(z, coef, params.N)
    return z, res


def _ptc_settings(settings: RelaxSettings | None) -> RelaxSettings:
    s = RelaxSettings() if settings is None else settings
    if not isinstance(s, RelaxSettings):
        msg = f"settings must be a granpde.RelaxSettings, got {type(s).__name__}"
        raise TypeError(msg)
    with warnings.catch_warnings():
        # ros2-only options of a caller's settings do not matter here
        warnings.simplefilter("ignore", IgnoredOptionWarning)
        return s.replace(method="ptc", keep_trajectory=False)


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
    z: np.ndarray, coef: np.ndarray, modes: int = 6, *, lu=None, share: bool = True
) -> Spectrum:
    """The ``modes`` slowest modes of the relaxation's linearisation at ``z``.

    Args:
        z: a steady interleaved state.
        coef: :func:`granpde.discretization.coefficients` of its parameters.
        modes: number of eigenvalues (the mass mode is never among them).
        lu: the LU of the bordered matrix at z, if known (from the polish).
        share: also compute the pseudo-time share of each mode (a second
            eigen-solve, for the left eigenvectors); NaN otherwise.

    Raises:
        StabilityError: ARPACK did not converge.
    """
    m = z.size
    n = (m + 1) // 2
    if not (isinstance(modes, (int, np.integer)) and 1 <= modes <= m - 3):
        msg = f"modes={modes!r} must be an integer in [1, {m - 3}] at n={n}"
        raise ValueError(msg)
    J = jacobian_sparse(z, coef)
    if lu is None:
        lu = _bordered(J, n)
    pad = np.zeros(1)

    def solve(b):
        return lu.solve(np.concatenate([np.asarray(b).ravel(), pad]))[:m]

    OP = LinearOperator((m, m), matvec=solve, dtype=float)
    try:
        w, V = eigs(J, k=modes, sigma=0.0, OPinv=OP, which="LM")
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
    shares = (
        _pseudo_time_share(J, lu, w, V, solve) if share else np.full(w.size, np.nan)
    )
    return Spectrum(w, V, mass_check, shares)


def _pseudo_time_share(J, lu, w, V, solve) -> np.ndarray:
    """d ln(lambda) / d ln(mobility) of each mode, from the left eigenvectors.

    The mobility multiplies the phi rows of J and leaves the steady state
    alone, so ``mob dlambda/dmob = u^T P v / u^T v`` with ``u`` the left
    eigenvector and ``P`` the projection on the phi unknowns (the
    eigenvalue's first-order perturbation). The left eigenvectors come from
    shift-invert on J^T with the transposed bordered LU; they are defined up
    to a multiple of the mass vector e, which changes neither product
    (``e^T v = 0``). NaN where a left eigenvalue could not be matched.
    """
    m = J.shape[0]
    pad = np.zeros(1)

    def solve_t(b):
        return lu.solve(np.concatenate([np.asarray(b).ravel(), pad]), trans="T")[:m]

    OP = LinearOperator((m, m), matvec=solve_t, dtype=float)
    try:
        wl, U = eigs(J.T.tocsc(), k=w.size, sigma=0.0, OPinv=OP, which="LM")
    except (ArpackNoConvergence, ArpackError):
        return np.full(w.size, np.nan)
    share = np.full(w.size, np.nan)
    for i, lam in enumerate(w):
        j = int(np.argmin(np.abs(wl - lam)))
        if abs(wl[j] - lam) > 1e-6 * abs(lam):
            continue
        u, v = U[:, j], V[:, i]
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
            steady state (the method is always ptc, without a trajectory).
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
        ``leading_growth_rate_2n`` and ``growth_rate_change_2n`` (relative).

    Raises:
        StabilityError: the steady state's Newton polish or the eigen-solver
            failed.
        RelaxationError: the ptc relaxation to the steady state failed.
        ValueError, TypeError: bad arguments.
    """
    initial = renamed_keyword("stability", "z0", z0, "initial", initial)
    start = time.perf_counter()
    p = Params() if params is None else params
    if not isinstance(p, Params):
        msg = f"params must be a granpde.Params, got {type(p).__name__}"
        raise TypeError(msg)
    s = _ptc_settings(settings)
    if n is not None:
        s = s.replace(n=n)
    if not (isinstance(modes, (int, np.integer)) and 1 <= modes <= 2 * s.n - 4):
        msg = f"modes={modes!r} must be an integer in [1, {2 * s.n - 4}] at n={s.n}"
        raise ValueError(msg)
    coef = disc.coefficients(p, s.mobility)
    z, residual = steady_point(p, s, initial=initial)
    t_steady = time.perf_counter() - start
    spec = spectrum(z, coef, modes)
    ds = make_stability_dataset(p, s, z, spec, residual)
    ds.attrs["steady_wall_time"] = t_steady
    if check_convergence:
        s2 = s.replace(n=2 * s.n)
        z2, _ = steady_point(p, s2, initial=z)
        lead2 = spectrum(z2, coef, 1, share=False).leading
        lead = spec.leading
        ds.attrs["leading_growth_rate_2n"] = lead2.real
        ds.attrs["growth_rate_change_2n"] = abs(lead2 - lead) / abs(lead)
    ds.attrs["wall_time"] = time.perf_counter() - start
    return ds


def make_stability_dataset(
    p: Params, s: RelaxSettings, z: np.ndarray, spec: Spectrum, residual: float
) -> xr.Dataset:
    """The Dataset of :func:`stability` from a steady state and its spectrum."""
    n = (z.size + 1) // 2
    k = spec.vectors.shape[1]
    lead = spec.leading
    coords = {
        "mode": ("mode", np.arange(k), {"long_name": "mode number, slowest first"}),
        "y": ("y", cell_centres(n), var_attrs("y")),
        "y_face": ("y_face", faces(n), var_attrs("y_face")),
    }
    data = {
        **_spectrum_variables(spec),
        **_mode_variables(spec.vectors, n),
        "U": ("y_face", np.concatenate([[0.0], z[1::2], [0.0]]), var_attrs("U")),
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
    return xr.Dataset(data, coords=coords, attrs=attrs)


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
