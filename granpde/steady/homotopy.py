"""Parameter homotopies: the easy neighbour of a hard parameter set, and the
path between them.

Both steady methods (:mod:`granpde.steady.solve`'s solve_bvp path and
:mod:`granpde.steady.collocation`) reach hard parameters (S in the thousands, strong
normal stresses, steep compaction) by continuation from a nearby parameter set
that converges from the uniform first guess; this module is the one home of
that neighbour, of the path to the target and of the loop along it
(:func:`follow`), which each method calls with its own solve and step
limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..core.params import Params

__all__ = [
    "EASY",
    "LOG_CONTINUED",
    "Path",
    "easy_params",
    "follow",
    "interpolate_params",
]

#: parameters pulled towards these "easy" values to start a continuation
EASY = {"S": 100.0, "c_normal": 3.0, "Br": -10.0, "k": 10.0, "G": 2.5, "Bp": -1.0}
#: parameters continued in log space (positive scales) rather than linearly
LOG_CONTINUED = ("S", "k", "G")


def interpolate_params(easy: Params, target: Params, s: float) -> Params:
    """The point ``s`` in [0, 1] of the path from ``easy`` to ``target``
    (linear, or linear in log for the positive scales of LOG_CONTINUED)."""
    changes = {}
    for name in ("S", "k", "G", "Br", "M1", "M2", "Bp"):
        a, b = getattr(easy, name), getattr(target, name)
        if a == b:
            continue
        if name in LOG_CONTINUED and a > 0 and b > 0:
            changes[name] = math.exp((1 - s) * math.log(a) + s * math.log(b))
        elif name == "Bp" and a < 0 and b < 0:
            # linear in 1 / Bp: the dilute top layer's e-folding rate is
            # G cos(alpha) / |Bp|, so its log-scale moves evenly along s
            changes[name] = 1.0 / ((1 - s) / a + s / b)
        else:
            changes[name] = (1 - s) * a + s * b
    return target.replace(**changes) if changes else target


def easy_params(p: Params, *, pressure: bool = False) -> Params:
    """A nearby parameter set that converges from the first guess.

    Args:
        p: the target.
        pressure: also raise a weak compaction pressure, |Bp| < 1, to
            ``EASY["Bp"]`` (collocation: with Bp = -0.2 and G = 10 the top
            layer is exponentially dilute, phi ~ 1e-15, and no cold start
            converges; solve_bvp's path keeps Bp, as it always did).
    """
    changes = {}
    if pressure and p.Bp > EASY["Bp"]:
        changes["Bp"] = EASY["Bp"]
    if p.S > EASY["S"]:
        changes["S"] = EASY["S"]
    if p.k > EASY["k"]:
        changes["k"] = EASY["k"]
    if p.G > EASY["G"]:
        changes["G"] = EASY["G"]
    if p.Br < EASY["Br"]:
        changes["Br"] = EASY["Br"]
    if p.c_normal > EASY["c_normal"]:
        # keep M1 (it enters only N1); lower M2 so that 2 M1 + M2 = 3
        changes["M2"] = EASY["c_normal"] - 2 * p.M1
    return p.replace(**changes)


@dataclass(frozen=True)
class Path:
    """Where :func:`follow` ended.

    Attributes:
        state: the solution at ``s`` (the start's if no step was accepted).
        s: the last accepted point of the path (1: the target).
        steps: the step counter at the end (started at ``follow``'s ``steps``).
        reached: whether ``s`` is 1.
    """

    state: Any
    s: float
    steps: int
    reached: bool


def follow(
    easy: Params,
    target: Params,
    state: Any,
    attempt: Callable[[Params, Any], Any],
    *,
    max_steps: int,
    min_step: float,
    steps: int = 0,
    first_step: float = 0.25,
) -> Path:
    """The continuation loop from ``easy`` (solved: ``state``) to ``target``.

    Each step tries the point ``s + step`` of :func:`interpolate_params`'s
    path by ``attempt(params, state)``, which returns the new state or None
    (no solution there). A success doubles the step (at most 1), a failure
    halves it; a step clipped at the target fails
    again (the solvers are deterministic), so it is halved until the trial
    point moves. The loop
    gives up when the step falls below ``min_step`` or the step counter
    (incremented before each step) exceeds ``max_steps``.

    Args:
        easy: the start of the path.
        target: its end.
        state: the solution at ``easy``.
        attempt: the solve of one step.
        max_steps: the largest step count.
        min_step: the smallest step in s.
        steps: the counter's start (solve_bvp counts the solve at ``easy``).
        first_step: the first step in s.

    Returns:
        The :class:`Path`: its last accepted state and point, the counter.
    """
    s, step = 0.0, first_step
    while s < 1.0:
        s_try = min(1.0, s + step)
        trial = interpolate_params(easy, target, s_try)
        steps += 1
        if steps > max_steps:
            return Path(state, s, steps, False)
        new = attempt(trial, state)
        if new is None:
            step /= 2
            while s + step >= 1.0 and step >= min_step:
                step /= 2
            if step < min_step:
                return Path(state, s, steps, False)
            continue
        # a success doubles the step, also right after a failure (keeping
        # the step there took 10-30 % fewer steps on the stress paths with
        # failures, but moved the round-off of the path's end: the packed
        # front beside a dilute layer, S = 1000, 2M1 + M2 = 100, alpha = 90,
        # G = 10, N = 0.4, Br = -1000, k = 1000, ended at an estimate of
        # 2.3e-10 above tol 1e-10 instead of 5.6e-11)
        state, s, step = new, s_try, min(2 * step, 1.0)
    return Path(state, s, steps, True)
