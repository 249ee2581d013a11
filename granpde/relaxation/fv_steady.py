"""The finite-volume steady state: one Newton's method and one factorisation.

The steady state of the relaxation's staggered finite-volume system
(:mod:`granpde.relaxation.discretization`, ``n`` cells, interleaved unknowns ``z`` of
length ``m = 2n - 1``) solves ``f(z) = 0`` with the mean volume fraction
``mean(phi) = N``. The phi rows of ``f`` are a flux divergence, so they sum to
0 for every z (``e^T J = 0`` with ``e`` 1 at every phi unknown and
``J = df/dz``): J is singular, and the mean is what fixes the state. The
steady system :func:`residual` is therefore ``f`` with its last phi row
replaced by ``(mean(phi) - N) (n/2)^2`` (scaled to the size of its
neighbours), and its Jacobian ``B`` is J with that row replaced by
``(n/4) e^T``. Finite-volume sensitivities (:mod:`granpde.sensitivity`
with ``method="finite-volume"``), the stability
spectrum (:mod:`granpde.stability`) and finite-volume branches
(:mod:`granpde.branch`) all solve it with :func:`newton` and factor B with
:class:`SteadyJacobian`.

**The factorisation.** B is banded (three sub- and super-diagonals) but
for its dense last row, the bordering of the mean constraint.
:class:`granpde.relaxation.banded.BorderedBandLU` eliminates the banded rows with
partial pivoting among them and carries the dense row along (its entries,
``n/4``, are far below the operator's, about ``n^2``): the LU of the whole
of B, backward stable like a dense one, in O(m). It is factored once per
state and reused for every solve: Newton's step, all parameter derivatives
of a sensitivity, each ARPACK iteration. (A Woodbury correction of a
regularised banded part, and partial sums of phi as unknowns, were measured
less accurate: ``docs/numerics.md``.)

**The mass-conserving inverse.** Shift-invert on the relaxation's Jacobian
needs ``b -> x`` with ``J x + c e mu = b``, ``e . x = 0``: J's inverse on the
mass-conserving subspace (the mass mode, eigenvalue 0, maps to 0). With B:
``x = B^-1 b'`` where ``b' = b - e (e . b) / n`` with its last entry set to 0
(rows other than the last are J's, the last is the constraint ``e . x = 0``,
and the sum rule gives the last phi row). Its transpose is ``x = y' - e (e .
y') / n`` with ``y = B^-T b`` and ``y'`` = y with its last entry set to 0
(:meth:`SteadyJacobian.conserving`, ``transposed=True``).

**The stop rule** of :func:`newton`: the step's max-norm below 1e-15 of the
state's, or below 1e-11 of it and no longer halving (round-off reached).
Warm starts (:func:`steady_state` with ``initial``) take damped steps and
reuse the factorisation at the end (``damped``, ``reuse``); the state they
reach is the same to round-off.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from ..core.errors import FiniteVolumeSteadyError, IgnoredOptionWarning
from ..core.params import Params, caller_stacklevel
from ..settings.relax import RelaxSettings
from . import discretization as disc
from .banded import (
    KL,
    KU,
    BorderedBandLU,
    band_lu,
    band_matvec,
    band_solve,
    bordered_solve,
    bordered_solve_transposed,
)
from .grid import cell_centres, cubic_spline, prolong  # noqa: F401  (their old home)
from .run import final_state

__all__ = [
    "CHORD_CONTRACTION",
    "INVERSE_ITERATION_FLOOR",
    "INVERSE_ITERATION_TOL",
    "InverseIteration",
    "MIN_DAMPING",
    "NewtonResult",
    "SteadyJacobian",
    "bordered_jacobian",
    "eigenpair_near",
    "left_eigenvector",
    "transposed_band",
    "jacobian_band",
    "jacobian_sparse",
    "newton",
    "rate",
    "residual",
    "ptc_settings",
    "steady_state",
]

_BAND_WIDTH = 2 * KL + KU + 1
#: the shortest damped Newton step, as a fraction of the full one
MIN_DAMPING = 1.0 / 64
#: with reuse: a step must shrink by this factor or better to keep the
#: factorisation for the next
CHORD_CONTRACTION = 0.1


def rate(z: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """The relaxation's rate ``f(z)``."""
    f = np.empty(z.size)
    disc.evaluate(z, coef, f, np.empty((2, (z.size - 1) // 2)))
    return f


def residual(z: np.ndarray, coef: np.ndarray, N: float) -> np.ndarray:
    """The steady system: ``f(z)`` with the last phi row replaced by the mean."""
    n = (z.size + 1) // 2
    F = rate(z, coef)
    F[-1] = (np.mean(z[0::2]) - N) * (n / 2.0) ** 2
    return F


def jacobian_band(z: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """J = df/dz in the row storage of :mod:`granpde.relaxation.banded`."""
    n = (z.size + 1) // 2
    band = np.zeros((z.size, _BAND_WIDTH))
    disc.jacobian_analytic(z, coef, band, np.empty((4, n)))
    return band


def _band_coo(band: np.ndarray):
    rows, offs = np.nonzero(band[:, : KL + KU + 1])
    return rows, rows + offs - KL, band[rows, offs]


def jacobian_sparse(z: np.ndarray, coef: np.ndarray) -> sp.csc_matrix:
    """J = df/dz as a CSC matrix (for dense checks and sparse callers)."""
    rows, cols, vals = _band_coo(jacobian_band(z, coef))
    return sp.csc_matrix((vals, (rows, cols)), shape=(z.size, z.size))


def bordered_jacobian(z: np.ndarray, coef: np.ndarray) -> sp.csc_matrix:
    """B, the exact Jacobian of :func:`residual`, as a CSC matrix."""
    m = z.size
    n = (m + 1) // 2
    rows, cols, vals = _band_coo(jacobian_band(z, coef))
    keep = rows != m - 1
    phi = np.arange(0, m, 2)
    rows = np.concatenate([rows[keep], np.full(phi.size, m - 1)])
    cols = np.concatenate([cols[keep], phi])
    vals = np.concatenate([vals[keep], np.full(phi.size, n / 4.0)])
    return sp.csc_matrix((vals, (rows, cols)), shape=(m, m))


class SteadyJacobian:
    """J at a state z and B, the Jacobian of the steady system, factored.

    B (the Jacobian of :func:`residual`) is J's band with its last row
    replaced by the dense mean row ``(n/4) e^T``;
    :class:`granpde.relaxation.banded.BorderedBandLU` factors it on first use (the
    banded elimination with the dense row carried along, O(m): the LU of the
    whole of B), and every later solve, plain, transposed or
    mass-conserving (:meth:`conserving`), reuses that factorisation.

    Attributes:
        band: J = df/dz in the row storage of :mod:`granpde.relaxation.banded`.
        m, n: unknowns and cells.

    Raises:
        FiniteVolumeSteadyError: B is singular or not finite (when it is
            factored).
    """

    def __init__(self, band: np.ndarray):
        self.band = band
        self.m = band.shape[0]
        self.n = (self.m + 1) // 2
        self._B = None

    @classmethod
    def at(cls, z: np.ndarray, coef: np.ndarray) -> SteadyJacobian:
        """J at the state z."""
        return cls(jacobian_band(z, coef))

    def _factor(self, band, col, last) -> BorderedBandLU:
        try:
            return BorderedBandLU(band, col, last)
        except np.linalg.LinAlgError as err:
            msg = f"the Jacobian of the steady system is singular at n={self.n}"
            raise FiniteVolumeSteadyError(msg, n=self.n, reason=str(err)) from err

    @property
    def bordered(self) -> BorderedBandLU:
        """The factored B."""
        if self._B is None:
            m, c = self.m, self.n / 4.0  # (1/n) (n/2)^2: the mean row's scale
            band = self.band.copy()
            col = np.zeros(m)
            for i in range(max(0, m - 1 - KU), m - 1):  # J's entries in column m-1
                col[i] = band[i, m - 1 - i + KL]
                band[i, m - 1 - i + KL] = 0.0
            last = np.zeros(m)
            last[0::2] = c
            self._B = self._factor(band, col, last)
        return self._B

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``B^-1 b``, b of shape (m,) or (m, r)."""
        return self.bordered.solve(b)

    def solve_transposed(self, b: np.ndarray) -> np.ndarray:
        """``B^-T b``, b of shape (m,) or (m, r)."""
        return self.bordered.solve(b, transposed=True)

    def conserving(self, b: np.ndarray, transposed: bool = False) -> np.ndarray:
        """J^-1 (or J^-T) on the mass-conserving subspace: x with ``J x + c e mu
        = b`` and ``e . x = 0``, by B (see the module's docstring)."""
        lu = self.bordered
        factors = (lu.lu, lu.col, lu.last, lu.piv, lu.mult)
        y = np.array(b, dtype=float).ravel()
        if transposed:
            bordered_solve_transposed(*factors, y)
            y[-1] = 0.0
            y[0::2] -= y[0::2].sum() / self.n
            return y
        # one compiled call: this runs once per ARPACK iteration (45 -> 30 us
        # at n = 256 against numpy's projection and the solve's wrapper)
        _projected_solve(*factors, y)
        return y

    def matvec(self, x: np.ndarray) -> np.ndarray:
        """``J x`` (the relaxation's Jacobian)."""
        return band_matvec(self.band, x)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _projected_solve(a, col, last, piv, mult, b):
    """b := B^-1 b' with b' = b minus its phi mean at the phi rows, last entry 0."""
    m = b.size
    n = (m + 1) // 2
    s = 0.0
    for i in range(0, m, 2):
        s += b[i]
    s /= n
    for i in range(0, m, 2):
        b[i] -= s
    b[m - 1] = 0.0
    bordered_solve(a, col, last, piv, mult, b)


def transposed_band(band: np.ndarray) -> np.ndarray:
    """J^T in the row storage of J's band (the bandwidths are equal)."""
    m = band.shape[0]
    out = np.zeros_like(band)
    for d in range(-KL, KU + 1):  # J^T[r, r + d] = J[r + d, r]
        lo, hi = max(0, -d), min(m, m - d)
        out[lo:hi, KL + d] = band[lo + d : hi + d, KL - d]
    return out


def left_eigenvector(band_t: np.ndarray, lam: complex, steps: int = 2):
    """u with ``u^T J = lam u^T``, by inverse iteration on ``(J - lam I)^T``
    (``band_t``: :func:`transposed_band` of J) from a vector of ones; None
    if the shifted matrix is exactly singular or u is not finite. Real
    arithmetic for a real lam (a complex LU costs 2.5 times a real one)."""
    lam = complex(lam)
    dtype = float if lam.imag == 0.0 else complex
    a = band_t.astype(dtype)
    a[:, KL] -= lam.real if dtype is float else lam
    piv = np.empty(a.shape[0], dtype=np.int64)
    if not band_lu(a, piv):
        return None
    u = np.ones(a.shape[0], dtype=dtype)
    for _ in range(steps):
        band_solve(a, piv, u)
        size = np.max(np.abs(u))
        if not (size > 0 and np.isfinite(size)):
            return None
        u /= size
    return u


#: :func:`eigenpair_near` stops once ``||x - mu v|| <= tol |mu|``
INVERSE_ITERATION_TOL = 1e-10
#: ... or once that residual is below this and no longer halves (round-off)
INVERSE_ITERATION_FLOOR = 1e-8


@dataclass
class InverseIteration:
    """The eigenpair found by :func:`eigenpair_near`.

    Attributes:
        value: the eigenvalue ``shift + 1 / mu``.
        vector: the eigenvector, 2-norm 1 (real for a real shift and start).
        steps: solves taken.
        residual: ``||x - mu v|| / |mu|`` at the last step (v the iterate, x
            its image under ``(J - shift I)^-1``, ``mu = v^H x``).
        converged: whether the stop test of :func:`eigenpair_near` was met.
    """

    value: complex
    vector: np.ndarray
    steps: int
    residual: float
    converged: bool


def eigenpair_near(
    band: np.ndarray,
    shift: complex,
    start: np.ndarray,
    *,
    tol: float = INVERSE_ITERATION_TOL,
    max_iter: int = 20,
) -> InverseIteration:
    """The eigenpair of J nearest ``shift``, by inverse iteration from ``start``.

    One banded LU of ``J - shift I`` (real for a real shift and start,
    complex otherwise; :func:`granpde.relaxation.banded.band_lu`), then ``x = (J - shift
    I)^-1 v``, ``mu = v^H x``, ``v := x / ||x||`` until the iterate is an
    eigenvector of the shift-inverted operator to ``tol``:
    ``||x - mu v|| <= tol |mu|`` (the test ARPACK applies to its Ritz
    vectors), or to its round-off floor: below
    :data:`INVERSE_ITERATION_FLOOR` and no longer halving from one step to
    the next (the floor grows with the grid: 1e-13 to 3e-11 at 1023
    unknowns, up to 6e-10 at 8191 on Fig. 5). The eigenvalue is ``shift +
    1 / mu``; the test bounds its error by about the eigenvalue's condition
    number times ``tol |lambda - shift|``, far below ``tol |lambda|`` for a
    shift close to lambda (beside the round-off of the solves and of J
    itself). Each step shrinks the
    other eigenvectors' share by ``|lambda - shift| / |lambda' - shift|``
    (lambda' the next nearest). The mass mode (eigenvalue 0) is one of them:
    no constraint is needed for a shift away from 0.

    Args:
        band: J in the row storage of :mod:`granpde.relaxation.banded`
            (:func:`jacobian_band`).
        shift: the shift, e.g. the eigenvalue on a coarser grid.
        start: the start vector (length m), e.g. that grid's eigenvector
            interpolated (:func:`granpde.relaxation.grid.prolong`).
        tol: the stop test's tolerance.
        max_iter: most solves.

    Returns:
        the last iterate, with ``converged`` False if the test was not met
        in ``max_iter`` solves (also where ``J - shift I`` is exactly
        singular or an iterate not finite: then ``steps`` says where).
    """
    complex_shift = complex(shift).imag != 0.0
    dtype = complex if complex_shift or np.iscomplexobj(start) else float
    a = band.astype(dtype)
    a[:, KL] -= shift if complex_shift else complex(shift).real
    piv = np.empty(a.shape[0], dtype=np.int64)
    v = np.array(start, dtype=dtype)
    v /= np.linalg.norm(v)
    value, residual = complex(shift), math.inf
    if not band_lu(a, piv):
        return InverseIteration(value, v, 0, residual, False)
    for step in range(1, max_iter + 1):
        x = v.copy()
        band_solve(a, piv, x)
        mu = np.vdot(v, x)
        size = float(np.linalg.norm(x))
        if not (abs(mu) > 0 and np.isfinite(size)):
            return InverseIteration(value, v, step, residual, False)
        last, residual = residual, float(np.linalg.norm(x - mu * v)) / abs(mu)
        value = complex(shift) + 1.0 / complex(mu)
        v = x / size
        floor = residual <= INVERSE_ITERATION_FLOOR and residual > 0.5 * last
        if residual <= tol or floor:
            return InverseIteration(value, v, step, residual, True)
    return InverseIteration(value, v, max_iter, residual, False)


@dataclass
class NewtonResult:
    """The steady state found by :func:`newton`.

    Attributes:
        z: the interleaved steady state.
        residual: max-norm of :func:`residual` at z.
        rate_residual: max-norm of the rate ``f(z)`` there.
        iterations: Newton steps taken.
    """

    z: np.ndarray
    residual: float
    rate_residual: float
    iterations: int


def newton(
    z: np.ndarray,
    coef: np.ndarray,
    N: float,
    max_iter: int = 20,
    *,
    damped: bool = False,
    reuse: bool = False,
) -> NewtonResult:
    """Newton's method on the steady system from z until round-off.

    Args:
        z: the start, interleaved (not modified).
        coef: :func:`granpde.relaxation.discretization.coefficients` of the parameters.
        N: the mean volume fraction.
        max_iter: most Newton steps.
        damped: halve a step (down to :data:`MIN_DAMPING`) until it lowers
            the residual's max-norm and keeps phi > 0; for a start that is
            not yet near the state (a coarser grid's state interpolated across
            a compaction front). Full steps, as without damping, once they
            lower the residual; the stop rule applies to full steps only.
        reuse: once the steps are below 1e-6 of the state, keep the
            factorisation while each step contracts by
            :data:`CHORD_CONTRACTION` or better (a chord iteration at the
            end: from a coarser grid's state on 512 cells the same 4-8 steps
            with one or two factorisations fewer, 10-20 % less time; the
            state the same within 1.1e-16).

    Raises:
        FiniteVolumeSteadyError: no convergence in ``max_iter`` steps, a
            non-finite iterate or phi <= 0 (no damped step that avoids it), or
            a singular Jacobian.
    """
    z = np.array(z, dtype=float)
    n = (z.size + 1) // 2
    scale = float(np.max(np.abs(z)))
    last = math.inf
    reason = f"no convergence in {max_iter} steps"
    F = residual(z, coef, N)
    jac = None
    for it in range(1, max_iter + 1):
        if jac is None:
            jac = SteadyJacobian.at(z, coef)
        dz = jac.solve(-F)
        full = True
        if damped:
            dz, F, full = _damped(z, dz, F, coef, N, scale)
            if dz is None:
                reason = f"no damped step lowers the residual at step {it}"
                break
        z += dz
        step = float(np.max(np.abs(dz)))
        if not np.all(np.isfinite(z)):
            reason = f"a non-finite iterate at step {it}"
            break
        if np.any(z[0::2] <= 0):
            y = cell_centres(n)[int(np.argmin(z[0::2]))]
            reason = f"phi <= 0 at y={y:.4g} at step {it}"
            break
        converged = step <= 1e-15 * scale or (
            step < 1e-11 * scale and step >= 0.5 * last
        )
        if full and converged:
            f = rate(z, coef)
            F = f.copy()
            F[-1] = (np.mean(z[0::2]) - N) * (n / 2.0) ** 2
            res, res_f = float(np.max(np.abs(F))), float(np.max(np.abs(f)))
            return NewtonResult(z, res, res_f, it)
        chord = reuse and full and step <= 1e-6 * scale
        if not (chord and step <= CHORD_CONTRACTION * last):
            jac = None  # factor again at the new iterate
        last = step if full else math.inf
        if not damped:
            F = residual(z, coef, N)
    msg = (
        f"Newton's method on the finite-volume steady system did not converge "
        f"at n={n}: {reason} (last step {last:.3g})"
    )
    raise FiniteVolumeSteadyError(msg, n=n, reason=reason, last_step=last)


def _damped(z, dz, F, coef, N, scale):
    """The longest of dz, dz/2, ... (down to :data:`MIN_DAMPING` dz) that keeps
    phi > 0 and lowers max |F|: (step, F there, whether it is the full step),
    or (None, F, False). A full step below 1e-6 of the state is taken as it
    is: Newton's quadratic phase, where the residual is near its round-off
    floor and need not fall."""
    norm = float(np.max(np.abs(F)))
    small = float(np.max(np.abs(dz))) <= 1e-6 * scale
    lam = 1.0
    while lam >= MIN_DAMPING:
        trial = z + lam * dz
        if np.all(trial[0::2] > 0) and np.all(np.isfinite(trial)):
            F_new = residual(trial, coef, N)
            if small or float(np.max(np.abs(F_new))) < norm:
                return lam * dz, F_new, lam == 1.0
        lam *= 0.5
    return None, F, False


def warn_not_ptc(settings: RelaxSettings | None, owner: str, what: str) -> None:
    """Warn :class:`~granpde.core.errors.IgnoredOptionWarning` where a caller's
    ``settings.method`` is not ptc: the steady state of ``what`` is found by
    ptc and Newton's method whatever the method (:func:`ptc_settings`)."""
    method = getattr(settings, "method", None)
    if method not in (None, "ptc"):
        msg = (
            f"{owner}: settings.method={method!r} does not apply to {what} and "
            "is ignored: its steady state is found by ptc and Newton's method "
            "(method='ptc')"
        )
        warnings.warn(msg, IgnoredOptionWarning, stacklevel=caller_stacklevel())


def ptc_settings(
    settings: RelaxSettings | None, owner: str = "steady_state", **changes
) -> RelaxSettings:
    """``settings`` (default :class:`RelaxSettings`) switched to ``method="ptc"``
    without a trajectory, the fastest relaxation to the steady state, and
    with ``changes`` (fields, e.g. ``n``), validated once (each validation of
    the settings costs about 0.2 ms: as much as a Newton step), by
    :meth:`~granpde.settings.fields.SettingsBase.resolve`; errors name
    ``owner``.

    Raises:
        TypeError: settings is not a RelaxSettings.
        SettingsError: a bad value in ``changes``.
    """
    ptc = {"method": "ptc", "keep_trajectory": False}
    if settings is None:
        return RelaxSettings.resolve(None, owner, **ptc, **changes)
    RelaxSettings.resolve(settings, owner)  # the one check of its kind
    if not changes and settings.method == "ptc" and not settings.keep_trajectory:
        return settings
    with warnings.catch_warnings():
        # ros2-only options of a caller's settings do not matter here
        warnings.simplefilter("ignore", IgnoredOptionWarning)
        return RelaxSettings.resolve(settings, owner, **ptc, **changes)


def steady_state(
    params: Params,
    settings: RelaxSettings | None = None,
    initial: np.ndarray | None = None,
    *,
    n: int | None = None,
) -> NewtonResult:
    """The discrete steady state on ``settings.n`` cells, to round-off.

    Newton's method from ``initial`` (interleaved unknowns on any number of
    cells: :func:`granpde.relaxation.grid.prolong`) if given and if that
    converges; otherwise (or then) a ptc relaxation with ``settings``
    (:func:`ptc_settings`) and Newton's method from its end
    (:func:`granpde.relaxation.run.final_state`: the relaxation's last state
    without its Dataset).

    Args:
        params: the model parameters.
        settings: the relaxation settings (default :class:`RelaxSettings`).
        initial: a warm start, interleaved, on any grid.
        n: the number of cells instead of ``settings.n`` (the settings are
            changed, and validated, only if the relaxation runs).

    Raises:
        FiniteVolumeSteadyError: Newton's method failed from the relaxation.
        RelaxationError: the ptc relaxation failed.
        TypeError: settings is not a RelaxSettings.
    """
    s = ptc_settings(settings)
    if n is None:
        n = s.n
    elif not (isinstance(n, (int, np.integer)) and n >= 4):
        s = ptc_settings(s, n=n)  # the settings' own error for a bad n
    coef = disc.coefficients(params, s.mobility)
    if initial is not None:
        start = prolong(np.asarray(initial, dtype=float), n, params.N)
        try:
            return newton(start, coef, params.N, damped=True, reuse=True)
        except FiniteVolumeSteadyError:
            pass
    if n != s.n:
        s = ptc_settings(s, n=n)
    return newton(final_state(params, s), coef, params.N)
