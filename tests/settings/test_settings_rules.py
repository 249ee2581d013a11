"""Each settings field's range is written once: the words of its messages
("in (0, 1)", "in [1, 1e9]") and its check come from the same bounds."""

from __future__ import annotations

import re

import pytest

from granpde import RelaxSettings, SettingsError, SteadySettings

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
