"""The adaptive collocation solve: start, refinement, error estimate.

:func:`solve_z` solves one parameter set to the error ``tol``: a cold Newton
solve on a uniform mesh (or a neighbour's solution, or a continuation from
easier parameters: :func:`granpde.steady.homotopy.follow`) locates the
features, meshes fitted to them are solved, then the degree is raised and
elements are split until the difference to degree + 4 plus the round-off
part is below ``tol``. :class:`AdaptiveSolve` is the same solve in its two
halves, for :func:`granpde.solve_steady`'s last resort between them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NoReturn

import numpy as np

from ...core.errors import STATUS_NODE_LIMIT, STATUS_UNPHYSICAL, CollocationError
from ...core.params import Params
from ...settings.steady import CONTINUATION_STEPS, SteadySettings
from ..homotopy import EASY, easy_params, follow, interpolate_params
from .adapt import (
    _at_peak,
    _features,
    _needed_degree,
    _split_dilute,
    _tails,
    element_differences,
    make_mesh,
    roundoff_estimate,
)
from .element import Mesh
from .problem import Problem, first_guess, make_problem, newton

__all__ = ["COLD_MESH", "AdaptiveSolve", "Solution", "Stalled", "solve_z"]

#: degree of the first (cold) solve and of the adapted meshes
#: (elements, degree) of the uniform mesh of a cold start
COLD_MESH = (8, 12)
_DEGREE = 12
#: Newton iterations of a cold start before continuation takes over
_COLD_ITERATIONS = 20
_DEGREE_STEP = 4
#: highest degree of the adaptive solve; beyond it elements are split
_MAX_DEGREE = 24
#: the estimate never claims less than this (round-off of the local solves)
_ESTIMATE_FLOOR = 2e-14
#: the continuation's shortest step in s (:func:`granpde.steady.homotopy.follow`;
#: at most SteadySettings.continuation_steps steps)
_CONTINUATION_MIN_STEP = 1 / 256


@dataclass
class Solution:
    """A converged collocation solve: its problem, z and how it was reached.

    Attributes:
        problem: the :class:`Problem` (mesh, parameters) of ``z``.
        z: the converged unknowns.
        error_estimate: estimate of max(|U - U*| / max|U*|, |phi - phi*|).
        newton_iterations: Newton iterations of every solve together.
        continuation_steps: continuation solves (0 if the direct solve worked).
        levels: meshes solved on (the error estimate's included).
        reached: whether ``error_estimate`` is below the tolerance (False:
            Newton's corrections stalled at round-off and the estimate
            stopped falling above it).
        estimate_level: (problem, z) of the solve at degree + 4 on the same
            edges that the error estimate compared with (None where the
            solve ended at an earlier best level, ``reached`` False): the
            sensitivity's estimate reuses it
            (:func:`granpde.analysis.sensitivity.collocation.collocation_sensitivities`).
    """

    problem: Problem
    z: np.ndarray
    error_estimate: float
    newton_iterations: int = 0
    continuation_steps: int = 0
    levels: int = 0
    reached: bool = True
    estimate_level: tuple[Problem, np.ndarray] | None = None


def _adapted(problem: Problem, z: np.ndarray, params: Params, degree: int, stats):
    """Re-solve on meshes fitted to the solution's features (twice at most,
    until the features stop moving)."""
    feats = _features(problem, z, params)
    for _ in range(3):
        mesh = _split_dilute(make_mesh(feats, degree), problem, z)
        new = make_problem(params, mesh)
        z = newton(new, problem.transfer(z, new), params, stats=stats)
        problem = new
        stats["levels"] = stats.get("levels", 0) + 1
        moved = _features(problem, z, params)
        same = len(moved) == len(feats) and all(
            abs(a[0] - b[0]) < b[1] and 1 / 3 < a[1] / b[1] < 3.0
            for a, b in zip(moved, feats, strict=True)
        )
        feats = moved
        if same:
            break
    return problem, z


def _direct(params: Params, stats, degree: int = _DEGREE) -> tuple[Problem, np.ndarray]:
    """Cold Newton solves on the uniform mesh from the two first guesses of
    :func:`first_guess` (the sedimented one first where gravity exceeds the
    homotopy's easy value, since there the uniform one fails), then the
    meshes fitted to the solution."""
    mesh = Mesh(np.linspace(-1.0, 1.0, COLD_MESH[0] + 1), COLD_MESH[1])
    problem = make_problem(params, mesh)
    shapes = ["uniform", "sedimented"]
    if params.G > EASY["G"]:
        shapes.reverse()
    for shape in shapes:
        try:
            # a cold start that needs more than this is cheaper by continuation
            z = newton(
                problem,
                first_guess(problem, params, shape),
                params,
                # to round-off, as every level: the features, and so the
                # meshes, must be smooth functions of the parameters (a cold
                # solve stopped at a correction of 1e-4 put noise into the
                # finite differences of solve_steady in the parameters)
                max_iterations=_COLD_ITERATIONS,
                stats=stats,
            )
            break
        except CollocationError:
            if shape == shapes[-1]:
                raise
    stats["levels"] = stats.get("levels", 0) + 1
    return _adapted(problem, z, params, degree, stats)


def _continued(
    params: Params,
    stats,
    degree: int = _DEGREE,
    max_steps: int = CONTINUATION_STEPS,
    min_step: float = _CONTINUATION_MIN_STEP,
) -> tuple[Problem, np.ndarray] | Stalled | None:
    """From easier parameters (:func:`granpde.steady.homotopy.easy_params`) to params,
    re-fitting the mesh at every step (:func:`granpde.steady.homotopy.follow`;
    its steps counted in ``stats["continuation"]``).

    Returns:
        (problem, z) at ``params``; where the path stopped short of them
        with phi in [0, 1], where it stopped (:class:`Stalled`); None where
        ``params`` are the easy ones or no step was accepted.

    Raises:
        CollocationError: status 5 where phi had left [0, 1] on the way
            (:func:`_gave_up`).
    """
    easy = easy_params(params, pressure=True)
    if easy == params:
        return None
    start = _direct(easy, stats, degree)

    def attempt(trial: Params, state):
        problem, z = state
        try:
            new = make_problem(trial, problem.mesh)
            zt = newton(new, z.copy(), trial, stats=stats)
            return _adapted(new, zt, trial, degree, stats)
        except CollocationError:
            return None

    path = follow(
        easy,
        params,
        start,
        attempt,
        max_steps=max_steps,
        min_step=min_step,
        steps=stats.get("continuation", 0),
    )
    stats["continuation"] = path.steps
    if path.reached:
        return path.state
    if path.s == 0.0:
        return None
    problem, z = path.state
    outside = _outside(path.state)
    if outside is not None:
        _gave_up(path.s, *outside)
    return Stalled(interpolate_params(easy, params, path.s), path.s, problem, z)


def _outside(state: tuple[Problem, np.ndarray]) -> tuple[float, float] | None:
    """(min phi, max phi) of a solution with phi outside [0, 1], else None."""
    problem, z = state
    phi = problem.split(z)[2]
    lo, hi = float(np.min(phi)), float(np.max(phi))
    return (lo, hi) if lo < 0.0 or hi > 1.0 else None


@dataclass(frozen=True)
class Stalled:
    """Where a collocation continuation stopped short of its target with a
    physical solution: the last resort continues from here
    (:func:`granpde.solve_steady`).

    Attributes:
        params: the parameters of the path's last solution.
        s: their point on the path from the easy parameters (0 to 1).
        problem: its :class:`Problem`.
        z: its unknowns.
    """

    params: Params
    s: float
    problem: Problem
    z: np.ndarray


def _gave_up(s: float, lo: float, hi: float) -> NoReturn:
    """The end of a continuation that did not reach its target where its
    last solution has phi outside [0, 1]: the early stop (status 5): the
    path has left the model's physical range, and solve_bvp's last resort,
    which costs up to its budget, finds at best the same unphysical branch
    (stress: S = 3000, 2M1 + M2 = 30, alpha = 45, G = 10, N = 0.4,
    Br = -0.1, k = 1000 found max phi = 5.6 after 4.9-7.7 s in all; now
    0.3 s). A path that reaches its target with phi outside [0, 1] returns
    that profile: the model's answer, outside its physical range."""
    msg = (
        f"phi leaves [0, 1] along the continuation (phi from {lo:.3g} to "
        f"{hi:.3g} at s = {s:.3g} of the path from the easy parameters), "
        "which then stopped: no physical solution on this path"
    )
    raise CollocationError(msg, STATUS_UNPHYSICAL)


def solve_z(
    params: Params,
    settings: SteadySettings | float | None = None,
    *,
    initial: tuple[Problem, np.ndarray] | None = None,
    **overrides,
) -> Solution:
    """The adaptive collocation solve of ``params`` to the error ``settings.tol``.

    A cold Newton solve on a uniform mesh (or ``initial``'s solution) locates
    the features; meshes fitted to them are solved next; then the degree is
    raised by 4 (on the same edges) until the difference to the next degree,
    which is the error estimate of the lower one, is below ``tol``. Elements
    that still dominate after degree 24 are split instead. The two halves
    are :meth:`AdaptiveSolve.start` and :meth:`AdaptiveSolve.refine`
    (:func:`granpde.solve_steady` puts its last resort between them).

    Args:
        params: the parameters.
        settings: the :class:`~granpde.SteadySettings` (``tol``, ``max_nodes``,
            ``continuation``; default ``SteadySettings()``); a number is a
            shorthand for ``SteadySettings(tol=number)``.
        initial: (problem, z) of a neighbouring solution, tried first.
        **overrides: fields of :class:`~granpde.SteadySettings`.

    Returns:
        The :class:`Solution`; ``reached`` is False where Newton's corrections
        stalled at round-off and the estimate stopped falling above ``tol``
        (it is then the estimate of the best level).

    Raises:
        CollocationError: with ``status`` 1 (node limit), 2, 3, 4 or 5 (see
            :class:`granpde.core.errors.SteadyStateError`), ``nodes`` and
            ``continuation_steps``.
        SettingsError: a bad setting; TypeError: ``settings`` of another type.
    """
    run = AdaptiveSolve(params, settings, **overrides)
    return run.refine(*run.start(initial))


class AdaptiveSolve:
    """One adaptive collocation solve in its two halves, sharing its counts.

    :meth:`start` finds a first solution on meshes fitted to its features
    (from ``initial``, cold, or by continuation); :meth:`refine` raises the
    degree and splits elements until the error estimate is below ``tol``.
    A caller may find the start otherwise where :meth:`start` fails (the
    last resort of :func:`granpde.solve_steady`: a loose solve_bvp answer)
    and refine from there.

    Args:
        params: the parameters.
        settings: as in :func:`solve_z`.
        **overrides: fields of :class:`~granpde.SteadySettings`.

    Attributes:
        params: the parameters.
        settings: the collocation settings.
        stats: the counts of the solve (``newton``, ``levels``,
            ``continuation``, ``nodes``, ...).
        degree: the degree of the fitted meshes of the start.
        stalled: where a failed :meth:`start`'s continuation stopped short
            of ``params`` with a physical solution (:class:`Stalled`), else
            None.
    """

    def __init__(self, params: Params, settings=None, **overrides):
        self.params = params
        self.settings = _collocation_settings(settings, overrides)
        self.stats: dict = {}
        self.stalled: Stalled | None = None
        s = self.settings
        self.degree = _DEGREE if s.tol >= 1e-8 else _DEGREE + _DEGREE_STEP

    def start(
        self, initial: tuple[Problem, np.ndarray] | None = None
    ) -> tuple[Problem, np.ndarray]:
        """(problem, z) on meshes fitted to the features: from ``initial``,
        cold, or by continuation (with ``settings.continuation``), the first
        that converges.

        Raises:
            CollocationError: none converged (``nodes`` 0): the cold solve's
                reason, or the continuation's; status 5 is the
                continuation's early stop (phi left [0, 1] on the way).
                Where the continuation stopped short with phi in [0, 1],
                :attr:`stalled` says where.
        """
        params, s, stats = self.params, self.settings, self.stats
        self.stalled = None
        if initial is not None:
            try:
                old, zo = initial
                problem = make_problem(params, old.mesh)
                z = newton(problem, zo.copy(), params, stats=stats)
                # at most the cold solve's degree: refinement only splits, so
                # from a degree-24 mesh it grew to 32261 unknowns where a cold
                # solve needs 1085 (the dilute corner M2=94, alpha=90, G=10)
                degree = min(old.mesh.degree, self.degree)
                return _adapted(problem, z, params, degree, stats)
            except CollocationError:
                pass
        try:
            return _direct(params, stats, self.degree)
        except CollocationError as err:
            failure = err
        if s.continuation:
            try:
                out = _continued(
                    params, stats, self.degree, max_steps=s.continuation_steps
                )
            except CollocationError as err:
                if err.status == STATUS_UNPHYSICAL:
                    # the early stop: no last resort (see _gave_up)
                    raise self.located(err, 0) from None
                out, failure = None, err
            if isinstance(out, Stalled):
                self.stalled = out
            elif out is not None:
                return out
        raise self.located(failure, 0) from None

    def refine(self, problem: Problem, z: np.ndarray) -> Solution:
        """The :class:`Solution` from a started (problem, z) (:func:`_refine`).

        Raises:
            CollocationError: a Newton failure on a refined mesh (``nodes``:
                that mesh's), or the node limit (status 1).
        """
        try:
            return _refine(self.params, self.settings, self.stats, problem, z)
        except CollocationError as err:
            # a Newton failure on a refined mesh: the nodes of that mesh
            if err.nodes is None:
                raise self.located(err, self.stats.get("nodes", problem.M)) from None
            raise

    def located(self, err: CollocationError, nodes: int) -> CollocationError:
        """``err`` with its ``nodes`` and this solve's continuation steps."""
        err.nodes = int(nodes)
        err.continuation_steps = self.stats.get("continuation", 0)
        return err


def _collocation_settings(settings, overrides: dict) -> SteadySettings:
    """The SteadySettings of :func:`solve_z` (method collocation)."""
    if isinstance(settings, int | float) and not isinstance(settings, bool):
        settings = SteadySettings(tol=float(settings))  # a bare tol
    elif settings is not None and not isinstance(settings, SteadySettings):
        msg = (
            f"solve_z: settings must be a granpde.SteadySettings or a tol, "
            f"got {type(settings).__name__}"
        )
        raise TypeError(msg)
    s = SteadySettings.resolve(settings, "solve_z", **overrides)
    return s if s.method == "collocation" else s.replace(method="collocation")


#: refinement levels without halving the estimate after which, once Newton's
#: corrections have stalled at round-off, the estimate is taken as its floor
_STAGNANT_LEVELS = 4
#: the largest estimate accepted as a round-off floor (above: refine on, up
#: to the node limit)
_FLOOR = 1e-6
#: an estimate below this that does not halve over this many levels is the
#: round-off plateau of the differences themselves (evaluation and
#: summation, which the Newton correction does not see)
_PLATEAU = 1e-12
_PLATEAU_LEVELS = 2


def _refine(params, s: SteadySettings, stats, problem, z) -> Solution:
    """Degree raised, then elements split, until the estimate is below tol.

    The estimate is the truncation part (the difference to degree + 4 on
    the same edges) plus the round-off part (:func:`roundoff_estimate`). An
    estimate that stops halving at round-off (below ``_PLATEAU`` for two
    levels, or below ``_FLOOR`` for four where Newton stalled) ends the
    solve at the best level with ``reached`` False (a ToleranceWarning in
    solve_steady): a finer mesh cannot lower it (tol = 1e-16 refined the
    base case to the node limit).
    """
    best, stale = None, 0
    while True:
        mesh = problem.mesh
        if mesh.elements * (mesh.degree + _DEGREE_STEP) + 1 > s.max_nodes:
            _node_limit(
                s, stats, mesh, mesh.elements * (mesh.degree + _DEGREE_STEP) + 1
            )
        fine = make_problem(params, Mesh(mesh.edges, mesh.degree + _DEGREE_STEP))
        stats["nodes"] = fine.M
        zf = newton(fine, problem.transfer(z, fine), params, stats=stats)
        stats["levels"] = stats.get("levels", 0) + 1
        trunc = float(np.max(element_differences(problem, z, fine, zf)))
        noise = max(
            roundoff_estimate(problem, z, params), roundoff_estimate(fine, zf, params)
        )
        est = max(trunc + noise, _ESTIMATE_FLOOR)
        if est <= s.tol:
            return _solution(problem, z, est, stats, estimate_level=(fine, zf))
        if best is None or est < 0.5 * best[0]:
            best, stale = (est, problem, z), 0
        else:
            stale += 1
        if stale >= _PLATEAU_LEVELS and best[0] <= _PLATEAU:
            # the differences at their round-off plateau (base case at
            # tol = 1e-16: 3.7e-14 from 545 to 139425 nodes, then the node
            # limit): the best level, reached=False
            return _solution(best[1], best[2], best[0], stats, reached=False)
        if stats.get("stalled") and stale >= _STAGNANT_LEVELS and best[0] <= _FLOOR:
            # round-off amplified by the conditioning bounds the error: the
            # best level, honestly estimated, is as good as it gets
            return _solution(best[1], best[2], best[0], stats, reached=False)
        problem, z = _next_mesh(params, s, stats, problem, z, fine, zf)


def _node_limit(s: SteadySettings, stats, mesh: Mesh, needed: int):
    """The CollocationError (status 1) of a next mesh above max_nodes; its
    nodes are those of the last mesh solved (never more than max_nodes)."""
    msg = (
        f"the error estimate needs more than max_nodes={s.max_nodes} nodes "
        f"(the next mesh has {needed}; the last one solved {mesh.size})"
    )
    raise CollocationError(
        msg, STATUS_NODE_LIMIT, mesh.size, stats.get("continuation", 0)
    )


def _next_mesh(params, s: SteadySettings, stats, problem, z, fine, zf):
    """The next level: the finer degree, or elements split (those that decay
    too slowly to reach tol below the maximum degree at once)."""
    mesh = problem.mesh
    # elements whose coefficients decay too slowly to reach tol below the
    # maximum degree (an unresolved corner inside them) are split now:
    # raising the degree of every element first would cost a level per
    # step and not resolve them
    tol = s.tol
    slow = np.flatnonzero(_needed_degree(fine, zf, tol) > _MAX_DEGREE)
    if mesh.degree + _DEGREE_STEP <= _MAX_DEGREE and slow.size == 0:
        return fine, zf
    # split the elements that do not resolve their own part: the errors of
    # U and R (so phi) are cumulative, integrals of local errors, and would
    # mark every element downstream of a bad one; the Chebyshev tail of each
    # element's phi and w is local
    local = _tails(problem, z)
    # the elements above tol / 10 and, in any case, the worst ones, with the
    # slow ones (alone, a tail of 1.4e-12 beside the base case's corner was
    # never split at tol = 1e-16 and its difference, 1.1e-13, taken for the
    # round-off plateau)
    bad = np.flatnonzero(local > min(0.1 * tol, 0.3 * float(np.max(local))))
    bad = np.union1d(bad, slow)
    mids = 0.5 * (mesh.edges[bad] + mesh.edges[bad + 1])
    edges = _at_peak(problem, z, params, np.sort(np.concatenate([mesh.edges, mids])))
    if (edges.size - 1) * mesh.degree + 1 > s.max_nodes:
        _node_limit(s, stats, mesh, (edges.size - 1) * mesh.degree + 1)
    new = make_problem(params, Mesh(edges, mesh.degree))
    return new, newton(new, problem.transfer(z, new), params, stats=stats)


def _solution(
    problem, z, est, stats, reached: bool = True, estimate_level=None
) -> Solution:
    return Solution(
        problem,
        z,
        max(est, _ESTIMATE_FLOOR),
        stats.get("newton", 0),
        stats.get("continuation", 0),
        stats.get("levels", 0),
        reached,
        estimate_level,
    )
