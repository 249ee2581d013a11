"""Solver settings: one frozen, validated object per solver, the only home of
every solver default.

:class:`SteadySettings` configures :func:`granpde.solve_steady`,
:class:`RelaxSettings` configures :func:`granpde.relax`, its solvers and
trackers, :func:`granpde.sensitivity` and :func:`granpde.fit`. Both are used
unchanged by scenes (``[steady]`` and ``[relax]`` tables), the command line,
sweeps, the stress harness, the benchmarks and the result cache (``as_dict`` is
the cache key's settings part).

Each field is declared once, by :func:`_spec`: a :class:`FieldSpec` with its
default, kind, check, help text and the methods it applies to. The class
docstrings' field lists, the command-line options and their help, and the
method-dependent defaults are generated from the specs.

Options that do not apply to the chosen relaxation method (``secant`` for
``ros2``, ``check_every`` for ``ptc``, frame options without a trajectory, ...)
are ``None`` after construction; giving one anyway raises
:class:`IgnoredOptionWarning` naming it, the way ``scipy.integrate.solve_ivp``
warns about extraneous options.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import re
import textwrap
import warnings
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

from ..core.checks import MAX_CELLS, SettingsError, fail, is_real, plain
from ..core.params import caller_stacklevel

__all__ = [
    "FieldSpec",
    "SteadySettings",
    "RelaxSettings",
    "IgnoredOptionWarning",
    "RELAX_METHODS",
    "STEADY_METHODS",
]

#: granpde's compiled relaxation methods (py-pde's own are "py-pde:NAME")
RELAX_METHODS = ("ros2", "ptc")
#: largest max_steps (a step costs microseconds at least: 1e9 steps are hours)
MAX_STEPS = 1_000_000_000
#: py-pde solvers that are registered but cannot relax granpde's PDE here, and why
_PYPDE_UNUSABLE = {
    "milstein": "for stochastic equations, and the model has no noise term",
    "explicit_mpi": "for MPI runs under mpiexec, with mpi4py",
}


class IgnoredOptionWarning(UserWarning):
    """An option was given that does not apply to the chosen method."""


#: the method families a field can be limited to: granpde's two, py-pde's own
FAMILIES = ("ros2", "ptc", "py-pde")


def method_family(method: str) -> str:
    """``"py-pde"`` for any ``"py-pde:NAME"``, else the method itself."""
    return "py-pde" if method.startswith("py-pde:") else method


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """The one declaration of a settings field: from it come the validation,
    the default where the field applies, the class docstring's field list, the
    command-line option and its help.

    Attributes:
        default: the value where the field applies.
        kind: ``int``, ``float``, ``bool``, ``str``, ``tuple`` or ``object``
            (checked by ``check`` alone).
        allowed: what the field allows, as error messages say it.
        help: the meaning of the field.
        check: predicate on the converted value (None: any value of the kind).
        methods: the method families (:data:`FAMILIES`) the field applies to;
            None: every method.
        trajectory: the field applies only with ``keep_trajectory``.
    """

    default: Any
    kind: type
    allowed: str
    help: str
    check: Callable[[Any], bool] | None = None
    methods: tuple[str, ...] | None = None
    trajectory: bool = False

    @property
    def conditional(self) -> bool:
        """Whether the field applies only to some methods or with a trajectory:
        then it is None where it does not apply, and None given means
        ``default``."""
        return self.methods is not None or self.trajectory

    def applies(self, method: str, keep_trajectory: bool) -> bool:
        """Whether the field is used by ``method`` (a resolved method name)."""
        if self.methods is not None and method_family(method) not in self.methods:
            return False
        return keep_trajectory or not self.trajectory

    def describe(self) -> str:
        """The help text with the default and where the field applies."""
        where = []
        if self.methods is not None:
            where.append(" and ".join(self.methods) + " only")
        if self.trajectory:
            where.append("with keep_trajectory only")
        default = "" if self.default is None else f"; default {_show(self.default)}"
        return f"{self.help}{default}" + (f" ({', '.join(where)})" if where else "")


def _show(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if value == ():
        return "none"
    return str(value)


@dataclasses.dataclass(frozen=True)
class _Rule:
    """What a field allows: its kind (as :attr:`FieldSpec.kind`), the words of
    the error messages, and the predicate on a converted value (None: any value
    of the kind)."""

    kind: type
    allowed: str
    check: Callable[[Any], bool] | None = None


def _number(x: float) -> str:
    """``x`` as the messages write a bound: 0.1, 1000, 100000, 1e6, 1e9."""
    return re.sub(r"e\+0*", "e", f"{x:g}")


def _in(lo: float, hi: float, kind: type = float, ends: str = "[]") -> _Rule:
    """Numbers of ``kind`` from ``lo`` to ``hi``; ``ends`` says which bounds
    are included (``"[]"``, ``"(]"``, ``"[)"`` or ``"()"``), as the message
    writes them, so that the words and the check cannot disagree."""
    low = (lambda v: lo <= v) if ends[0] == "[" else (lambda v: lo < v)
    high = (lambda v: v <= hi) if ends[1] == "]" else (lambda v: v < hi)
    allowed = f"in {ends[0]}{_number(lo)}, {_number(hi)}{ends[1]}"
    return _Rule(kind, allowed, lambda v: low(v) and high(v))


def _one_of(choices: tuple[str, ...]) -> _Rule:
    """One of the strings ``choices``."""
    words = [repr(c) for c in choices]
    return _Rule(str, ", ".join(words[:-1]) + " or " + words[-1], choices.__contains__)


def _spec(
    default: Any,
    rule: _Rule,
    help: str,
    *,
    methods: tuple[str, ...] | None = None,
    trajectory: bool = False,
) -> Any:
    """A dataclass field declared by its :class:`FieldSpec`; a conditional
    field's dataclass default is None ("the default, where it applies")."""
    spec = FieldSpec(
        default, rule.kind, rule.allowed, help, rule.check, methods, trajectory
    )
    return dataclasses.field(
        default=None if spec.conditional else default, metadata={"spec": spec}
    )


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    # cached: settings are built per case of a sweep, and dataclasses.fields
    # is the largest part of that cost
    return tuple(f.name for f in dataclasses.fields(cls))


