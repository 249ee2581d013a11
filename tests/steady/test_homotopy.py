"""granpde.steady.homotopy: the easy neighbour, the path and the loop along it."""

from __future__ import annotations

import math

import pytest

from granpde import Params
from granpde.steady.homotopy import easy_params, follow, interpolate_params

TARGET = Params(S=1000.0, k=1000.0, G=10.0)


def _trace(fails_above: float = math.inf):
    """An attempt that accepts every trial with S <= fails_above (its state:
    the trial's S), and the list of trials it saw."""
    seen = []

    def attempt(trial: Params, state):
        seen.append(trial.S)
        return trial.S if trial.S <= fails_above else None

    return attempt, seen


def test_a_sub_path_is_the_same_path():
    """Resuming at s0 (where another method's continuation stopped) and
    following to the target passes through the same parameters: each is
    linear, or linear in log, in s (to round-off)."""
    easy = easy_params(TARGET)
    s0 = 0.875
    mid = interpolate_params(easy, TARGET, s0)
    for t in (0.0, 0.25, 0.5, 1.0):
        a = interpolate_params(mid, TARGET, t)
        b = interpolate_params(easy, TARGET, s0 + t * (1 - s0))
        for name in ("S", "k", "G", "M2", "Br", "Bp"):
            assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-13)


def test_a_failing_path_halves_to_its_smallest_step():
    """Failures halve the step; below min_step the path ends where it was,
    neither reached nor stopped."""
    easy = easy_params(TARGET)
    attempt, seen = _trace(fails_above=500.0)
    path = follow(easy, TARGET, easy.S, attempt, max_steps=200, min_step=1 / 64)
    assert not path.reached
    assert path.state <= 500.0 and 0.0 < path.s < 1.0


def test_the_path_reaches_its_target():
    """Each success doubles the step: the path reaches the target, and its
    last trial is the target itself."""
    easy = easy_params(TARGET)
    attempt, seen = _trace()
    path = follow(easy, TARGET, easy.S, attempt, max_steps=50, min_step=1 / 256)
    assert path.reached and path.s == 1.0
    assert seen[-1] == pytest.approx(TARGET.S) and path.state == seen[-1]
    assert path.steps == len(seen) == 3  # s = 0.25, 0.75, 1
