"""The field machinery of the settings classes: a :class:`FieldSpec` per field
(default, kind, check, help, the methods it applies to), declared by
``_spec`` with a rule (``_in``, ``_one_of``, the shared ``_POSITIVE``,
``_UNIT``, ``_FLAG``), and :class:`SettingsBase`: validation and conversion
of a value by its field's rule (:meth:`SettingsBase.check_field`, the one
coercion of a settings value), ``replace``, ``as_dict``, ``attrs``, and
:meth:`SettingsBase.resolve`, the one way an entry point turns its
``settings`` argument and keyword overrides into a settings object.

The class docstrings' field lists, the command-line options and their help,
and the method-dependent defaults are generated from the specs.
"""

from __future__ import annotations

import contextvars
import dataclasses
import functools
import math
import re
import textwrap
from collections.abc import Callable
from typing import Any

from ..core.checks import fail, is_real, plain
from ..core.errors import SettingsError

__all__ = ["FieldSpec", "FAMILIES", "method_family", "SettingsBase"]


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


#: the entry point whose keyword overrides are being checked (None: the
#: settings class itself), named by the messages of :meth:`SettingsBase.resolve`
_OWNER: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "granpde_settings_owner", default=None
)


class SettingsBase:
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
        value = plain(value)
        if kind is float:
            if not is_real(value):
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
        """The error of a bad value (checks.fail: one message style; a value
        of the wrong kind is a SettingsTypeError, a TypeError too)."""
        fail(name, value, allowed, owner or _OWNER.get() or cls.__name__, kind=kind)

    @classmethod
    def resolve(cls, settings: Any, owner: str, /, **changes: Any):
        """The one coercion of an entry point's settings argument: ``settings``
        (None: the defaults) with the keyword overrides ``changes`` (fields of
        ``cls``) applied.

        ``relax``, ``solve_steady``, ``sensitivity``, ``stability``, ``fit``
        and the finite-volume steady state take their settings here, so the
        same wrong value gives the same exception and message from each of
        them: ``"owner: name=value is not allowed: must be ..."``, with the
        entry point as ``owner``.

        Args:
            settings: an instance of ``cls``, or None.
            owner: the entry point, as the messages name it.
            changes: fields to change (as :meth:`replace` takes them).

        Returns:
            ``settings`` itself when nothing changes, else a new object.

        Raises:
            TypeError: ``settings`` is not a ``cls``.
            SettingsError: a bad value in ``changes`` (a
                :class:`~granpde.core.errors.SettingsTypeError` for a value of
                the wrong kind), or an unknown field.
        """
        if settings is not None and not isinstance(settings, cls):
            msg = (
                f"{owner}: settings must be a granpde.{cls.__name__}, "
                f"got {type(settings).__name__}"
            )
            raise TypeError(msg)
        if settings is not None and not changes:
            return settings
        token = _OWNER.set(owner)
        try:
            return cls(**changes) if settings is None else settings.replace(**changes)
        finally:
            _OWNER.reset(token)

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
