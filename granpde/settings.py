"""Solver settings: one frozen, validated object per solver, the only home of
every solver default.

:class:`SteadySettings` configures :func:`granpde.solve_steady`,
:class:`RelaxSettings` configures :func:`granpde.relax`. Both are used unchanged
by scenes (``[steady]`` and ``[relax]`` tables), the command line (options are
generated from the fields), sweeps, the stress harness, the benchmarks and the
result cache (``as_dict`` is the cache key's settings part).

Options that do not apply to the chosen relaxation method (``rtol`` for
``ptc``, ``check_every`` for ``ros2``, frame options without a trajectory, ...)
are ``None`` after construction; giving one anyway raises
:class:`IgnoredOptionWarning` naming it, the way ``scipy.integrate.solve_ivp``
warns about extraneous options.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping
from typing import Any, ClassVar

from .params import caller_stacklevel

__all__ = [
    "SteadySettings",
    "RelaxSettings",
    "IgnoredOptionWarning",
    "RELAX_METHODS",
    "STEADY_METHODS",
    "SettingsError",
]

#: granpde's compiled relaxation methods (py-pde's own are "py-pde:NAME")
RELAX_METHODS = ("ros2", "ptc")


class SettingsError(ValueError):
    """A solver setting has a bad value; the message names it and what is allowed.

    Attributes:
        name: the field (None for an unknown-option error).
        value: the value given.
        allowed: what the field allows.
    """

    def __init__(self, msg: str, name=None, value=None, allowed: str = ""):
        super().__init__(msg)
        self.name, self.value, self.allowed = name, value, allowed


class IgnoredOptionWarning(UserWarning):
    """An option was given that does not apply to the chosen method."""


def _field(default: Any, help: str) -> Any:
    return dataclasses.field(default=default, metadata={"help": help})


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class _SettingsBase:
    """Validation, conversion and ``replace`` shared by the settings classes."""

    #: (name -> (kind, check, allowed)) filled by each subclass
    _RULES: ClassVar[dict[str, tuple[type, Any, str]]] = {}

    def _check(self) -> None:
        for name, (kind, check, allowed) in self._RULES.items():
            value = getattr(self, name)
            if value is None:
                continue
            if kind is float:
                if not _is_real(value):
                    self._fail(name, value, f"a real number, {allowed}")
                value = float(value)
                if math.isnan(value):
                    self._fail(name, value, allowed)
            elif kind is int:
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                if not isinstance(value, int) or isinstance(value, bool):
                    self._fail(name, value, f"an integer, {allowed}")
            elif kind is bool:
                if not isinstance(value, bool):
                    self._fail(name, value, "true or false")
            elif not isinstance(value, kind):
                self._fail(name, value, allowed)
            if check is not None and not check(value):
                self._fail(name, value, allowed)
            object.__setattr__(self, name, value)

    @classmethod
    def _fail(cls, name: str, value: Any, allowed: str) -> None:
        msg = f"{cls.__name__}: {name}={value!r} is not allowed: must be {allowed}"
        raise SettingsError(msg, name, value, allowed)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Field names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.init)

    @classmethod
    def help(cls, name: str) -> str:
        """The meaning of field ``name`` (used by ``--help`` and the docs)."""
        return next(
            f.metadata["help"] for f in dataclasses.fields(cls) if f.name == name
        )

    def replace(self, **changes: Any):
        """A copy with some fields changed; method-dependent defaults are
        re-derived from the fields that were given explicitly."""
        unknown = sorted(set(changes) - set(self.names()))
        if unknown:
            msg = f"unknown {type(self).__name__} option(s) {unknown}"
            raise SettingsError(msg)
        given = {name: getattr(self, name) for name in self._given()}
        return type(self)(**{**given, **changes})

    def _given(self) -> frozenset[str]:
        return self.__dict__.get("_explicit", frozenset(self.names()))

    def as_dict(self) -> dict[str, Any]:
        """The settings as plain JSON-able values (None: does not apply)."""
        out = {}
        for name in self.names():
            value = getattr(self, name)
            if isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[name] = value
        return out

    def attrs(self) -> dict[str, Any]:
        """The settings as NetCDF attributes: None and empty lists omitted,
        lists as text, bools as 0/1."""
        out = {}
        for name, value in self.as_dict().items():
            if isinstance(value, list):
                if value:
                    out[name] = str(value)
            elif value is not None:
                out[name] = int(value) if isinstance(value, bool) else value
        return out


def _record_explicit(obj: Any, given: dict[str, Any]) -> None:
    object.__setattr__(obj, "_explicit", frozenset(given))


#: the steady methods: spectral-element collocation (the default) and scipy's
#: solve_bvp (the second opinion)
STEADY_METHODS = ("collocation", "bvp")


@dataclasses.dataclass(frozen=True, init=False)
class SteadySettings(_SettingsBase):
    """Settings of the steady boundary-value solver (:func:`granpde.solve_steady`).

    ``tol`` depends on the method: for ``collocation`` it is the error itself,
    max(|U - U*| / max|U*|, |phi - phi*|), bounded by the result's
    ``attrs["error_estimate"]`` (default 1e-10); for ``bvp`` it is
    ``solve_bvp``'s tolerance on the relative collocation residual (default
    1e-7, errors below 1e-8 on the figure cases). It is re-derived when the
    method changes (``replace``) unless it was given.

    Raises:
        SettingsError: a value outside its range; the message names the field,
            the value and what is allowed.
    """

    method: str = _field(
        "collocation",
        "collocation: spectral elements with Newton, the error estimated against "
        "a higher degree (fast, accurate to tol); bvp: scipy's solve_bvp, 4th "
        "order with mesh refinement (a second opinion)",
    )
    tol: float | None = _field(
        None,
        "collocation: the error max(|dU|/max U, |dphi|) to reach (1e-10); bvp: "
        "solve_bvp's tolerance on the relative collocation residual (1e-7)",
    )
    max_nodes: int = _field(
        200_000, "largest mesh (number of nodes) the method may use"
    )
    continuation: bool = _field(
        True, "if a direct solve fails, continue from easier parameters"
    )

    _RULES: ClassVar[dict] = {
        "method": (str, lambda v: v in STEADY_METHODS, "'collocation' or 'bvp'"),
        "tol": (float, lambda v: 0 < v < 1, "in (0, 1)"),
        "max_nodes": (int, lambda v: 41 <= v <= 10_000_000, "in [41, 1e7]"),
        "continuation": (bool, None, ""),
    }

    #: the method-dependent default of tol
    _TOL: ClassVar[dict[str, float]] = {"collocation": 1e-10, "bvp": 1e-7}

    def __init__(self, **values: Any) -> None:
        unknown = sorted(set(values) - set(self.names()))
        if unknown:
            msg = f"unknown SteadySettings option(s) {unknown}; allowed: {self.names()}"
            raise SettingsError(msg)
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, values.get(f.name, f.default))
        _record_explicit(self, values)
        self.__post_init__()

    def __post_init__(self) -> None:
        self._check()
        if self.tol is None:
            object.__setattr__(self, "tol", self._TOL[self.method])


def _check_every_ok(value: Any) -> bool:
    if _is_real(value):
        return math.isfinite(value) and value > 0
    return (
        isinstance(value, tuple)
        and len(value) == 2
        and all(_is_real(v) and math.isfinite(v) for v in value)
        and value[0] > 0
        and value[1] > 1
    )


@dataclasses.dataclass(frozen=True, init=False)
class RelaxSettings(_SettingsBase):
    """Settings of the relaxation (:func:`granpde.relax`).

    Fields that depend on the method default to ``None`` and are filled in by
    the method: ``rtol``/``atol`` (ros2 only: 1e-3, 1e-8), ``max_steps``
    (ros2 and ptc: 1,000,000), ``check_every`` (py-pde methods only: 0.1),
    and the frame options ``frames_per_decade``,
    ``t_first``, ``max_frames`` (only with ``keep_trajectory``: 10, 0.01, 200).
    A value given where it does not apply is dropped with an
    :class:`IgnoredOptionWarning` that names it.

    Raises:
        SettingsError: a value outside its range.
    """

    n: int = _field(256, "number of cells across the gap")
    method: str | None = _field(
        None,
        "ros2: adaptive L-stable Rosenbrock, time-accurate (the default with a "
        "trajectory); ptc: pseudo-transient continuation, fastest to the steady "
        "state, path not a trajectory (the default without one); py-pde:NAME: one "
        "of py-pde's solvers, for comparison",
    )
    tol: float = _field(
        1e-8, "steady when the relative residual of both balances is below this"
    )
    rtol: float | None = _field(None, "ros2 time-step error tolerance (1e-3)")
    atol: float | None = _field(None, "ros2 absolute error tolerance (1e-8)")
    t_max: float = _field(1e12, "give up if not steady by this time")
    dt: float = _field(1e-3, "first time step")
    max_steps: int | None = _field(
        None, "give up after this many steps, ros2 and ptc (1000000)"
    )
    mobility: float = _field(
        1.0, "scale of the particle mobility m(phi) = mobility * phi (pseudo-time)"
    )
    keep_trajectory: bool = _field(
        True, "store frames along t (else only the final state)"
    )
    frames_per_decade: float | None = _field(
        None, "stored frames per decade of time (10)"
    )
    t_first: float | None = _field(
        None, "time of the first stored frame after 0 (0.01)"
    )
    max_frames: int | None = _field(
        None, "at most this many frames, the final one included (200)"
    )
    flush_interval: float = _field(
        1.0, "seconds of wall time between flushes of the output file"
    )
    check_every: float | tuple | None = _field(
        None,
        "py-pde methods: steady/blow-up check interval in time, or (t_first, "
        "factor) for geometric checks (0.1)",
    )
    solver_options: tuple | None = _field(
        None,
        "further keyword options of the solver class, as (name, value) pairs "
        "(e.g. PseudoTransientSolver's secant, py-pde's adaptive); not the "
        "settings fields themselves",
    )

    _RULES: ClassVar[dict] = {
        "n": (int, lambda v: 4 <= v <= 1_000_000, "an integer in [4, 1000000]"),
        "method": (str, None, "'ros2', 'ptc' or 'py-pde:NAME'"),
        "tol": (float, lambda v: 0 < v < 1, "in (0, 1)"),
        "rtol": (float, lambda v: 0 < v < 1, "in (0, 1)"),
        "atol": (float, lambda v: 0 < v < math.inf, "positive and finite"),
        "t_max": (float, lambda v: 0 < v < math.inf, "positive and finite"),
        "dt": (float, lambda v: 0 < v < math.inf, "positive and finite"),
        "max_steps": (int, lambda v: v >= 1, ">= 1"),
        "mobility": (float, lambda v: 0 < v < math.inf, "positive and finite"),
        "keep_trajectory": (bool, None, ""),
        "frames_per_decade": (float, lambda v: 0.1 <= v <= 1000, "in [0.1, 1000]"),
        "t_first": (float, lambda v: 0 < v < math.inf, "positive and finite"),
        "max_frames": (int, lambda v: 2 <= v <= 100_000, "in [2, 100000]"),
        "flush_interval": (float, lambda v: 0 <= v < math.inf, ">= 0 and finite"),
        "check_every": (
            object,
            _check_every_ok,
            "a positive interval or a pair (t_first > 0, factor > 1)",
        ),
        "solver_options": (tuple, None, "a tuple of (name, value) pairs"),
    }

    #: defaults of the method-dependent fields, and where they apply
    _DEFAULTS: ClassVar[dict[str, Any]] = {
        "rtol": 1e-3,
        "atol": 1e-8,
        "max_steps": 1_000_000,
        "check_every": 0.1,
        "solver_options": (),
        "frames_per_decade": 10.0,
        "t_first": 1e-2,
        "max_frames": 200,
    }

    def __init__(self, **values: Any) -> None:
        unknown = sorted(set(values) - set(self.names()))
        if unknown:
            msg = f"unknown RelaxSettings option(s) {unknown}; allowed: {self.names()}"
            raise SettingsError(msg)
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, values.get(f.name, f.default))
        _record_explicit(self, values)
        self.__post_init__()

    def __post_init__(self) -> None:
        options = self.solver_options
        if isinstance(options, Mapping):
            options = tuple(sorted(options.items()))
        if isinstance(options, (list, tuple)):  # also JSON's lists of pairs
            pairs = [tuple(o) if isinstance(o, list) else o for o in options]
            if all(isinstance(o, tuple) and len(o) == 2 for o in pairs):
                options = tuple(pairs)
        object.__setattr__(self, "solver_options", options)
        clash = sorted({k for k, _ in options or ()} & {*self.names(), "steady_tol"})
        if clash:
            self._fail(
                "solver_options",
                options,
                f"free of settings fields ({', '.join(clash)}): set those directly",
            )
        if isinstance(self.check_every, list):
            object.__setattr__(self, "check_every", tuple(self.check_every))
        if self.method is None:
            # only the final state is kept: take the fastest path to it
            object.__setattr__(
                self, "method", "ros2" if self.keep_trajectory else "ptc"
            )
        self._check()
        m = self.method
        if m not in RELAX_METHODS and not (m.startswith("py-pde:") and len(m) > 7):
            self._fail("method", m, "'ros2', 'ptc' or 'py-pde:NAME'")
        ignored = []
        for name, default in self._DEFAULTS.items():
            applies = self.applies(name)
            value = getattr(self, name)
            if value is None and applies:
                object.__setattr__(self, name, default)
            elif value is not None and not applies:
                ignored.append(name)
                object.__setattr__(self, name, None)
        if ignored:
            why = (
                "without a trajectory (keep_trajectory=False)"
                if set(ignored) <= {"frames_per_decade", "t_first", "max_frames"}
                else f"to method {m!r}"
                + (
                    ""
                    if "method" in self._given()
                    else " (the default without a trajectory)"
                )
            )
            msg = (
                f"RelaxSettings: option(s) {', '.join(ignored)} do not apply "
                f"{why} and are ignored"
            )
            warnings.warn(msg, IgnoredOptionWarning, stacklevel=caller_stacklevel())

    def applies(self, name: str) -> bool:
        """Whether field ``name`` is used with this method and trajectory choice."""
        pypde = self.method.startswith("py-pde:")
        if name in ("rtol", "atol"):
            return self.method == "ros2"
        if name == "max_steps":
            return not pypde
        if name == "check_every":
            return pypde
        if name in ("frames_per_decade", "t_first", "max_frames"):
            return self.keep_trajectory
        return True

    @property
    def solver_kwargs(self) -> dict[str, Any]:
        """The py-pde solver options as a dict (py-pde methods only)."""
        return dict(self.solver_options or ())
