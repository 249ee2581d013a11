"""Branches of steady states: the steady flow as one parameter moves.

:func:`branch` follows the steady state of :class:`~granpde.core.params.Params`
as the parameter ``name`` moves from its value in ``params`` to ``stop``, by
pseudo-arclength continuation (:func:`granpde.analysis.continuation.trace`), so it
goes round folds (turning points, where the steady state stops existing on
one side) and goes on along the other side. At every point it records the
profiles, the measures that sweeps record (peak U, its position, phi at the
plates) and the leading growth rate of the relaxation there
(:func:`granpde.analysis.stability.spectrum`), so the stable and unstable parts of a
branch can be told apart.

The steady problem is an adapter with the interface of the collocation
steady solver (``granpde.steady.collocation``: ``residual(z, params)``,
``jacobian(z, params)``, ``profiles(z, y)``, ``error_estimate(z, params)``):

* :class:`CollocationSteady`, the steady solver's accurate discretisation,
  when ``granpde.steady.collocation`` is there. Where the branch is a graph over the
  parameter, its points come from the *fast part* (:func:`_fast_points`: a
  quadratic predictor, then the collocation's own reduced Newton at the
  predicted parameter value, :meth:`CollocationSteady.solve_near`); near a
  fold :func:`trace` takes over on a mesh fixed along a segment. Where the
  error estimate exceeds ``remesh_tol`` the branch is re-solved on a new
  mesh at that point and continued from there;
* :class:`FiniteVolumeSteady`, the relaxation's staggered finite-volume
  steady system on ``n`` cells (``f(z) = 0`` with ``mean(phi) = N``, second
  order in 1/n), otherwise or on request (``method="finite-volume"``).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings

import numpy as np
import xarray as xr
from scipy.optimize import minimize_scalar

from ..core.checks import (
    AVAILABLE_FRACTION,
    BRANCH_TIME,
    SettingsError,
    available_bytes,
    check_branch,
    real,
)
from ..core.errors import NumericalError
from ..core.params import (
    ParameterWarning,
    Params,
    PhysicalRangeWarning,
    caller_stacklevel,
)
from ..io.netcdf import dimensionless, param_attrs, var_attrs
from ..io.rows import row_attrs
from ..relaxation import discretization as disc
from ..relaxation import fv_steady as fv
from ..relaxation.grid import cell_centres, faces, interleave
from ..settings.specs import IgnoredOptionWarning, RelaxSettings, SteadySettings
from ..steady import collocation
from .continuation import (
    MAX_TURN,
    STATUS,
    ContinuationResult,
    check_max_points,
    check_step,
    ends_early,
    trace,
)
from .stability import spectrum

__all__ = [
    "branch",
    "BranchError",
    "FiniteVolumeSteady",
    "CollocationSteady",
    "make_steady_problem",
    "METHODS",
]

#: the default time budget of a branch in seconds (limits.BRANCH_TIME)
MAX_TIME = BRANCH_TIME
#: the share of ``max_time`` the tracing may take; the growth rates of its
#: points (about 10 ms each at n = 128) have the rest
TRACE_SHARE = 0.8


#: the steady discretisations :func:`branch` can follow
METHODS = ("auto", "collocation", "finite-volume")
#: the methods of a steady problem object (the adapter interface)
_INTERFACE = (
    "start",
    "residual",
    "jacobian",
    "profiles",
    "error_estimate",
    "needs_remesh",
)


class BranchError(NumericalError):
    """The continuation failed; ``partial`` holds the branch up to the last
    good point (a Dataset, ``status = "failed"``), or None if no point
    converged."""

    def __init__(self, msg: str, partial: xr.Dataset | None = None):
        super().__init__(msg)
        self.partial = partial


#: below this smallest/largest pivot of B's banded LU a finite-volume branch
#: hands B to the continuation as a sparse matrix (near a fold, where the
#: block elimination of a factored B loses accuracy); the base case at alpha
#: 20, 50 and 80 has ratios of 4e-4 to 1e-2 (n = 64-256), a fold drives one to 0
_FOLD_PIVOT_RATIO = 1e-9


class FiniteVolumeSteady:
    """The relaxation's steady system on ``n`` cells as a continuation problem.

    Unknowns: the interleaved ``z = [phi_0, U_1, ..., phi_{n-1}]`` of
    :mod:`granpde.relaxation.discretization`; residual: the rate ``f(z)`` with
    its last phi row replaced by the mean constraint
    (:func:`granpde.relaxation.fv_steady.residual`),
    Jacobian exact, factored as banded + border (:meth:`jacobian`).
    """

    name = "finite-volume"

    def __init__(self, n: int = 256):
        self.n = _grid_cells("n", n).n

    def start(self, params: Params, z0: np.ndarray | None = None) -> np.ndarray:
        """The steady state at ``params`` (ptc and Newton, or Newton from z0)."""
        return fv.steady_state(params, RelaxSettings(n=self.n), z0).z

    def residual(self, z: np.ndarray, params: Params) -> np.ndarray:
        return fv.residual(z, disc.coefficients(params), params.N)

    def jacobian(self, z: np.ndarray, params: Params):
        """B factored (banded + its mean row: an object with ``solve``, which
        :func:`~granpde.analysis.continuation.trace` borders by block elimination),
        or as a sparse matrix where it is near singular (a fold: the sparse
        LU of the whole bordered matrix there). The banded LU is 10-30 times
        cheaper than the sparse one (``benchmarks/banded.py``)."""
        coef = disc.coefficients(params)
        jac = fv.SteadyJacobian.at(z, coef)
        try:
            if jac.bordered.pivot_ratio > _FOLD_PIVOT_RATIO:
                return jac
        except fv.FiniteVolumeSteadyError:
            pass
        return fv.bordered_jacobian(z, coef)

    def profiles(self, z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """U (from the faces) and phi (from the cells, extrapolated linearly
        over the half cells at the plates) at the points y, linearly."""
        n = (z.size + 1) // 2
        U = np.interp(y, faces(n), np.concatenate([[0.0], z[1::2], [0.0]]))
        yc, phi = cell_centres(n), z[0::2]
        out = np.interp(y, yc, phi)
        lo, hi = y < yc[0], y > yc[-1]
        out[lo] = phi[0] + (y[lo] - yc[0]) * (phi[1] - phi[0]) / (yc[1] - yc[0])
        out[hi] = phi[-1] + (y[hi] - yc[-1]) * (phi[-1] - phi[-2]) / (yc[-1] - yc[-2])
        return U, out

    def error_estimate(self, z: np.ndarray, params: Params) -> float:
        return math.nan  # not available: second order in 1/n

    def needs_remesh(self, z: np.ndarray, params: Params) -> bool:
        return False


#: Newton's tolerance on a branch's fixed mesh: the collocation Newton's own
#: threshold of its quadratic phase (full steps below it). Its last correction
#: is applied, and the corrections contract as e_{k+1} = C e_k^2 with C about
#: 0.05 here (3.3e-3, 5.7e-7, 1.7e-14 at alpha = 30), so the error left is
#: about C tol^2 = 5e-14; the degree + 4 solve of the error estimate starts
#: from the result and so sees any rest. Measured on the base case's branch
#: in alpha from 20 to 80: the points agree with those at the solver's 1e-11
#: to 2.2e-13 (U / max U) and 8e-15 (phi), one iteration less than at 1e-9.
NEAR_NEWTON_TOL = 1e-6
#: a branch's new meshes are fitted to this fraction of ``remesh_tol``
REMESH_TOL_FRACTION = 1 / 3


class CollocationSteady:
    """The collocation steady solver's discretisation (``granpde.steady.collocation``).

    A segment of a branch keeps one mesh (the one of :meth:`start`'s adaptive
    solve at its parameter value). The error estimate of a point is the
    difference to a solve of degree + 4 on the same mesh; where it exceeds
    ``remesh_tol`` the branch is re-solved there on a new mesh.

    Args:
        settings: the collocation settings of the start solves (``tol``,
            ``max_nodes``, ``continuation``; default ``SteadySettings()``).
        remesh_tol: largest error estimate on a segment's mesh (default 30
            times ``settings.tol``: 3e-9 at the default tol).
    """

    name = "collocation"

    def __init__(
        self, settings: SteadySettings | None = None, remesh_tol: float | None = None
    ):
        self._col = collocation
        s = SteadySettings() if settings is None else settings
        if getattr(s, "method", "collocation") != "collocation":
            s = s.replace(method="collocation")
        self.settings = s
        self.remesh_tol = 30 * s.tol if remesh_tol is None else float(remesh_tol)
        self.problem = None
        # the meshes are fitted to the larger of tol and remesh_tol / 3
        self.mesh_tol = max(s.tol, REMESH_TOL_FRACTION * self.remesh_tol)
        self.estimate = math.nan  # of the last start or solve_near
        self.remeshed = False  # whether the last solve_near re-meshed
        self._estimates: dict = {}
        self._fine_of = None  # (problem, its error estimate's problem)

    def start(self, params: Params, z0: np.ndarray | None = None) -> np.ndarray:
        s = self.settings
        initial = None if z0 is None or self.problem is None else (self.problem, z0)
        try:
            sol = self._col.solve_z(
                params, s.replace(tol=self.mesh_tol), initial=initial
            )
        except self._col.CollocationError as err:
            raise NumericalError(str(err)) from err
        self.problem = sol.problem
        self.estimate = sol.error_estimate
        return sol.z

    def solve_near(self, params: Params, z_guess: np.ndarray) -> np.ndarray:
        """The steady state at ``params`` from ``z_guess`` (on the current mesh).

        First the collocation's reduced Newton on the current mesh (a compiled
        block march) and the error estimate there; where that fails or the
        estimate exceeds ``remesh_tol``, the adaptive solve from there (the
        solver's own re-meshing, to :attr:`mesh_tol`), without homotopy. Where
        Newton fails from ``z_guess`` the adaptive solve starts cold, which
        may land on another branch: the caller checks the distance to its
        predictor. :attr:`estimate` is the error estimate of the result.

        Raises:
            NumericalError: no solution.
        """
        s = self.settings
        z = None
        col, P = self._col, self.problem
        try:
            z = col.newton(P, z_guess, params, tol=NEAR_NEWTON_TOL)
            # the error estimate of solve_z (the largest of its element
            # differences against degree + 4 on the same edges: the same
            # points as Problem.error_estimate's), the same Newton tolerance
            fine = self._fine(P)
            zf = col.newton(fine, P.transfer(z, fine), params, tol=NEAR_NEWTON_TOL)
            est = float(np.max(col.element_differences(P, z, fine, zf)))
        except (col.CollocationError, ArithmeticError):
            # ArithmeticError: the compiled Newton divided by zero (far out on
            # a branch: G = 1e6); the adaptive solve below is the fallback
            est = math.inf
        self.remeshed = not est <= self.remesh_tol
        if not self.remeshed:
            self.estimate = est
            return z
        try:
            sol = self._col.solve_z(
                params,
                s.replace(tol=self.mesh_tol, continuation=False),
                initial=(self.problem, z_guess if z is None else z),
            )
        except self._col.CollocationError as err:
            raise NumericalError(str(err)) from err
        self.problem = sol.problem
        self.estimate = sol.error_estimate
        return sol.z

    def _fine(self, P):
        """The problem of degree + 4 on the edges of ``P`` (the error
        estimate's), kept per mesh: a problem depends on its mesh alone (every
        solve is given its parameters), and a mesh serves several points."""
        if self._fine_of is None or self._fine_of[0] is not P:
            mesh = self._col.Mesh(P.mesh.edges, P.mesh.degree + 4)
            self._fine_of = (P, self._col.make_problem(P.params, mesh))
        return self._fine_of[1]

    def residual(self, z: np.ndarray, params: Params) -> np.ndarray:
        return self.problem.residual(z, params)

    def jacobian(self, z: np.ndarray, params: Params):
        """The Jacobian of the collocation residual, assembled cheaply
        (:meth:`granpde.steady.collocation.Problem.fast_jacobian`)."""
        return self.problem.fast_jacobian(z, params)

    def profiles(self, z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.problem.profiles(z, y)

    def peak(self, z: np.ndarray, y: np.ndarray, U: np.ndarray) -> tuple[float, float]:
        """Peak U and its position: the largest of U at the points y and at
        the roots of w = U' between nodes where w falls through 0 (the
        interpolant's own root, like ``solve_steady``'s peak)."""
        P = self.problem
        mesh, M = P.mesh, P.M
        w = np.ascontiguousarray(z[M : 2 * M]).reshape(1, -1)
        s = np.flatnonzero((w[0, :-1] > 0.0) & (w[0, 1:] <= 0.0))
        i = int(np.argmax(U))
        best = (float(U[i]), float(y[i]))
        if s.size:
            x, _, bw = self._col.reference_element(mesh.degree)
            yn = mesh.nodes
            roots = np.array(
                [
                    self._col._root(mesh.edges, mesh.degree, x, bw, w, yn[j], yn[j + 1])
                    for j in s
                ]
            )
            Ur = P.profiles(z, roots)[0]
            k = int(np.argmax(Ur))
            if Ur[k] >= best[0]:
                best = (float(Ur[k]), float(roots[k]))
        return best

    def error_estimate(self, z: np.ndarray, params: Params) -> float:
        key = (z.tobytes(), params)
        if key not in self._estimates:
            try:
                est = float(self.problem.error_estimate(z, params))
            except self._col.CollocationError:
                est = math.inf
            self._estimates = {key: est}  # the last one: asked twice per point
        return self._estimates[key]

    def needs_remesh(self, z: np.ndarray, params: Params) -> bool:
        return not self.error_estimate(z, params) <= self.remesh_tol


def make_steady_problem(
    method="auto", *, settings: SteadySettings | None = None, n: int | None = None
):
    """The continuation problem of ``method`` (see :data:`METHODS`), or
    ``method`` itself if it is a problem object (it has ``start``,
    ``residual``, ``jacobian``, ``profiles``, ``error_estimate`` and
    ``needs_remesh`` like :class:`FiniteVolumeSteady`).

    ``settings`` applies to collocation only and ``n`` (cells; default 256)
    to finite volumes only; given where it does not apply (a problem object
    takes neither), it is dropped with an
    :class:`~granpde.settings.specs.IgnoredOptionWarning` naming it.
    """
    if not isinstance(method, str):
        missing = [a for a in _INTERFACE if not callable(getattr(method, a, None))]
        if missing:
            msg = (
                f"method={method!r} is neither one of {', '.join(METHODS)} nor a "
                f"steady problem (it lacks {', '.join(missing)})"
            )
            raise TypeError(msg)
        _ignored(_name(method), settings=settings, n=n)
        return method
    if method not in METHODS:
        msg = f"method={method!r} is not allowed: one of {', '.join(METHODS)}"
        raise ValueError(msg)
    if method in ("collocation", "auto"):
        _ignored("collocation", n=n)
        return CollocationSteady(settings)
    _ignored("finite-volume", settings=settings)
    return FiniteVolumeSteady(256 if n is None else n)


def _grid_cells(name: str, n) -> RelaxSettings:
    """``RelaxSettings(n=n)`` for the argument ``name`` of a branch: a bad
    value is a :class:`~granpde.settings.specs.SettingsError` naming that argument
    (not RelaxSettings' field ``n``).

    Raises:
        SettingsError: ``n`` is not an integer in the range RelaxSettings allows.
    """
    try:
        return RelaxSettings(n=n)
    except SettingsError as err:
        msg = (
            f"branch: {name}={n!r} is not allowed: must be {err.allowed} "
            "(cells of a finite-volume grid)"
        )
        raise type(err)(msg, name=name, value=n, allowed=err.allowed) from None


def _ignored(method: str, **options) -> None:
    """An IgnoredOptionWarning for the ``options`` given (not None) that the
    steady problem of ``method`` does not take: never dropped silently."""
    given = [name for name, value in options.items() if value is not None]
    if given:
        msg = (
            f"branch: option(s) {', '.join(given)} do not apply to method "
            f"{method!r} and are ignored"
        )
        warnings.warn(msg, IgnoredOptionWarning, stacklevel=caller_stacklevel())


#: the largest |value| a branch's parameter may take: the arclength adds the
#: squares of the parameter's steps, which overflow beyond about 1e154 (and
#: ``branch --name k --stop 1e300`` gave 16 overflow warnings and exit 0)
MAX_VALUE = 1e15

#: the lower and upper end of each parameter's range, where Params bounds it
_RANGES = {
    "B31": (0.0, MAX_VALUE),
    "B32": (0.0, MAX_VALUE),
    "k": (0.0, MAX_VALUE),
    "Bp": (-MAX_VALUE, 0.0),
    "Br": (-MAX_VALUE, 0.0),
    "phi_c": (0.0, 1.0),
    "S": (0.0, MAX_VALUE),
    "alpha_deg": (0.0, 90.0),
    "G": (0.0, MAX_VALUE),
    "N": (0.0, 1.0),
}


def _check(params, name: str, stop) -> tuple[Params, float, float]:
    p = Params.or_default(params)
    if name not in Params.names():
        msg = f"name={name!r} is not a parameter; one of {', '.join(Params.names())}"
        raise ValueError(msg)
    start = float(getattr(p, name))
    lo, hi = _RANGES.get(name, (-MAX_VALUE, MAX_VALUE))
    stop = real(
        "stop",
        stop,
        lo,
        hi,
        owner="branch",
        allowed=(
            f"a real number in [{lo:g}, {hi:g}] for {name} (a branch's parameter "
            f"stays within |value| <= {MAX_VALUE:g}; Params decides the open ends)"
        ),
    )
    if stop == start:
        msg = f"branch: stop={stop!r} must differ from {name}={start:g}"
        raise SettingsError(msg, "stop", stop, f"!= {start:g}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ParameterWarning)
        p.replace(**{name: stop})  # raises if stop is not an allowed value
    return p, start, stop


def branch(
    params: Params | None,
    name: str,
    stop: float,
    *,
    settings: SteadySettings | None = None,
    method="auto",
    n: int | None = None,
    stability_n: int | None = 128,
    points: int = 201,
    step: float | None = None,
    max_points: int = 200,
    max_time: float = MAX_TIME,
    max_memory: float | None = None,
) -> xr.Dataset:
    """The steady states as parameter ``name`` moves from its value to ``stop``.

    Args:
        params: the parameters at the start (default: the base case).
        name: the parameter that moves (a field of :class:`Params`).
        stop: its end value.
        settings: steady solver settings (collocation: the start solve).
        method: the steady discretisation, one of :data:`METHODS` ("auto":
            collocation if available, else finite volumes), or a steady
            problem object with the same interface.
        n: cells of the finite-volume discretisation (default 256); given
            with another method, it is ignored with an
            :class:`~granpde.settings.specs.IgnoredOptionWarning`, as ``settings``
            is with finite volumes.
        stability_n: cells of the grid of the growth rate at each point
            (None: no growth rates).
        points: uniform points of the profiles in the Dataset.
        step: first arclength step, positive (default: |stop - start| / 20 for
            pseudo-arclength continuation, :data:`FAST_MAX_STEP` times
            |stop - start| for the fast part).
        max_points: the most points on the branch (an integer in [2,
            :data:`~granpde.core.checks.MAX_BRANCH_POINTS`]).
        max_time: the time budget in seconds (default :data:`MAX_TIME`): the
            branch ends where it is spent, with its points so far and the
            reason (a :class:`BranchError`), growth rates included.
        max_memory: the memory budget in bytes, the resident memory of this
            process (default: what it has now plus 80 % of the memory
            available at the start); checked at every point like
            ``max_time``.

    Returns:
        Dataset along ``point``: the parameter ``name``, ``arclength``,
        ``U(point, y)`` and ``phi(point, y)``, ``peak_U``, ``y_peak_U``,
        ``phi_bottom``, ``phi_top``, ``fold`` (True: a fold between this point
        and the next), ``physical`` (False: phi leaves [0, 1] at the point,
        checked like ``solve_steady`` checks its result; a
        :class:`~granpde.core.params.PhysicalRangeWarning` names those points),
        ``growth_rate`` (leading, of the relaxation) and ``error_estimate``
        (collocation only). The attributes hold the start parameters,
        ``parameter``, ``start``, ``stop``, ``fold_count``,
        ``unphysical_points`` (how many points have phi outside [0, 1]) and,
        when ``fold_count > 0``, ``fold_values`` (the refined parameter
        values of the folds; absent without a fold, so read it as
        ``ds.attrs.get("fold_values", [])``).

    Raises:
        BranchError: the continuation failed (``err.partial``: the branch to
            the last good point).
        ValueError, TypeError: bad arguments, checked before any solve.
    """
    t0 = time.perf_counter()
    p, start, stop = _check(params, name, stop)
    if stability_n is not None:  # used last: checked (and converted) first
        stability_n = _grid_cells("stability_n", stability_n).n
    cells = max(stability_n or 0, _finite_volume_cells(method, n))
    points, max_points = check_branch(points, max_points, cells)
    check_max_points(max_points)
    if step is not None:
        check_step("step", step)  # a zero step halved for ever: no end
    budget = _Budget(t0, max_time, max_memory)
    problem = make_steady_problem(method, settings=settings, n=n)
    y = np.linspace(-1.0, 1.0, points)
    at = _ParameterAt(p, name)
    try:
        z0 = problem.start(p)
    except (NumericalError, ArithmeticError) as err:
        msg = f"branch in {name}: no steady state at the start {name}={start:g}: {err}"
        raise BranchError(msg) from err

    segments: list[tuple[object, ContinuationResult]] = []
    value, z, direction = start, z0, stop - start
    failure = None
    first = step if step is not None else abs(stop - start) / 20
    fast: list[_Point] = []
    if callable(getattr(problem, "solve_near", None)):
        # the fast part's first step: at most its largest one by default
        ds = first if step is not None else FAST_MAX_STEP * abs(stop - start)
        fast = _fast_points(problem, at, z0, start, stop, ds, max_points, budget)
        last = fast[-1]
        value, z, direction, first = last.value, last.z, last.direction, last.step
        problem.problem = last.mesh
    if budget.reason is not None and value != stop:
        failure = _failed(budget.reason)
    elif fast and len(fast) >= max_points and value != stop:
        failure = _failed(f"{STATUS[2]}: last point {name}={value:.10g}")
    elif not (fast and value == stop):
        segments, failure = _traced(
            problem,
            at,
            (z, value, direction, first),
            (start, stop),
            max_points - max(len(fast) - 1, 0),
            budget,
        )
    ds = _dataset(
        p, name, start, stop, y, fast, segments, problem, stability_n, at, budget
    )
    ds.attrs["wall_time"] = time.perf_counter() - t0
    if failure is None and budget.reason is not None:  # spent on the growth rates
        failure = _failed(budget.reason)
    _check_physical(ds, name)
    if failure is not None:
        ds.attrs["status"] = "failed"
        ds.attrs["converged"] = 0
        last = float(ds[name].values[-1]) if ds.sizes["point"] else start
        msg = (
            f"branch in {name} failed after {ds.sizes['point']} points, last good "
            f"point {name}={last:.10g}: {failure.message}"
        )
        raise BranchError(msg, ds)
    return ds


class _Budget:
    """The time and memory budget of a branch: :meth:`spent` says whether it
    is spent and keeps the first reason (:attr:`reason`). The tracing may
    use :data:`TRACE_SHARE` of the time, the growth rates the rest."""

    def __init__(self, t0: float, max_time, max_memory):
        self.t0 = t0
        self.max_time = real("max_time", max_time, 0.0, math.inf, "(]", "branch")
        rss = _rss()
        if max_memory is None:
            max_memory = rss + AVAILABLE_FRACTION * available_bytes()
        self.max_memory = real("max_memory", max_memory, 0.0, math.inf, "(]", "branch")
        self.reason: str | None = None
        self._memory_spent = False
        self._checked = -math.inf  # when the resident memory was last read

    def spent(self, share: float = TRACE_SHARE) -> bool:
        """Whether ``share`` of the time, or the memory, is spent (the memory
        read at most ten times a second: the check runs at every residual of
        a corrector)."""
        if self._memory_spent:
            return True
        now = time.perf_counter()
        if now - self.t0 > share * self.max_time:
            self.reason = self.reason or (
                f"its time budget was spent (max_time={self.max_time:g} s, "
                f"{TRACE_SHARE:.0%} of it for the tracing)"
            )
            return True
        if now - self._checked > 0.1:
            self._checked = now
            rss = _rss()
            if rss > self.max_memory:
                self._memory_spent = True
                self.reason = self.reason or (
                    f"its memory budget was spent (max_memory="
                    f"{self.max_memory / 1e9:.3g} GB, {rss / 1e9:.3g} GB resident)"
                )
        return self._memory_spent


def _rss() -> float:
    """The resident memory of this process in bytes."""
    import psutil

    return float(psutil.Process().memory_info().rss)


def _failed(message: str) -> ContinuationResult:
    """A failure of the branch as a ContinuationResult without points (as
    trace's status 2), carrying ``message``."""
    return ContinuationResult(*(np.zeros(0),) * 9, 2, message, False)


def _finite_volume_cells(method, n) -> int:
    """The cells of a finite-volume branch (0 for another method)."""
    if method != "finite-volume" and not isinstance(method, FiniteVolumeSteady):
        return 0
    if isinstance(method, FiniteVolumeSteady):
        return method.n
    return 256 if n is None else _grid_cells("n", n).n


def _check_physical(ds: xr.Dataset, name: str) -> None:
    """Each point checked like ``solve_steady`` checks its result: the
    ``physical`` variable (False where phi leaves [0, 1]), the count in the
    attributes, and one PhysicalRangeWarning naming the points."""
    phi = ds["phi"].values
    ok = (phi.min(axis=1, initial=0.0) >= 0.0) & (phi.max(axis=1, initial=1.0) <= 1.0)
    ds["physical"] = (
        "point",
        ok.astype(np.int8),
        {
            "long_name": "phi in [0, 1] at the point (the model's physical range)",
            "flag_values": np.array([0, 1], dtype=np.int8),
            "flag_meanings": "phi_outside_unit_interval phi_in_unit_interval",
        },
    )
    bad = np.flatnonzero(~ok)
    ds.attrs["unphysical_points"] = int(bad.size)
    if not bad.size:
        return
    values = ds[name].values[bad]
    msg = (
        f"branch in {name}: phi leaves [0, 1] at {bad.size} of {ok.size} points "
        f"(points {_ranges(bad)}, {name} from {values.min():.6g} to "
        f"{values.max():.6g}; min phi {phi.min():.4g}, max {phi.max():.4g}): "
        "outside the model's physical range, marked physical = 0 in the Dataset"
    )
    warnings.warn(msg, PhysicalRangeWarning, stacklevel=caller_stacklevel())


def _ranges(index: np.ndarray) -> str:
    """Point numbers as runs: ``0-3, 7, 9-12``."""
    runs, first = [], int(index[0])
    prev = first
    for i in (*map(int, index[1:]), None):
        if i is not None and i == prev + 1:
            prev = i
            continue
        runs.append(f"{first}" if first == prev else f"{first}-{prev}")
        if i is not None:
            first = prev = i
    return ", ".join(runs)


class _ParameterAt:
    """``at(value)``: the start parameters with the branch's parameter set to
    ``value`` (their ParameterWarnings silenced), kept for the values asked
    again (Params checks every field: worth keeping)."""

    def __init__(self, params: Params, name: str):
        self.params, self.name = params, name
        self.cache: dict[float, Params] = {}

    def __call__(self, value: float) -> Params:
        value = float(value)
        if value not in self.cache:
            if len(self.cache) > 64:
                self.cache.clear()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ParameterWarning)
                self.cache[value] = self.params.replace(**{self.name: value})
        return self.cache[value]


def _traced(problem, at, state, ends, max_points, budget):
    """The branch from a point on by pseudo-arclength continuation
    (:func:`trace`), one segment per mesh: where a point needs a new mesh
    (``problem.needs_remesh``) the segment ends, the point is re-solved on a
    new one (``problem.start``) and the next segment goes on from it in the
    same sense.

    Args:
        problem: the steady problem, on the mesh of the first point.
        at: the parameters at a value of the branch's parameter.
        state: (z, value, direction, step) of the first point: its state,
            parameter value, the sign of d(value)/ds and the first step.
        ends: (start, stop) of the whole branch.
        max_points: the most points of the segments together.
        budget: the branch's :class:`_Budget`; where it is spent the segment
            ends and the branch fails with its reason.

    Returns:
        the segments [(the problem's mesh or None, ContinuationResult)] and
        the failed ContinuationResult (None if the branch got to its end).
    """
    z, value, direction, first = state
    start, stop = ends
    segments: list[tuple[object, ContinuationResult]] = []
    while True:
        seen = [0]

        def remesh(zz, pp, problem=problem, seen=seen):
            # not at a segment's first point: it was just solved on its mesh
            seen[0] += 1
            if budget.spent():
                return True
            return seen[0] > 1 and problem.needs_remesh(zz, at(pp))

        res = trace(
            lambda zz, pp: _residual(problem, zz, pp, at, budget),
            lambda zz, pp: problem.jacobian(zz, at(pp)),
            z,
            value,
            stop,
            step=first,
            max_step=abs(stop - start) / 4,
            max_points=max_points - sum(r.p.size - 1 for _, r in segments),
            bounds=(min(start, stop), max(start, stop)),
            direction=direction,
            callback=remesh,
        )
        # the segment's mesh (collocation), for its profiles
        segments.append((getattr(problem, "problem", None), res))
        if budget.reason is not None and not res.success:
            res.message = budget.reason
            return segments, res
        if res.status != 5:
            if not res.success:
                return segments, res
            end = _end_segment(problem, at, res)
            if end is not None:
                segments.append(end)
            return segments, None
        # re-solve on a new mesh at the last point and go on in the same sense
        value = float(res.p[-1])
        direction = float(res.tangent[-1, -1]) or direction
        try:
            z = problem.start(at(value), res.z[-1])
        except (NumericalError, ArithmeticError) as err:
            res.message = f"re-meshing at {at.name}={value:.10g} failed: {err}"
            return segments, res


def _end_segment(problem, at, res: ContinuationResult):
    """The end point of a traced branch re-solved on a new mesh, as a last
    segment of one point, where its mesh no longer carries it; None where it
    does or the re-solve fails (the point is kept as traced, with its error
    estimate)."""
    if not (res.p.size > 1 and problem.needs_remesh(res.z[-1], at(res.p[-1]))):
        return None
    try:
        z_end = problem.start(at(res.p[-1]), res.z[-1])
    except (NumericalError, ArithmeticError):
        return None
    return (getattr(problem, "problem", None), _one_point(res, z_end))


@dataclasses.dataclass
class _Point:
    """A point of the fast part of a branch (its own mesh)."""

    mesh: object  # the collocation problem (mesh) of z
    z: np.ndarray
    value: float
    arclength: float
    error: float
    direction: float  # sign of d(value)/ds
    step: float  # the next arclength step


_GROW, _SHRINK = 1.5, 0.5  # the step-size factors of trace

#: the fast part of a branch hands over to pseudo-arclength continuation
#: where the secant's parameter component falls below this (a fold may come)
FAST_MIN_SLOPE = 0.2
#: the fast part's largest step, as a fraction of |stop - start| (at least
#: 30 points): a re-mesh and the start solve cost the same however dense the
#: branch, a point about a third of an independent solve (docs/branches.md)
FAST_MAX_STEP = 1 / 30
#: the step shrinks by this factor after a point that needed a new mesh
FAST_REMESH_SHRINK = 0.7
#: largest distance of a fast point from its predictor, relative to the step
FAST_MAX_DEFECT = 0.5


def _fast_points(problem, at, z0, start, stop, ds, max_points, budget) -> list[_Point]:
    """The branch while it is a graph over the parameter: a predictor, then
    the steady solver's own Newton at the predicted parameter value.

    Between folds the branch is parametrised by the parameter itself (a local
    parametrisation, as in Rheinboldt's continuation), so each corrector is
    ``problem.solve_near``: for collocation the reduced Newton on the current
    mesh (a compiled block march, about 0.15 ms an iteration) and the error
    estimate there, and the adaptive re-solve only where the estimate exceeds
    ``remesh_tol``: no bordered factorisation, no dF/dp. The predictor is the
    quadratic through the last three points in arclength (the secant for the
    second point, the start state for the first). The step grows by 1.5
    where the predictor lands within a tenth of the step of the solution on
    the same mesh, shrinks by :data:`FAST_REMESH_SHRINK` after a re-mesh,
    halves where the solve fails, the solution lies more than
    :data:`FAST_MAX_DEFECT` steps from the predictor (another branch) or the
    secant turns by more than :data:`MAX_TURN`, and stays below
    :data:`FAST_MAX_STEP` of the range (or twice the range over
    ``max_points``, where that is larger: room for the points allowed). It
    stops (and :func:`branch` goes on
    by pseudo-arclength continuation from the last point) where the secant's
    parameter component drops below :data:`FAST_MIN_SLOPE` (a fold may be
    near) or the step falls below 1e-3 of the first one. The last point lies
    exactly at ``stop``: the step goes there where it would pass it or stop
    short of it by less than a third of itself
    (:func:`granpde.analysis.continuation.ends_early`, the rule of :func:`trace`).
    It also stops where the ``budget`` (:class:`_Budget`) is spent.

    Returns:
        the points, the start first; the last one carries the direction and
        step to go on with.
    """
    span = abs(stop - start)
    sign = math.copysign(1.0, stop - start)
    # the largest step leaves room for max_points: with FAST_MAX_STEP alone
    # a fold-free branch needs more than 1 / FAST_MAX_STEP points whatever
    # max_points allows (the default 200 is not affected)
    ds_max = max(ds, FAST_MAX_STEP * span, 2.0 * span / max_points)
    ds_min = 1e-3 * ds
    pts = [_Point(problem.problem, z0, start, 0.0, problem.estimate, sign, ds)]
    t = None  # the last secant (z on the current mesh, then the parameter)
    while len(pts) < max_points and ds >= ds_min and not budget.spent():
        last = pts[-1]
        m = last.z.size
        if t is None:
            dz, dp = np.zeros(m), sign * ds  # the first step: at fixed z
        else:
            if abs(t[-1]) < FAST_MIN_SLOPE:
                break
            dz, dp = ds * t[:-1], ds * t[-1]
            if len(pts) >= 3:
                dz, dp = _quadratic(pts[-3:], ds)
        # the end value, exactly: where the step reaches it, or would stop
        # short of it by less than a third of a step (trace's rule: no
        # near-duplicate last point)
        ahead = (stop - last.value - dp) * sign
        if ahead <= 0.0 or ends_early(ahead, dp):
            f = (stop - last.value) / dp
            dz, dp, value = f * dz, f * dp, stop
        else:
            value = last.value + dp
        try:
            q = at(value)
            z = problem.solve_near(q, last.z + dz)
        except (NumericalError, ValueError, ArithmeticError):
            # ArithmeticError: a compiled Newton's division by zero far out
            # (branch --name G --stop 1e6): a failed step, shortened
            ds *= _SHRINK
            problem.problem = last.mesh
            continue
        P = problem.problem
        old = _on(last.mesh, last.z, P)
        w = 1.0 / z.size
        dx = np.append(z - old, value - last.value)
        chord = math.sqrt(w * float(np.dot(dx[:-1], dx[:-1])) + dx[-1] ** 2)
        e = z - _on(last.mesh, last.z + dz, P)
        defect = math.sqrt(w * float(np.dot(e, e)))
        t_new = dx / chord
        turn = 0.0
        if t is not None:  # the last secant on the new mesh (transfer is linear)
            cos = w * float(np.dot(_on(last.mesh, t[:-1], P), t_new[:-1]))
            turn = math.acos(min(1.0, max(-1.0, cos + t[-1] * t_new[-1])))
        if defect > FAST_MAX_DEFECT * chord or turn > MAX_TURN:
            ds *= _SHRINK
            problem.problem = last.mesh
            continue
        half = 0.5 * turn
        arc = chord if half < 1e-8 else chord * half / math.sin(half)
        if getattr(problem, "remeshed", False):
            ds *= FAST_REMESH_SHRINK
        elif defect <= 0.1 * chord:
            ds = min(ds_max, _GROW * ds)
        pts.append(
            _Point(P, z, value, last.arclength + arc, problem.estimate, sign, ds)
        )
        if value == stop:
            break
        t = t_new
    return pts


def _on(mesh, v: np.ndarray, other) -> np.ndarray:
    """Unknowns (or a direction: the transfer is linear) on ``mesh`` carried
    over to the mesh ``other``; as they are on the same mesh."""
    return v if other is mesh else mesh.transfer(v, other)


def _quadratic(pts, ds) -> tuple[np.ndarray, float]:
    """The step (dz, dp) from the last of three points to the quadratic
    through them (in arclength) at ``ds`` beyond it: a predictor with an error
    of order ds^3 instead of the secant's ds^2, on the last point's mesh."""
    a, b, c = pts
    s0, s1, s2 = a.arclength, b.arclength, c.arclength
    s = s2 + ds
    la = (s - s1) * (s - s2) / ((s0 - s1) * (s0 - s2))
    lb = (s - s0) * (s - s2) / ((s1 - s0) * (s1 - s2))
    lc = (s - s0) * (s - s1) / ((s2 - s0) * (s2 - s1))
    za, zb = _on(a.mesh, a.z, c.mesh), _on(b.mesh, b.z, c.mesh)
    dz = la * za + lb * zb + (lc - 1.0) * c.z
    dp = la * a.value + lb * b.value + (lc - 1.0) * c.value
    return dz, float(dp)


def _one_point(res: ContinuationResult, z: np.ndarray) -> ContinuationResult:
    """A segment of one point: the last point of ``res`` re-solved as ``z``."""
    return dataclasses.replace(
        res,
        p=res.p[-1:].copy(),
        z=z.reshape(1, -1),
        arclength=np.zeros(1),
        tangent=np.zeros((1, z.size + 1)),
        folds=np.zeros(0),
        fold_z=np.zeros((0, z.size)),
        fold_arclength=np.zeros(0),
        fold_index=np.zeros(0, dtype=int),
        newton_iterations=np.zeros(1, dtype=int),
    )


def _residual(problem, z, value, at, budget):
    """The problem's residual at parameter value ``value``; NaN (a failed
    step for the continuation, which then shortens it) where the value is not
    allowed (a corrector iterate past a range end such as alpha_deg = 90),
    where the arithmetic fails, and once the ``budget`` is spent (the
    corrector then fails at once and the trace ends with its points)."""
    if budget.spent():
        return np.full(z.size, np.nan)
    try:
        q = at(value)
        return problem.residual(z, q)
    except (ValueError, ArithmeticError):
        return np.full(z.size, np.nan)


def _peak(problem, z, y, U) -> tuple[float, float]:
    """Peak U and its position: the grid maximum refined by a bounded search."""
    i = int(np.argmax(U))
    a, b = y[max(i - 1, 0)], y[min(i + 1, y.size - 1)]
    if b <= a:
        return float(U[i]), float(y[i])
    res = minimize_scalar(
        lambda t: -problem.profiles(z, np.array([t]))[0][0],
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-12},
    )
    if -res.fun >= U[i]:
        return float(-res.fun), float(res.x)
    return float(U[i]), float(y[i])


