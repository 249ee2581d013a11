"""The settings of the steady solver: :class:`SteadySettings` (``method``:
``collocation`` or ``bvp``, with the method-dependent ``tol``).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, ClassVar

from ..core.errors import IgnoredOptionWarning
from .fields import _FLAG, _UNIT, SettingsBase, _document, _in, _one_of, _Rule, _spec

__all__ = [
    "SteadySettings",
    "STEADY_METHODS",
    "FALLBACK_TIME",
    "FALLBACK_SOLVES",
    "CONTINUATION_STEPS",
]


#: default of SteadySettings.fallback_time, seconds: above the slowest last
#: resort that converges in the stress sample (S = 1000, 2M1 + M2 = 30,
#: alpha = 80, G = 10, N = 0.05, Br = -10, k = 1000), measured at 9-15 s quiet
#: and 49.5 s with both cores loaded
FALLBACK_TIME = 120.0
#: default of SteadySettings.fallback_solves, solve_bvp runs: more than twice
#: the most that a last resort converging in the stress sample needed (the
#: case above: 18 runs, 4 since its continuation resumes where collocation's
#: stalled; the documented 1e-6 case of docs/steady.md: 8; the stress case
#: whose last resort fails: 4)
FALLBACK_SOLVES = 40
#: default of SteadySettings.continuation_steps: the collocation's
#: continuation solves, failed ones included (the most in the stress sample:
#: 29, on a path that stops with phi outside [0, 1])
CONTINUATION_STEPS = 120

#: the steady methods: spectral-element collocation (the default) and scipy's
#: solve_bvp (the second opinion)
STEADY_METHODS = ("collocation", "bvp")


@_document
@dataclasses.dataclass(frozen=True, init=False)
class SteadySettings(SettingsBase):
    """Settings of the steady boundary-value solver (:func:`granpde.solve_steady`).

    ``tol`` depends on the method: for ``collocation`` it is the error itself,
    max(|U - U*| / max|U*|, |phi - phi*|), bounded by the result's
    ``attrs["error_estimate"]`` (default 1e-10); for ``bvp`` it is
    ``solve_bvp``'s tolerance on the relative collocation residual (default
    1e-7, errors below 1e-8 on the figure cases). ``tol=None`` means the
    method's default; ``replace(method=...)`` re-derives a tol that is the old
    method's default and keeps any other.

    Raises:
        SettingsError: an unknown field, or a value outside its range; the
            message names the field, the value and what is allowed.
    """

    method: str = _spec(
        "collocation",
        _one_of(STEADY_METHODS),
        "collocation: spectral elements with Newton, the error estimated against "
        "a higher degree (fast, accurate to tol); bvp: scipy's solve_bvp, 4th "
        "order with mesh refinement (a second opinion)",
    )
    tol: float = _spec(
        None,
        _UNIT,
        "collocation: the error max(abs(dU)/max abs(U), abs(dphi)) to reach (default "
        "1e-10); bvp: solve_bvp's tolerance on the relative collocation residual "
        "of the scaled state (default 1e-7, errors below 1e-8 on the figure cases)",
    )
    max_nodes: int = _spec(
        200_000,
        _in(41, 10_000_000, int),
        "largest mesh (number of nodes) the method may use",
    )
    continuation: bool = _spec(
        True, _FLAG, "if a direct solve fails, continue from easier parameters"
    )
    continuation_steps: int = _spec(
        CONTINUATION_STEPS,
        _in(1, 100_000, int),
        "budget of collocation's continuation in solves (steps tried, failed "
        "ones included): at it the continuation stops (method collocation; "
        "docs/steady.md)",
    )
    fallback_solves: int = _spec(
        FALLBACK_SOLVES,
        _in(1, 100_000, int),
        "budget of collocation's last resort in solve_bvp runs (its "
        "continuation steps and re-meshes included): at it the solve is a "
        "SteadyStateError of status 3 (method collocation; docs/steady.md)",
    )
    fallback_time: float = _spec(
        FALLBACK_TIME,
        _Rule(float, "positive seconds (inf: no budget)", lambda v: v > 0),
        "wall-time budget in seconds of collocation's last resort, the solve_bvp "
        "first guess tried after the cold solve and the continuation failed "
        "(method collocation; docs/steady.md)",
    )

    #: the method-dependent default of tol (None given means this)
    TOL: ClassVar[dict[str, float]] = {"collocation": 1e-10, "bvp": 1e-7}
    #: the budgets of collocation's continuation and last resort (with
    #: ``method="bvp"`` a value other than the default is an
    #: IgnoredOptionWarning)
    COLLOCATION_ONLY: ClassVar[tuple[str, ...]] = (
        "fallback_time",
        "fallback_solves",
        "continuation_steps",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.tol is None:
            object.__setattr__(self, "tol", self.TOL[self.method])
        if self.method != "bvp":
            return
        for name in self.COLLOCATION_ONLY:
            value = getattr(self, name)
            if value != self.spec(name).default:
                msg = (
                    f"{name}={value:g} does not apply to method='bvp' (it "
                    "budgets collocation's continuation or solve_bvp first guess)"
                )
                warnings.warn(msg, IgnoredOptionWarning, stacklevel=3)

    def _not_carried(self, values: dict[str, Any]) -> list[str]:
        """A tol that is the old method's default follows the method (decided
        by the values alone: equal settings replace alike)."""
        if values["method"] != self.method and self.tol == self.TOL[self.method]:
            return ["tol"]
        return []
