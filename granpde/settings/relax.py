"""The settings of the relaxation: :class:`RelaxSettings`, for
:func:`granpde.relax`, its solvers and trackers, and the analyses on the
finite-volume system (stability, branch, and sensitivity and fit with
``method="finite-volume"``).

Options that do not apply to the chosen relaxation method (``secant`` for
``ros2``, ``check_every`` for ``ptc``, frame options without a trajectory, ...)
are ``None`` after construction; giving one anyway raises
:class:`~granpde.core.errors.IgnoredOptionWarning` naming it, the way
``scipy.integrate.solve_ivp`` warns about extraneous options.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from collections.abc import Mapping
from typing import Any

from ..core.checks import MAX_CELLS, is_real, plain
from ..core.errors import IgnoredOptionWarning
from ..core.params import caller_stacklevel
from .fields import (
    _FLAG,
    _POSITIVE,
    _UNIT,
    SettingsBase,
    _conditional,
    _document,
    _in,
    _Rule,
    _spec,
)
from .pypde import _PYPDE_UNUSABLE, pypde_methods, solver_class, solver_option_names

__all__ = ["RelaxSettings", "RELAX_METHODS", "MAX_STEPS"]

#: granpde's compiled relaxation methods (py-pde's own are "py-pde:NAME")
RELAX_METHODS = ("ros2", "ptc")
#: largest max_steps (a step costs microseconds at least: 1e9 steps are hours)
MAX_STEPS = 1_000_000_000


def _check_every_ok(value: Any) -> bool:
    if is_real(value):
        return math.isfinite(value) and value > 0
    return (
        isinstance(value, tuple)
        and len(value) == 2
        and all(is_real(v) and math.isfinite(v) for v in value)
        and value[0] > 0
        and value[1] > 1
    )


#: the spec of a field that applies to the compiled methods only, to ptc only,
#: to py-pde's methods only, or only with a trajectory (None elsewhere)
_compiled = functools.partial(_spec, methods=RELAX_METHODS)
_ptc = functools.partial(_spec, methods=("ptc",))
_pypde = functools.partial(_spec, methods=("py-pde",))
_frames = functools.partial(_spec, trajectory=True)


@_document
@dataclasses.dataclass(frozen=True, init=False)
class RelaxSettings(SettingsBase):
    """Settings of the relaxation (:func:`granpde.relax`).

    ``method=None`` (the default) means "automatic": ``ros2`` with a
    trajectory, ``ptc`` without one (only the final state is kept: the fastest
    path to it); :attr:`resolved_method` is the method that runs. The value
    ``None`` is stored as given, so ``RelaxSettings(method="ros2")`` is not
    equal to ``RelaxSettings()``: the first stays ros2 after
    ``replace(keep_trajectory=False)``, the second becomes ptc.

    Fields that apply only to some methods or only with a trajectory are
    ``None`` where they do not apply and their default where they do. A value
    given where it does not apply is dropped with an
    :class:`IgnoredOptionWarning` that names it.

    Raises:
        SettingsError: an unknown field, or a value outside its range.
    """

    n: int = _spec(
        256,
        _Rule(int, f"an integer in [4, {MAX_CELLS}]", lambda v: 4 <= v <= MAX_CELLS),
        "number of cells across the gap",
    )
    method: str | None = _spec(
        None,
        _Rule(str, "'ros2', 'ptc' or 'py-pde:NAME'"),
        "ros2: adaptive L-stable Rosenbrock, time-accurate; ptc: pseudo-transient "
        "continuation, fastest to the steady state, path not a trajectory; "
        "py-pde:NAME: one of py-pde's own solvers, for comparison; default: "
        "automatic, ros2 with a trajectory and ptc without one",
    )
    tol: float = _spec(
        1e-8, _UNIT, "steady when the relative residual of both balances is below this"
    )
    rtol: float | None = _compiled(
        1e-3, _UNIT, "ROS2 time-step error tolerance, also of ptc's fallback to ROS2"
    )
    atol: float | None = _compiled(
        1e-8, _POSITIVE, "ROS2 absolute error tolerance, also of ptc's fallback to ROS2"
    )
    t_max: float = _spec(1e12, _POSITIVE, "give up if not steady by this time")
    dt: float = _spec(
        1e-3, _POSITIVE, "first time step (also of ptc's fallback to ROS2)"
    )
    max_steps: int | None = _compiled(
        1_000_000,
        _in(1, MAX_STEPS, int),
        "give up after this many steps (factorisations for ptc)",
    )
    mobility: float = _spec(
        1.0,
        _POSITIVE,
        "scale of the particle mobility m(phi) = mobility * phi (pseudo-time)",
    )
    keep_trajectory: bool = _spec(
        True, _FLAG, "store frames along t (else only the final state)"
    )
    frames_per_decade: float | None = _frames(
        10.0, _in(0.1, 1000), "stored frames per decade of time"
    )
    t_first: float | None = _frames(
        1e-2, _POSITIVE, "time of the first stored frame after 0"
    )
    max_frames: int | None = _frames(
        200, _in(2, 100_000, int), "at most this many frames, the final one included"
    )
    flush_interval: float = _spec(
        1.0,
        _Rule(float, ">= 0 and finite", lambda v: 0 <= v < math.inf),
        "seconds of wall time between flushes of the output file",
    )
    check_every: float | tuple | None = _pypde(
        0.1,
        _Rule(
            object,
            "a positive interval or a pair (t_first > 0, factor > 1)",
            _check_every_ok,
        ),
        "steady/blow-up check interval in time, or (t_first, factor) for "
        "geometric checks",
    )
    solver_options: tuple | None = _pypde(
        (),
        _Rule(tuple, "a tuple of (name, value) pairs"),
        "further keyword options of py-pde's solver class, as (name, value) "
        "pairs (e.g. adaptive, or scipy's method)",
    )
    dt_min: float | None = _compiled(
        1e-14, _POSITIVE, "smallest time step: a step below it is a blow-up"
    )
    dt_max: float | None = _compiled(
        1e8, _POSITIVE, "largest time step (ptc reaches Newton steps at it)"
    )
    continuation_start: float | None = _ptc(
        3.0,
        _POSITIVE,
        "compaction steepness S of the first continuation stage (no "
        "continuation if the problem's S is not larger)",
    )
    continuation_ratio: float | None = _ptc(
        3.0,
        _in(1, 1e6, ends="(]"),
        "largest ratio of S between consecutive continuation stages",
    )
    stage_tol: float | None = _ptc(
        0.3, _UNIT, "relative residual that ends an intermediate continuation stage"
    )
    log_phi: bool | None = _ptc(
        True, _FLAG, "take decreases of phi in ln(phi) (keeps dilute layers positive)"
    )
    ptc_budget: int | None = _ptc(
        300,
        _in(1, MAX_STEPS, int),
        "factorisations allowed to the continuation before the fallback to ROS2",
    )
    secant: float | None = _ptc(
        0.5, _in(0, 1), "weight of the secant predictor between stages (0: none)"
    )
    predicted_stage_budget: int | None = _ptc(
        40,
        _in(1, MAX_STEPS, int),
        "factorisations a stage started from a secant prediction may take "
        "before the prediction is undone",
    )
    ser_growth: float | None = _ptc(
        2.0,
        _in(1, 100),
        "increment of the switched evolution relaxation: dt grows by this "
        "factor times the decrease of the balance norm",
    )

    ptc_accept: float | None = _ptc(
        1.5,
        _in(1, 1000, ends="(]"),
        "a ptc step is accepted (after its line search) if the balance norm "
        "grows by less than this factor",
    )
    ptc_halvings: int | None = _ptc(
        8, _in(0, 60, int), "halvings of the ptc line search before a step is rejected"
    )

    def __post_init__(self) -> None:
        options = self._option_pairs(self.solver_options)
        object.__setattr__(self, "solver_options", options)
        if isinstance(self.check_every, list):
            object.__setattr__(self, "check_every", tuple(self.check_every))
        self._check()
        self._check_method()
        self._fill_conditional()
        if self.dt_min is not None and not self.dt_min < self.dt_max:
            self._fail("dt_min", self.dt_min, f"below dt_max={self.dt_max:g}")
        self._check_solver_options()

    @property
    def resolved_method(self) -> str:
        """Name of the method that runs, ``method`` itself or, where it is None
        (automatic), ``ros2`` with a trajectory and ``ptc`` without one."""
        if self.method is not None:
            return self.method
        return "ros2" if self.keep_trajectory else "ptc"

    def _check_method(self) -> None:
        m = self.method
        if m is None or m in RELAX_METHODS:
            return
        if m.startswith("py-pde:") and m[7:] in pypde_methods():
            return
        why = _PYPDE_UNUSABLE.get(m[7:]) if m.startswith("py-pde:") else None
        if m.startswith("py-pde:") and m[7:] in RELAX_METHODS:
            why = f"granpde's own solver, not py-pde's: use method={m[7:]!r}"
        self._fail(
            "method",
            m,
            "'ros2', 'ptc' or 'py-pde:NAME' with NAME one of py-pde's solvers "
            f"that run here: {', '.join(pypde_methods())}"
            + (f" ({m[7:]} is {why})" if why else ""),
        )

    def _fill_conditional(self) -> None:
        """Defaults where a conditional field applies, None where it does not
        (with a warning if it was given)."""
        ignored = []
        method, keep = self.resolved_method, self.keep_trajectory
        for name, spec in _conditional(type(self)):
            applies = spec.applies(method, keep)
            value = getattr(self, name)
            if value is None and applies:
                object.__setattr__(self, name, spec.default)
            elif value is not None and not applies:
                ignored.append(name)
                object.__setattr__(self, name, None)
        if not ignored:
            return
        if all(self.spec(name).methods is None for name in ignored):
            why = "without a trajectory (keep_trajectory=False)"
        else:
            m = self.resolved_method
            auto = "with" if self.keep_trajectory else "without"
            why = f"to method {m!r}" + (
                "" if self.method is not None else f" (the default {auto} a trajectory)"
            )
        msg = (
            f"RelaxSettings: option(s) {', '.join(ignored)} do not apply "
            f"{why} and are ignored"
        )
        warnings.warn(msg, IgnoredOptionWarning, stacklevel=caller_stacklevel())

    def _not_carried(self, values: dict[str, Any]) -> list[str]:
        method, keep = values.get("method"), values.get("keep_trajectory")
        if not isinstance(keep, bool) or not (
            method is None or isinstance(method, str)
        ):
            return []  # the constructor names the bad value
        if method is None:
            method = "ros2" if keep else "ptc"
        return [
            name
            for name in self.names()
            if self.spec(name).conditional and not self.spec(name).applies(method, keep)
        ]

    @classmethod
    def _option_pairs(cls, options: Any) -> tuple | None:
        """``solver_options`` as sorted (name, value) pairs, from a mapping or
        a sequence of pairs (JSON's lists of pairs included)."""
        if options is None:
            return None
        allowed = "a table (mapping) of option names to values, or (name, value) pairs"
        if isinstance(options, Mapping):
            pairs = list(options.items())
        elif isinstance(options, (list, tuple)):
            pairs = [tuple(o) if isinstance(o, (list, tuple)) else o for o in options]
            if not all(isinstance(o, tuple) and len(o) == 2 for o in pairs):
                cls._fail("solver_options", options, allowed)
        else:
            cls._fail("solver_options", options, allowed)
        if not all(isinstance(k, str) and k.isidentifier() for k, _ in pairs):
            cls._fail("solver_options", options, f"{allowed}, names being identifiers")
        if len({k for k, _ in pairs}) != len(pairs):
            cls._fail("solver_options", options, f"{allowed}, each name once")
        return tuple(sorted((k, plain(v)) for k, v in pairs))

    def _check_solver_options(self) -> None:
        """Refuse options py-pde's solver class does not take, now rather than
        when the relaxation starts."""
        if not self.solver_options:
            return
        method = self.resolved_method
        known = solver_option_names(method)
        if known is None:
            return
        unknown = sorted({k for k, _ in self.solver_options} - known)
        if unknown:
            self._fail(
                "solver_options",
                self.solver_options,
                f"options of {solver_class(method).__name__} (method "
                f"{method!r}), not {', '.join(unknown)}: "
                f"{', '.join(sorted(known)) or 'none'}",
            )

    def applies(self, name: str) -> bool:
        """Whether field ``name`` is used with this method and trajectory choice."""
        return self.spec(name).applies(self.resolved_method, self.keep_trajectory)

    def attrs(self) -> dict[str, Any]:
        out = super().attrs()
        out["method"] = self.resolved_method
        return dict(sorted(out.items(), key=lambda kv: self.names().index(kv[0])))

    @property
    def solver_kwargs(self) -> dict[str, Any]:
        """The py-pde solver options as a dict (py-pde methods only)."""
        return dict(self.solver_options or ())
