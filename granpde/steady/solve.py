"""solve_steady: the front of the steady solvers.

:func:`solve_steady` checks its arguments and runs the method of
:class:`~granpde.SteadySettings`: ``collocation`` (the default,
:mod:`granpde.steady.collocation`), with solve_bvp's loose answer as its
last resort, which this front orchestrates (the collocation's start, then
that answer, then the collocation's refinement), or ``bvp``
(:mod:`granpde.steady.bvp`). The results are built by
:mod:`granpde.steady.result`; the errors live in :mod:`granpde.core.errors`
and are offered here under their old names.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence

import numpy as np
import xarray as xr

from ..core import model

# the names marked F401 moved; imported here, their old home, so that
# ``from granpde.steady.solve import X`` keeps working
from ..core.errors import (
    STATUS_BC,
    STATUS_NODE_LIMIT,  # noqa: F401
    STATUS_NONFINITE,  # noqa: F401
    STATUS_OUTCOMES,  # noqa: F401
    STATUS_SINGULAR,  # noqa: F401
    STATUS_UNPHYSICAL,
    CollocationError,
    FallbackBudgetSpent,
    SteadyStateError,
    ToleranceWarning,
)
from ..core.params import Params, caller_stacklevel, check_physical
from ..settings.steady import SteadySettings
from .bvp import (
    FallbackBudget,
    budgeted,
    make_first_order_system,  # noqa: F401
    solve_bvp_steady,
)
from .collocation.driver import COLD_MESH, AdaptiveSolve, Stalled
from .collocation.element import Mesh
from .collocation.problem import Problem, make_problem, newton
from .homotopy import easy_params
from .result import (
    MESH_ATTRS,  # noqa: F401
    SteadyInterpolant,  # noqa: F401
    make_profile_dataset,  # noqa: F401
    resample_steady,  # noqa: F401
)

__all__ = ["solve_steady", "collocation_start"]


def _check_points(y) -> np.ndarray | None:
    """Validate the requested output points before any work is done."""
    if y is None:
        return None
    try:
        yy = np.asarray(y, dtype=float)
    except (TypeError, ValueError) as err:
        msg = f"y={y!r} must be an increasing 1D array of numbers in [-1, 1]"
        raise ValueError(msg) from err
    if yy.ndim != 1 or yy.size == 0:
        msg = (
            f"y must be a non-empty 1D array of points in [-1, 1], got shape {yy.shape}"
        )
        raise ValueError(msg)
    if not np.all(np.isfinite(yy)):
        msg = f"y must be finite, got {yy[~np.isfinite(yy)][0]!r} among its values"
        raise ValueError(msg)
    if yy.min() < -1 or yy.max() > 1:
        bad = yy[(yy < -1) | (yy > 1)][0]
        msg = f"y={bad:g} is outside [-1, 1]: points must lie between the plates"
        raise ValueError(msg)
    if np.any(np.diff(yy) <= 0):
        msg = "y must be strictly increasing"
        raise ValueError(msg)
    return yy


def solve_steady(
    params: Params | None = None,
    settings: SteadySettings | None = None,
    *,
    y: Sequence[float] | np.ndarray | None = None,
    initial: xr.Dataset | None = None,
    **overrides,
) -> xr.Dataset:
    """Solve the steady fully developed flow.

    Args:
        params: the dimensionless parameters (default: the figures' base case).
        settings: solver settings (default :class:`SteadySettings`); the
            keywords ``tol``, ``max_nodes`` and ``continuation`` override its
            fields. With ``method="collocation"`` (the default) ``tol``
            (default 1e-10) bounds the error max(|U - U*| / max|U*|,
            |phi - phi*|), estimated in ``attrs["error_estimate"]`` (the
            difference to degree + 4 plus the round-off part); a tol below
            what round-off allows is a :class:`ToleranceWarning` with the
            estimate reached. With ``method="bvp"`` it is ``solve_bvp``'s
            tolerance (default 1e-7) on the relative collocation residual of
            the scaled state [U/s, U'/s, phi, Q] (s a velocity scale), the
            same relative accuracy for slow and fast flows: at 1e-7 the max
            error is below 1e-8 in U/max(U) and in phi on the paper's figure
            cases.
        y: points in [-1, 1] at which to report the profiles (default: the
            solver's own mesh), evaluated with the solver's C1 interpolant.
        initial: a previous :func:`solve_steady` result (e.g. a neighbouring
            member of a sweep) used as first guess and first mesh; faster when
            the parameters are close. Falls back to the default start if it
            does not converge.
        **overrides: fields of :class:`SteadySettings`.

    Returns:
        Dataset on coordinate ``y`` with ``U``, ``phi``, ``dU_dy``, ``dphi_dy``,
        ``viscosity``, ``tau``, ``Tyy``, ``N1``, ``N2``, ``h`` and every
        parameter, the solver settings and diagnostics in ``attrs``.

    Raises:
        SteadyStateError: no converged solution (``err.status`` says why);
            nothing is returned.
        SettingsError: a bad setting (a ``ValueError``).
        ValueError: bad ``y``, checked before solving.
    """
    p = Params.or_default(params)
    s = SteadySettings.resolve(settings, "solve_steady", **overrides)
    yy = _check_points(y)
    if s.method == "collocation":
        return _solve_collocation(p, s, yy, initial)
    return solve_bvp_steady(p, s, yy, initial)


#: tolerances of the solve_bvp first guesses of the last resort, loosest first
_BVP_GUESS_TOLS = (1e-4, 1e-6)
#: the tighter first guess is tried only where Newton from the looser one
#: stopped with a correction below this: close to converging. Measured: the
#: documented 1e-6 case (S = 1000, 2M1 + M2 = 100, alpha = 90, G = 10,
#: N = 0.4, Br = -1000, k = 1000) stops at 1.0e-3 and converges from the
#: tighter guess; stress case S = 3000, 2M1 + M2 = 100, alpha = 90, G = 10,
#: N = 0.05, Br = -0.1, k = 1000 stops at 1.7e-1 and again at 1.8e-1 from
#: the tighter one (no progress: a Newton that cannot make progress)
_RETRY_CORRECTION = 1e-2


def _bvp_first_guess(
    params: Params, stats, degree: int, s: SteadySettings, stalled: Stalled | None
):
    """A first guess from ``method="bvp"`` at a loose tolerance, then the mesh
    fitted to it, within the budget of ``s`` (``fallback_solves`` solve_bvp
    runs and ``fallback_time`` seconds: a CollocationError with status 3
    naming the setting when it runs out). Exponentially dilute layers
    (G = 10 with small N) defeat the damped Newton iteration from the
    uniform start; solve_bvp's continuation and re-meshing reach them, and
    its coarse answer is well inside Newton's region of convergence. Where
    it is not (a packed front beside a dilute layer: S = 1000,
    2M1 + M2 = 100, alpha = 90, G = 10, N = 0.4, Br = -1000, k = 1000 needs
    1e-6), a tighter answer is tried, if Newton from the looser one came
    close (``_RETRY_CORRECTION``). solve_bvp runs as the last resort
    (:func:`granpde.steady.bvp.solve_bvp_steady`): its direct solve one run
    (collocation's already failed), smaller stages re-meshed once. Where
    collocation's continuation stalled (``stalled``), solve_bvp's
    continuation resumed there comes first (:func:`_after_resumed`)."""
    budget = FallbackBudget(s.fallback_solves, s.fallback_time)
    with budgeted(budget):
        try:
            if stalled is not None:
                out = _after_resumed(params, stats, degree, s, stalled)
                if out is not None:
                    return out
            return _from_answers(params, stats, degree, s)
        except SteadyStateError as err:
            msg = f"no first guess: solve_bvp failed too ({err.reason})"
            raise CollocationError(msg, err.status) from None


def _after_resumed(params: Params, stats, degree: int, s: SteadySettings, stalled):
    """(problem, z) by Newton from the answer of solve_bvp's continuation
    resumed where collocation's stalled, else from its direct answer; None
    where the resumed continuation found no answer (then the rest runs as
    before: the direct solve and the path from the easy end).

    Where Newton fails from the resumed answer, the path from the easy end
    is the same path to the same answer and is left out, unless solve_bvp's
    easy end differs from collocation's (Bp > -1, which collocation's raises
    to -1); the direct answer is new (from it Newton converges on S = 3000,
    2M1 + M2 = 30, alpha = 90, G = 10, N = 0.05, Br = -1000, k = 1000,
    from the resumed one it made no progress).

    Raises:
        CollocationError: Newton failed from the resumed answer and from the
            others (the resumed failure's reason and status, the others'
            reason after it).
    """
    try:
        return _from_answers(params, stats, degree, s, resume=_bvp_state(stalled))
    except SteadyStateError:
        return None
    except CollocationError as err:
        failure = err
    other_path = easy_params(params) != easy_params(params, pressure=True)
    try:
        return _from_answers(params, stats, degree, s, continuation=other_path)
    except SteadyStateError as err:
        reason = err.reason
    except CollocationError as err:
        reason = str(err)
    msg = f"{failure}; from solve_bvp's other answer: {reason}"
    raise CollocationError(msg, failure.status, correction=failure.correction)


def _from_answers(
    params: Params,
    stats,
    degree: int,
    s: SteadySettings,
    *,
    resume=None,
    continuation: bool = True,
):
    """(problem, z) by Newton from solve_bvp's answer at 1e-4, else (where
    Newton came close) from its 1e-6 answer, which refines the first (no
    second continuation). ``resume`` and ``continuation``: how the first
    answer is found (:func:`granpde.steady.bvp.solve_bvp_steady`).

    Raises:
        SteadyStateError: solve_bvp found no answer (with ``resume``: no
            first answer; the tighter one failing is the CollocationError of
            Newton from the first).
        CollocationError: Newton failed from the answers.
    """
    failure, ds = None, None
    for tol in _BVP_GUESS_TOLS:
        if failure is not None and _no_progress(failure):
            msg = (
                f"{failure}: Newton from solve_bvp's first guess made no "
                f"progress (correction {failure.correction:.1e} >= "
                f"{_RETRY_CORRECTION:g}), no tighter guess tried"
            )
            raise CollocationError(msg, failure.status) from None
        try:
            ds = _bvp_answer(
                params, s, tol, ds, resume if ds is None else None, continuation
            )
        except SteadyStateError as err:
            if resume is None or failure is None:
                raise
            msg = f"{failure}; solve_bvp's tighter answer failed ({err.reason})"
            raise CollocationError(
                msg, failure.status, correction=failure.correction
            ) from None
        out = _collocation_from_bvp(params, stats, degree, ds)
        if isinstance(out, CollocationError):
            failure = out
            continue
        return out
    raise failure


def _bvp_answer(
    params: Params,
    s: SteadySettings,
    tol: float,
    initial,
    resume=None,
    continuation: bool = True,
):
    """solve_bvp's answer at ``tol`` as the last resort (a CollocationError
    with status 3 where its budget is spent)."""
    try:
        return solve_bvp_steady(
            params,
            SteadySettings(
                method="bvp",
                tol=tol,
                max_nodes=s.max_nodes,
                continuation=continuation,
            ),
            None,
            initial,
            last_resort=True,
            resume=resume,
        )
    except FallbackBudgetSpent as err:
        msg = f"no first guess: solve_bvp stopped at the budget {err}"
        raise CollocationError(msg, STATUS_BC) from None


def _bvp_state(stalled: Stalled) -> tuple[Params, np.ndarray, np.ndarray]:
    """(params, y, z): a stalled continuation's solution as solve_bvp's state
    [U, U', phi, Q] on the collocation nodes (Q = 2 N - R, R the integral of
    phi from y to 1)."""
    problem, z = stalled.problem, stalled.z
    R, w, phi, _, _ = problem.split(z)
    state = np.array([problem.velocity(z), w, phi, 2.0 * stalled.params.N - R])
    return stalled.params, problem.mesh.nodes.copy(), state


def _no_progress(err: CollocationError) -> bool:
    """Whether a Newton iteration stopped far from converging: no
    convergence (status 3) with a last correction of ``_RETRY_CORRECTION``
    or more (a failed local solve, status 4, is not judged)."""
    return (
        err.status == STATUS_BC
        and err.correction is not None
        and err.correction >= _RETRY_CORRECTION
    )


def _collocation_from_bvp(params: Params, stats, degree: int, ds):
    """(problem, z) by Newton from a solve_bvp result on the mesh fitted to
    it, or the CollocationError of that Newton iteration."""
    stats["bvp_guess"] = stats.get("bvp_guess", 0) + 1
    # elements of about `degree` of solve_bvp's nodes: its mesh
    # equidistributes the curvature, which resolves the dilute layers the
    # features miss
    y = ds["y"].values
    step = max(1, degree // 2)
    edges = np.unique(np.concatenate([y[::step], [1.0]]))
    old, zo = collocation_start(ds, Mesh(edges, degree))
    problem = make_problem(params, old.mesh)
    try:
        z = newton(problem, zo, params, stats=stats)
    except CollocationError as err:
        return err
    stats["levels"] = stats.get("levels", 0) + 1
    return problem, z


def collocation_start(ds, mesh: Mesh | None = None) -> tuple[Problem, np.ndarray]:
    """(problem, z) of a previous :func:`granpde.solve_steady` result, a warm
    start: on ``mesh`` if given, else on its own mesh for a collocation result
    on its nodes, else on a uniform mesh through the result's interpolant.

    Raises:
        ValueError: ``ds`` is not a steady result.
    """
    spline = SteadyInterpolant(ds)
    p = Params.from_attrs(ds.attrs)
    if mesh is not None:
        w = spline.U.derivative()(mesh.nodes)
        phi = spline.phi(mesh.nodes)
    elif "element_edges" in ds.attrs:
        mesh = Mesh(
            np.atleast_1d(np.asarray(ds.attrs["element_edges"])),
            int(ds.attrs["degree"]),
        )
        w, phi = ds["dU_dy"].values, ds["phi"].values
    else:
        mesh = Mesh(
            np.linspace(-1.0, 1.0, COLD_MESH[0] + 1),
            COLD_MESH[1],
        )
        w = spline.U.derivative()(mesh.nodes)
        phi = spline.phi(mesh.nodes)
    Q = spline.phi.antiderivative()(mesh.nodes)
    R = (Q[-1] - Q) * (2.0 * p.N / (Q[-1] - Q[0]))  # R(-1) = 2N exactly
    c1 = float(model.tau(w[-1], phi[-1], p.B31, p.B32, p.k))
    c2 = float(model.Tyy(w[-1], phi[-1], p.Bp, p.Br, p.c_normal, p.S, p.phi_c))
    problem = make_problem(p, mesh)
    return problem, np.concatenate([R, w, np.maximum(phi, 1e-300), [c1, c2]])


def _collocation_solution(p: Params, s: SteadySettings, warm):
    """The collocation :class:`~granpde.steady.collocation.Solution` of ``p``:
    the adaptive solve's start (warm, cold, continued), where that fails
    (not at the continuation's early stop, status 5) and
    ``s.continuation`` allows it the last resort :func:`_bvp_first_guess`,
    then the refinement to ``s.tol``.

    Raises:
        CollocationError: no solution; after a failed last resort its reason
            and the cold solve's before it.
    """
    run = AdaptiveSolve(p, s)
    try:
        start = run.start(warm)
    except CollocationError as failure:
        if not run.settings.continuation or failure.status == STATUS_UNPHYSICAL:
            raise
        try:
            start = _bvp_first_guess(
                p, run.stats, run.degree, run.settings, run.stalled
            )
        except CollocationError as err:
            # the last resort's reason, and the cold solve's before it
            msg = f"{err}; the cold solve before it: {failure}"
            raise run.located(CollocationError(msg, err.status), 0) from None
    return run.refine(*start)


def _solve_collocation(p: Params, s: SteadySettings, y, initial) -> xr.Dataset:
    """:func:`solve_steady` by spectral-element collocation
    (:mod:`granpde.steady.collocation`)."""
    start = time.perf_counter()
    warm = None
    if initial is not None:
        try:
            warm = collocation_start(initial)
        except ValueError as err:
            msg = f"initial must be a solve_steady Dataset: {err}"
            raise ValueError(msg) from err
    try:
        sol = _collocation_solution(p, s, warm)
    except CollocationError as err:
        reason = f"{err} (status {err.status}, {err.nodes} nodes"
        if err.continuation_steps:
            reason += f", after {err.continuation_steps} continuation steps"
        raise SteadyStateError(
            p, reason + ")", err.status, err.nodes, err.continuation_steps
        ) from None
    elapsed = time.perf_counter() - start
    problem, z = sol.problem, sol.z
    mesh = problem.mesh
    nodes = problem.interpolant(z)
    diagnostics = {
        "solver": "granpde.steady.collocation (spectral elements, Newton)",
        **s.attrs(),
        "nodes": int(mesh.size),
        "elements": int(mesh.elements),
        "max_residual": float(np.max(np.abs(problem.residual(z)))),
        "error_estimate": float(sol.error_estimate),
        "newton_iterations": int(sol.newton_iterations),
        "continuation_steps": int(sol.continuation_steps),
        "converged": 1,
        "wall_time": elapsed,
    }
    if y is None:
        y = mesh.nodes
        values = nodes
        diagnostics.update(element_edges=mesh.edges.copy(), degree=int(mesh.degree))
    else:
        v = mesh.evaluate(
            np.vstack([nodes[k] for k in ("U", "dU_dy", "phi", "dphi_dy")]), y
        )
        values = dict(zip(("U", "dU_dy", "phi", "dphi_dy"), v, strict=True))
    ds = make_profile_dataset(
        p,
        y,
        values["U"],
        values["phi"],
        values["dU_dy"],
        values["dphi_dy"],
        diagnostics,
    )
    ds.attrs["status"] = check_physical(nodes["phi"], "solve_steady")
    if not sol.reached:
        msg = (
            f"solve_steady: tol={s.tol:g} not reached: the error estimate "
            f"stops at {sol.error_estimate:.1e}, what round-off allows here "
            "(round-off amplified by the conditioning of the Newton system; "
            "docs/steady.md)"
        )
        warnings.warn(msg, ToleranceWarning, stacklevel=caller_stacklevel())
    return ds