@functools.cache
def _conditional(cls: type) -> tuple[tuple[str, FieldSpec], ...]:
    """(name, spec) of the method- or trajectory-dependent fields of ``cls``."""
    specs = ((f.name, f.metadata["spec"]) for f in dataclasses.fields(cls))
    return tuple((name, spec) for name, spec in specs if spec.conditional)


def _document(cls: type) -> type:
    """Append the field list, generated from the specs, to the docstring."""
    lines = ["", "    Attributes:"]
    for f in dataclasses.fields(cls):
        text = textwrap.wrap(
            f"{f.name}: {f.metadata['spec'].describe()}.",
            width=80,
            initial_indent=" " * 8,
            subsequent_indent=" " * 12,
            break_on_hyphens=False,
            break_long_words=False,
        )
        lines.extend(text)
    cls.__doc__ = (cls.__doc__ or "").rstrip() + "\n" + "\n".join(lines) + "\n"
    return cls


#: the rules several fields share
_POSITIVE = _Rule(float, "positive and finite", lambda v: 0 < v < math.inf)
_UNIT = _in(0, 1, ends="()")
_FLAG = _Rule(bool, "")


_is_real, _plain = is_real, plain


def pypde_methods() -> tuple[str, ...]:
    """The names NAME of ``method="py-pde:NAME"``: py-pde's registered solvers
    that can relax granpde's PDE in this process (concrete, serial and
    deterministic), by their short names."""
    return tuple(_pypde_classes())


@functools.cache
def _pypde_classes() -> dict[str, type]:
    from pde.solvers.base import SolverBase

    out = {}
    for cls in set(SolverBase._subclasses.values()):
        name = vars(cls).get("name")  # abstract bases define no name of their own
        if (
            cls.__module__.startswith("pde.solvers.")
            and isinstance(name, str)
            and not name.startswith("_")
            and not inspect.isabstract(cls)
            and name not in _PYPDE_UNUSABLE
        ):
            out[name] = cls
    return dict(sorted(out.items()))


def solver_class(method: str) -> type:
    """The py-pde solver class of ``method="py-pde:NAME"``: the only methods
    with ``solver_options`` (granpde's own, ``ros2`` and ``ptc``, take their
    numbers from the settings' fields)."""
    if not method.startswith("py-pde:"):
        msg = f"method={method!r}: only py-pde:NAME solvers take solver_options"
        raise ValueError(msg)
    return _pypde_classes()[method[7:]]