def _dataset(p, name, start, stop, y, fast, segments, problem, stability_n, at, budget):
    """The branch Dataset from the fast points and the traced segments."""
    # the profiles on the growth rates' grid too, where they are asked for
    # (a cell-centred grid that is not the branch's own)
    same = isinstance(problem, FiniteVolumeSteady) and problem.n == stability_n
    rows = _Rows(problem, y, None if same else stability_n)
    # the last fast point is the first of the traced segments, if any
    for pt in fast[:-1] if segments else fast:
        problem.problem = pt.mesh
        rows.add(pt.z, pt.value, pt.arclength, pt.error)
    offset = fast[-1].arclength if fast else 0.0
    for k, (mesh_problem, res) in enumerate(segments):
        if mesh_problem is not None:
            problem.problem = mesh_problem  # the segment's mesh
        # a segment that ends in a re-mesh hands its last point over to the
        # next one, which starts there, re-solved on its new mesh
        end = res.p.size - 1 if k < len(segments) - 1 else res.p.size
        start_pos = len(rows.values)
        for i in range(end):
            z, value = res.z[i], float(res.p[i])
            error = problem.error_estimate(z, at(value))
            rows.add(z, value, offset + float(res.arclength[i]), error)
        for idx, fold in zip(res.fold_index, res.folds, strict=True):
            rows.folds[start_pos + int(idx)] = True
            rows.fold_values.append(float(fold))
        if res.p.size:
            offset += float(res.arclength[-1])  # to the hand-over point
    rates = _growth_rates(rows, at, stability_n, same, budget)
    coords = {
        "point": (
            "point",
            np.arange(len(rows.values)),
            {"long_name": "point number along the branch"},
        ),
        "y": ("y", y, var_attrs("y")),
    }
    data = rows.variables(name)
    if rates is not None:
        data["growth_rate"] = (
            "point",
            rates,
            dimensionless(
                f"leading growth rate of the relaxation (n = {stability_n}); "
                "< 0: stable"
            ),
        )
    if np.any(np.isfinite(rows.errors)):
        data["error_estimate"] = (
            "point",
            np.array(rows.errors),
            dimensionless("error estimate of the steady profiles"),
        )
    attrs = _attrs(p, name, start, stop, problem, rows.fold_values)
    return xr.Dataset(data, coords=coords, attrs=attrs)


