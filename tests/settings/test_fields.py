"""The one coercion of a settings value (SettingsBase.resolve): the same wrong
value gives the same exception and message from every entry point."""

from __future__ import annotations

import re
import warnings

import pytest

import granpde
from granpde import Params
from granpde.core.errors import SettingsError, SettingsTypeError
from granpde.settings import RelaxSettings, SteadySettings

N_ALLOWED = "must be an integer in [4, 1000000]"

#: the entry points that take n (a RelaxSettings field) as a keyword override
N_CALLS = {
    "relax": lambda n: granpde.relax(Params(), n=n),
    "sensitivity": lambda n: granpde.sensitivity(Params(), n=n),
    "stability": lambda n: granpde.stability(Params(), n=n),
    "fit": lambda n: granpde.fit(None, "S", n=n),
}


@pytest.mark.parametrize("owner", sorted(N_CALLS))
@pytest.mark.parametrize("n", ["3", 2.5, True])
def test_a_bad_n_reads_the_same_from_every_entry_point(owner, n):
    # the same value, the same class and message, the entry point named
    expected = f"{owner}: n={n!r} is not allowed: {N_ALLOWED}"
    with pytest.raises(SettingsTypeError) as err:
        N_CALLS[owner](n)
    assert str(err.value) == expected
    assert (err.value.name, err.value.value) == ("n", n)


@pytest.mark.parametrize("owner", sorted(N_CALLS))
def test_an_n_out_of_range_reads_the_same_from_every_entry_point(owner):
    with pytest.raises(SettingsError) as err:
        N_CALLS[owner](3)
    assert not isinstance(err.value, TypeError)
    assert str(err.value) == f"{owner}: n=3 is not allowed: {N_ALLOWED}"


def test_solve_steady_names_itself_for_a_bad_override():
    with pytest.raises(SettingsTypeError) as err:
        granpde.solve_steady(Params(), max_nodes="3")
    assert str(err.value) == (
        "solve_steady: max_nodes='3' is not allowed: must be an integer, in [41, 1e7]"
    )


def test_the_class_itself_names_the_class_and_resolve_names_the_owner():
    with pytest.raises(SettingsTypeError, match=r"^RelaxSettings: n='3' "):
        RelaxSettings(n="3")
    with pytest.raises(SettingsTypeError, match=r"^relax: n='3' "):
        granpde.relax(Params(), RelaxSettings(n=16), n="3")
    # the owner does not outlive the call: the class names itself again
    with pytest.raises(SettingsTypeError, match=r"^RelaxSettings: n='3' "):
        RelaxSettings(n="3")


@pytest.mark.parametrize(
    ("cls", "owner"),
    [(RelaxSettings, "relax"), (SteadySettings, "solve_steady")],
)
def test_a_settings_object_of_the_wrong_class_is_a_type_error(cls, owner):
    other = SteadySettings() if cls is RelaxSettings else RelaxSettings()
    with pytest.raises(TypeError) as err:
        cls.resolve(other, owner)
    assert str(err.value) == (
        f"{owner}: settings must be a granpde.{cls.__name__}, "
        f"got {type(other).__name__}"
    )


def test_resolve_returns_the_same_object_without_changes_and_builds_defaults():
    s = RelaxSettings(n=32)
    assert RelaxSettings.resolve(s, "relax") is s
    assert RelaxSettings.resolve(None, "relax") == RelaxSettings()
    assert RelaxSettings.resolve(s, "relax", n=64) == s.replace(n=64)
    # a mapping of solver options is converted as the constructor does
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = RelaxSettings.resolve(
            None, "relax", method="py-pde:explicit", solver_options={"adaptive": True}
        )
    assert got.solver_options == (("adaptive", True),)


# --- moved from test_settings_rules.py ---


RANGE = re.compile(r"in ([\[(])([-+0-9.e]+), ([-+0-9.e]+)([\])])$")


FIELDS = [
    (cls, name)
    for cls in (SteadySettings, RelaxSettings)
    for name in cls.names()
    if RANGE.search(cls.spec(name).allowed)
]


def test_the_ranged_fields_are_found():
    names = {name for _, name in FIELDS}
    assert {"tol", "max_nodes", "n", "max_steps", "continuation_ratio"} <= names
    assert len(FIELDS) >= 15


@pytest.mark.parametrize(
    ("cls", "name"), FIELDS, ids=lambda x: getattr(x, "__name__", x)
)
def test_words_and_check_agree_at_both_bounds(cls, name):
    spec = cls.spec(name)
    left, lo, hi, right = RANGE.search(spec.allowed).groups()
    lo, hi = float(lo), float(hi)
    step = 1 if spec.kind is int else 1e-9 * max(1.0, abs(lo), abs(hi))
    kind = int if spec.kind is int else float
    assert spec.check(kind(lo)) is (left == "[")
    assert spec.check(kind(hi)) is (right == "]")
    assert not spec.check(kind(lo - step)) and not spec.check(kind(hi + step))
    assert spec.check(kind(lo + step)) and spec.check(kind(hi - step))


def test_a_value_outside_is_refused_with_the_same_words():
    with pytest.raises(SettingsError, match=r"secant=2\.0 .* must be in \[0, 1\]"):
        RelaxSettings(method="ptc", secant=2.0)
    with pytest.raises(SettingsError, match=r"must be an integer, in \[1, 1e9\]"):
        RelaxSettings(max_steps=1.5)
    with pytest.raises(SettingsError, match=r"tol=1\.0 .* must be in \(0, 1\)"):
        SteadySettings(tol=1.0)