@functools.cache
def solver_option_names(method: str) -> frozenset[str] | None:
    """Keyword options the solver class of ``method`` takes, or None where it
    passes any on (py-pde's ``scipy`` hands them to ``solve_ivp``).

    granpde's own classes forward ``**kwargs`` to their base class, so the
    options of the bases count too.
    """
    names: set[str] = set()
    for klass in solver_class(method).__mro__:
        if "__init__" not in vars(klass):
            continue
        kinds = {
            p.name: p.kind
            for p in inspect.signature(klass.__init__).parameters.values()
            if p.name not in ("self", "pde")
        }
        names |= {
            k
            for k, kind in kinds.items()
            if kind
            in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
        }
        if inspect.Parameter.VAR_KEYWORD not in kinds.values():
            return frozenset(names)
        if not klass.__module__.startswith("granpde."):
            return None
    return frozenset(names)


class _SettingsBase:
    """Validation, conversion and ``replace`` shared by the settings classes:
    everything is read from the fields' :class:`FieldSpec`."""

    def __init__(self, **values: Any) -> None:
        unknown = sorted(set(values) - set(self.names()))
        if unknown:
            self._unknown(unknown)
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, values.get(f.name, f.default))
        self.__post_init__()

    def __post_init__(self) -> None:
        self._check()

    @classmethod
    def _unknown(cls, unknown: list[str]) -> None:
        msg = (
            f"unknown {cls.__name__} option(s) {unknown}; "
            f"allowed: {', '.join(cls.names())}"
        )
        raise SettingsError(msg, None, unknown, ", ".join(cls.names()))

    def _check(self) -> None:
        for name in self.names():
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, self.check_field(name, value))
            elif not (self.spec(name).conditional or self.spec(name).default is None):
                # None means "the default" only where the default depends on
                # the method (conditional fields, SteadySettings.tol); elsewhere
                # it is a value of the wrong kind, refused now, not in numba
                self._fail(name, value, self._kind_words(name), kind=True)

    @classmethod
    def _kind_words(cls, name: str) -> str:
        """What field ``name`` allows, its kind first (the words of an error
        for a value of the wrong kind)."""
        spec = cls.spec(name)
        if spec.kind is bool:
            return "true or false"
        noun = {float: "a real number", int: "an integer"}.get(spec.kind)
        if noun is None or spec.allowed.startswith(noun):
            return spec.allowed
        return f"{noun}, {spec.allowed}"

    @classmethod
    def spec(cls, name: str) -> FieldSpec:
        """The declaration of field ``name``."""
        try:
            return cls.__dataclass_fields__[name].metadata["spec"]
        except KeyError:
            cls._unknown([name])

    @classmethod
    def check_field(cls, name: str, value: Any, owner: str | None = None) -> Any:
        """``value`` checked and converted by the rule of field ``name``.

        Numpy numbers count as numbers, integral floats as integers where an
        integer is required (``1e3`` -> 1000). Other functions that take the
        same quantity (``sensitivity``'s ``n`` and ``mobility``) check it here,
        so that their errors read the same; ``owner`` names them.

        Raises:
            SettingsError: the value is of the wrong kind or out of range.
        """
        spec = cls.spec(name)
        kind, check, allowed = spec.kind, spec.check, spec.allowed
        value = _plain(value)
        if kind is float:
            if not _is_real(value):
                cls._fail(name, value, cls._kind_words(name), owner, kind=True)
            if math.isnan(float(value)):
                cls._fail(name, value, allowed, owner)
            converted = float(value)
        elif kind is int:
            converted = value
            if isinstance(value, float) and value.is_integer():
                converted = int(value)
            if not isinstance(converted, int) or isinstance(converted, bool):
                cls._fail(name, value, cls._kind_words(name), owner, kind=True)
        elif kind is bool:
            if not isinstance(value, bool):
                cls._fail(name, value, "true or false", owner, kind=True)
            converted = value
        elif not isinstance(value, kind):
            cls._fail(name, value, allowed, owner, kind=True)
        else:
            converted = value
        if check is not None and not check(converted):
            cls._fail(name, value, allowed, owner)
        return converted

    @classmethod
    def _fail(
        cls, name: str, value: Any, allowed: str, owner: str | None = None, kind=False
    ):
        """The error of a bad value (limits.fail: one message style; a value
        of the wrong kind is a SettingsTypeError, a TypeError too)."""
        fail(name, value, allowed, owner or cls.__name__, kind=kind)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Field names, in declaration order."""
        return _field_names(cls)

    @classmethod
    def help(cls, name: str) -> str:
        """The meaning of field ``name``, with its default and where it applies
        (used by ``--help`` and the class docstring)."""
        return cls.spec(name).describe()

    def replace(self, **changes: Any):
        """A copy with some fields changed.

        The result depends on the field values alone. A conditional field
        (method- or trajectory-dependent) that is carried over, not changed,
        is dropped without a warning where it no longer applies, and so
        re-derived from its default if it applies again later.
        """
        unknown = sorted(set(changes) - set(self.names()))
        if unknown:
            self._unknown(unknown)
        values = {name: getattr(self, name) for name in self.names()}
        values.update(changes)
        for name in self._not_carried(values):
            if name not in changes:
                values[name] = None
        return type(self)(**values)

    def _not_carried(self, values: dict[str, Any]) -> list[str]:
        """Conditional fields that do not apply to ``values`` (none here)."""
        return []

    def as_dict(self) -> dict[str, Any]:
        """The field values as plain JSON-able values (None: does not apply,
        or ``method`` chosen automatically); ``cls(**as_dict())`` is equal."""
        out = {}
        for name in self.names():
            value = getattr(self, name)
            if isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[name] = value
        return out

    def attrs(self) -> dict[str, Any]:
        """The settings that apply as NetCDF attributes (the method resolved):
        None and empty lists omitted, lists as text, bools as 0/1."""
        out = {}
        for name, value in self.as_dict().items():
            if isinstance(value, list):
                if value:
                    out[name] = str(value)
            elif value is not None:
                out[name] = int(value) if isinstance(value, bool) else value
        return out


#: default of SteadySettings.fallback_time, seconds: above the slowest last
#: resort that converges in the stress sample (S = 1000, 2M1 + M2 = 30,
#: alpha = 80, G = 10, N = 0.05, Br = -10, k = 1000), measured at 9-15 s quiet
#: and 49.5 s with both cores loaded
FALLBACK_TIME = 120.0

#: the steady methods: spectral-element collocation (the default) and scipy's
#: solve_bvp (the second opinion)
STEADY_METHODS = ("collocation", "bvp")


@_document
@dataclasses.dataclass(frozen=True, init=False)
class SteadySettings(_SettingsBase):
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
    fallback_time: float = _spec(
        FALLBACK_TIME,
        _Rule(float, "positive seconds (inf: no budget)", lambda v: v > 0),
        "wall-time budget in seconds of collocation's last resort, the solve_bvp "
        "first guess tried after the cold solve and the continuation failed "
        "(method collocation; docs/steady.md)",
    )

    #: the method-dependent default of tol (None given means this)
    TOL: ClassVar[dict[str, float]] = {"collocation": 1e-10, "bvp": 1e-7}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.tol is None:
            object.__setattr__(self, "tol", self.TOL[self.method])
        if self.method == "bvp" and self.fallback_time != FALLBACK_TIME:
            msg = (
                f"fallback_time={self.fallback_time:g} does not apply to "
                "method='bvp' (it budgets collocation's solve_bvp first guess)"
            )
            warnings.warn(msg, IgnoredOptionWarning, stacklevel=3)

    def _not_carried(self, values: dict[str, Any]) -> list[str]:
        """A tol that is the old method's default follows the method (decided
        by the values alone: equal settings replace alike)."""
        if values["method"] != self.method and self.tol == self.TOL[self.method]:
            return ["tol"]
        return []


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


_COMPILED = ("ros2", "ptc")
_PTC = ("ptc",)
_PYPDE = ("py-pde",)


@_document
@dataclasses.dataclass(frozen=True, init=False)
class RelaxSettings(_SettingsBase):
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
    rtol: float | None = _spec(
        1e-3,
        _UNIT,
        "ROS2 time-step error tolerance, also of ptc's fallback to ROS2",
        methods=_COMPILED,
    )
    atol: float | None = _spec(
        1e-8,
        _POSITIVE,
        "ROS2 absolute error tolerance, also of ptc's fallback to ROS2",
        methods=_COMPILED,
    )
    t_max: float = _spec(1e12, _POSITIVE, "give up if not steady by this time")
    dt: float = _spec(
        1e-3, _POSITIVE, "first time step (also of ptc's fallback to ROS2)"
    )
    max_steps: int | None = _spec(
        1_000_000,
        _in(1, MAX_STEPS, int),
        "give up after this many steps (factorisations for ptc)",
        methods=_COMPILED,
    )
    mobility: float = _spec(
        1.0,
        _POSITIVE,
        "scale of the particle mobility m(phi) = mobility * phi (pseudo-time)",
    )
    keep_trajectory: bool = _spec(
        True, _FLAG, "store frames along t (else only the final state)"
    )
    frames_per_decade: float | None = _spec(
        10.0, _in(0.1, 1000), "stored frames per decade of time", trajectory=True
    )
    t_first: float | None = _spec(
        1e-2, _POSITIVE, "time of the first stored frame after 0", trajectory=True
    )
    max_frames: int | None = _spec(
        200,
        _in(2, 100_000, int),
        "at most this many frames, the final one included",
        trajectory=True,
    )
    flush_interval: float = _spec(
        1.0,
        _Rule(float, ">= 0 and finite", lambda v: 0 <= v < math.inf),
        "seconds of wall time between flushes of the output file",
    )
    check_every: float | tuple | None = _spec(
        0.1,
        _Rule(
            object,
            "a positive interval or a pair (t_first > 0, factor > 1)",
            _check_every_ok,
        ),
        "steady/blow-up check interval in time, or (t_first, factor) for "
        "geometric checks",
        methods=_PYPDE,
    )
    solver_options: tuple | None = _spec(
        (),
        _Rule(tuple, "a tuple of (name, value) pairs"),
        "further keyword options of py-pde's solver class, as (name, value) "
        "pairs (e.g. adaptive, or scipy's method)",
        methods=_PYPDE,
    )
    dt_min: float | None = _spec(
        1e-14,
        _POSITIVE,
        "smallest time step: a step below it is a blow-up",
        methods=_COMPILED,
    )
    dt_max: float | None = _spec(
        1e8,
        _POSITIVE,
        "largest time step (ptc reaches Newton steps at it)",
        methods=_COMPILED,
    )
    continuation_start: float | None = _spec(
        3.0,
        _POSITIVE,
        "compaction steepness S of the first continuation stage (no "
        "continuation if the problem's S is not larger)",
        methods=_PTC,
    )
    continuation_ratio: float | None = _spec(
        3.0,
        _in(1, 1e6, ends="(]"),
        "largest ratio of S between consecutive continuation stages",
        methods=_PTC,
    )
    stage_tol: float | None = _spec(
        0.3,
        _UNIT,
        "relative residual that ends an intermediate continuation stage",
        methods=_PTC,
    )
    log_phi: bool | None = _spec(
        True,
        _FLAG,
        "take decreases of phi in ln(phi) (keeps dilute layers positive)",
        methods=_PTC,
    )
    ptc_budget: int | None = _spec(
        300,
        _in(1, MAX_STEPS, int),
        "factorisations allowed to the continuation before the fallback to ROS2",
        methods=_PTC,
    )
    secant: float | None = _spec(
        0.5,
        _in(0, 1),
        "weight of the secant predictor between stages (0: none)",
        methods=_PTC,
    )
    predicted_stage_budget: int | None = _spec(
        40,
        _in(1, MAX_STEPS, int),
        "factorisations a stage started from a secant prediction may take "
        "before the prediction is undone",
        methods=_PTC,
    )
    ser_growth: float | None = _spec(
        2.0,
        _in(1, 100),
        "increment of the switched evolution relaxation: dt grows by this "
        "factor times the decrease of the balance norm",
        methods=_PTC,
    )

    ptc_accept: float | None = _spec(
        1.5,
        _in(1, 1000, ends="(]"),
        "a ptc step is accepted (after its line search) if the balance norm "
        "grows by less than this factor",
        methods=_PTC,
    )
    ptc_halvings: int | None = _spec(
        8,
        _in(0, 60, int),
        "halvings of the ptc line search before a step is rejected",
        methods=_PTC,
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
        return tuple(sorted((k, _plain(v)) for k, v in pairs))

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