class _Rows:
    """The columns of a branch Dataset, one row per point (internal)."""

    def __init__(self, problem, y: np.ndarray, grid_n: int | None = None):
        self.problem, self.y = problem, y
        self.values, self.arcs, self.Us, self.phis = [], [], [], []
        self.folds, self.fold_values, self.errors = [], [], []
        self.peaks, self.states = [], []
        # the profiles as interleaved unknowns on grid_n cells (or None)
        self.grid = None if grid_n is None else (cell_centres(grid_n), faces(grid_n))
        self.sampled: list[np.ndarray] = []
        peak = getattr(problem, "peak", None)
        if not callable(peak):
            peak = lambda z, y, U: _peak(problem, z, y, U)  # noqa: E731
        self.peak = peak

    def add(self, z, value: float, arclength: float, error: float) -> None:
        """A point: its state on the problem's current mesh, parameter value,
        arclength and error estimate."""
        U, phi = self.problem.profiles(z, self.y)
        self.values.append(value)
        self.arcs.append(arclength)
        self.Us.append(U)
        self.phis.append(phi)
        self.folds.append(False)
        self.errors.append(error)
        self.peaks.append(self.peak(z, self.y, U))
        self.states.append(z)
        if self.grid is not None:
            centres, face = self.grid
            self.sampled.append(
                interleave(
                    self.problem.profiles(z, centres)[1],
                    self.problem.profiles(z, face)[0],
                )
            )

    def variables(self, name: str) -> dict:
        """The data variables along ``point`` (no growth rates, no estimates)."""
        n = self.y.size
        Us = np.array(self.Us).reshape(-1, n)
        phis = np.array(self.phis).reshape(-1, n)
        peaks = np.array(self.peaks, dtype=float).reshape(-1, 2)  # (U, y)
        return {
            name: ("point", np.array(self.values), var_attrs(name)),
            "arclength": (
                "point",
                np.array(self.arcs),
                dimensionless(
                    "arclength along the branch (norm: rms of the unknowns and "
                    "the parameter)"
                ),
            ),
            "U": (("point", "y"), Us, var_attrs("U")),
            "phi": (("point", "y"), phis, var_attrs("phi")),
            "peak_U": ("point", peaks[:, 0], row_attrs("peak_U")),
            "y_peak_U": ("point", peaks[:, 1], row_attrs("y_peak_U")),
            "phi_bottom": ("point", phis[:, 0], row_attrs("phi_bottom")),
            "phi_top": ("point", phis[:, -1], row_attrs("phi_top")),
            "fold": (
                "point",
                np.array(self.folds, dtype=bool),
                {"long_name": "a fold (turning point) between this point and the next"},
            ),
        }


