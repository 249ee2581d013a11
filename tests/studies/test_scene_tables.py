"""The parameter tables of a scene ([params], [sweep], [grid]) follow one rule:
a table of parameter names, each set in one table only; the messages name the
key and what is wrong, the same words for every table."""

from __future__ import annotations

import pytest

from granpde.core.params import PARAM_INFO
from granpde.studies.scene import SceneError, parse_scene

KNOWN = f"unknown parameter; known: {', '.join(PARAM_INFO)}"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"params": 3}, "params: must be a table of parameter = value"),
        ({"sweep": [1, 2]}, "sweep: must be a table of parameter = [values]"),
        (
            {"grid": "G"},
            "grid: must be a table of parameter = [values] (Cartesian product)",
        ),
        ({"params": {"Gx": 1.0}}, f"params.Gx: {KNOWN}"),
        ({"sweep": {"Gx": [1.0]}}, f"sweep.Gx: {KNOWN}"),
        ({"grid": {"Gx": [1.0]}}, f"grid.Gx: {KNOWN}"),
        (
            {"params": {"G": 1.0}, "sweep": {"G": [2.0]}},
            "sweep.G: is also set in [params]; set it in one place",
        ),
        (
            {"params": {"G": 1.0}, "grid": {"G": [2.0]}},
            "grid.G: is also set in [params] or [sweep]; set it in one place",
        ),
        (
            {"sweep": {"G": [1.0]}, "grid": {"G": [2.0]}},
            "grid.G: is also set in [params] or [sweep]; set it in one place",
        ),
        (
            {"params": {"M2": 1.0}, "sweep": {"2M1+M2": [0.0]}},
            "sweep.2M1+M2: sets M2 = (2M1+M2) - 2 M1; do not also set M2",
        ),
    ],
)
def test_parameter_tables_name_the_key_and_the_rule(data, message):
    with pytest.raises(SceneError) as info:
        parse_scene(data)
    assert str(info.value) == f"<scene>: {message}"


def test_first_bad_key_of_a_table_is_the_one_named():
    # a wrong type before an unknown name: the keys are checked in file order
    with pytest.raises(SceneError, match=r"params\.G: must be a number"):
        parse_scene({"params": {"G": "fast", "Gx": 1.0}})


def test_normal_stress_alias_is_a_sweep_key_only():
    assert [p.c_normal for p in parse_scene({"sweep": {"2M1+M2": [0.0]}}).cases] == [
        0.0
    ]
    with pytest.raises(SceneError, match=r"params\.2M1\+M2: unknown parameter"):
        parse_scene({"params": {"2M1+M2": 0.0}})
    with pytest.raises(SceneError, match=r"grid\.2M1\+M2: unknown parameter"):
        parse_scene({"grid": {"2M1+M2": [0.0]}})
