"""The branch driver: :func:`branch`, its arguments checked, the fast part
and the traced segments joined, and the pseudo-arclength continuation
(:func:`granpde.analysis.continuation.trace`) one segment per mesh.

The module is not named ``branch``: :mod:`granpde.analysis.branch` (the
package) has the function :func:`branch` as its attribute ``branch``, and a
submodule of that name would shadow it once imported.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import xarray as xr

from ...core.checks import (
    SettingsError,
    check_branch,
    real,
)
from ...core.errors import BranchError, NumericalError
from ...core.params import (
    ParameterWarning,
    Params,
    outside_unit_interval,
    warn_outside_unit_interval,
)
from ...settings.steady import SteadySettings
from ..continuation import (
    STATUS,
    ContinuationResult,
    check_max_points,
    check_step,
    trace,
)
from . import fast as fast_part
from .base import (
    MAX_TIME,
    _Budget,
    _failed,
    _ParameterAt,
    make_steady_problem,
)
from .dataset import _dataset
from .fast import _fast_points, _one_point, _Point, _residual
from .finite_volume import FiniteVolumeSteady, _grid_cells

__all__ = [
    "branch",
    "MAX_VALUE",
]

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
        settings: steady solver settings (collocation: the start solve; a
            SteadySettings of method bvp is a ValueError).
        method: the steady discretisation, one of :data:`METHODS` ("auto":
            collocation if available, else finite volumes), or a steady
            problem object with the same interface.
        n: cells of the finite-volume discretisation (default 256); given
            with another method, it is ignored with an
            :class:`~granpde.core.errors.IgnoredOptionWarning`, as ``settings``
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
        # the fast part's first step: at most its largest one by default (read
        # from its module at the call: one value, patched there in the tests)
        ds = first if step is not None else fast_part.FAST_MAX_STEP * abs(stop - start)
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
    ok = ~outside_unit_interval(phi)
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
    warn_outside_unit_interval(
        f"branch in {name}: phi leaves",
        bad,
        ok.size,
        f" (points {_ranges(bad)}, {name} from {values.min():.6g} to "
        f"{values.max():.6g}; min phi {phi.min():.4g}, max {phi.max():.4g})",
        "outside the model's physical range, marked physical = 0 in the Dataset",
    )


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


def _traced(problem, at, state, ends, max_points, budget):
    """The branch from a point on by pseudo-arclength continuation
    (:func:`trace`), one segment per mesh: where a point needs a new mesh
    (``problem.needs_remesh``) the segment ends, the point is re-solved on a
    new one (``problem.start``) and the next segment goes on from it in the
    same sense, its first step the one the last segment would have taken
    next (``ContinuationResult.step``).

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
        left = max_points - sum(r.p.size - 1 for _, r in segments)
        if left < 2:
            # a re-mesh at the last point allowed: its re-solve would be the
            # only point of the next segment (trace needs max_points >= 2)
            return segments, _failed(f"{STATUS[2]}: last point {at.name}={value:.10g}")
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
            max_points=left,
            bounds=(min(start, stop), max(start, stop)),
            direction=direction,
            callback=remesh,
            factorize=getattr(problem, "factorize", None),
            name=at.name,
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
        # re-solve on a new mesh at the last point and go on in the same sense,
        # with the step the segment would have taken next (from the first
        # step again, the dilute corner's segments of two points each began
        # with a rejected step)
        value = float(res.p[-1])
        direction = float(res.tangent[-1, -1]) or direction
        if res.step > 0.0:  # (not NaN)
            first = min(res.step, abs(stop - start) / 4)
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