def _attrs(p, name, start, stop, problem, fold_values) -> dict:
    """The global attributes of a converged branch."""
    attrs = {
        "title": f"granpde branch of steady states in {name}",
        **param_attrs(p),
        "solver": f"granpde (branch: pseudo-arclength continuation, {_name(problem)})",
        "parameter": name,
        "start": start,
        "stop": stop,
        "method": _name(problem),
        "fold_count": len(fold_values),
        "status": "converged",
        "converged": 1,
    }
    if isinstance(problem, FiniteVolumeSteady):
        attrs["n"] = problem.n
    if fold_values:
        attrs["fold_values"] = np.array(fold_values)
    return attrs


def _name(problem) -> str:
    return str(getattr(problem, "name", type(problem).__name__))


def _growth_rates(rows: _Rows, at, stability_n, same: bool, budget):
    """Leading growth rate at each point: the shift-invert spectrum at the
    finite-volume steady state on ``stability_n`` cells (the branch's own
    state where it is one on that grid, ``same``); NaN where that fails.

    The state comes from Newton's method started from the point's profiles
    on that grid plus the discretisation's difference to them at the last
    point (smooth along the branch, so the start is about the grid's error
    times the step off, against a neighbour's 2e-3 to 2e-2 on the base case's
    branch in alpha: 3-4 factorisations a point instead of 5-6); from the
    profiles alone at the first point or where phi would be 0 or below.
    NaN from where the ``budget`` is spent on.
    """
    if stability_n is None or not rows.values:
        return None
    out = np.full(len(rows.values), np.nan)
    s = _grid_cells("stability_n", stability_n)
    with warnings.catch_warnings():
        # phi outside [0, 1] is the branch's own check, one warning for all
        # points (_check_physical), not one per relaxation of a growth rate
        warnings.simplefilter("ignore", PhysicalRangeWarning)
        _fill_rates(out, rows, at, s, same, budget)
    return out


def _fill_rates(out, rows: _Rows, at, s: RelaxSettings, same: bool, budget) -> None:
    """The growth rates of :func:`_growth_rates` into ``out``."""
    shift = None  # the last point's finite-volume state minus its profiles
    for j, v in enumerate(rows.values):
        if budget.spent(1.0):
            break
        q = at(v)
        try:
            if same:
                z = rows.states[j]
            else:
                guess = rows.sampled[j]
                if shift is not None and np.all(guess[0::2] + shift[0::2] > 0):
                    guess = guess + shift
                z = fv.steady_state(q, s, guess).z
                shift = z - rows.sampled[j]
            out[j] = spectrum(z, disc.coefficients(q), 1, share=False).leading.real
        except (NumericalError, ArithmeticError):
            shift = None
