"""granpde.studies.cases: the one catalogue of named cases and the figure scenes."""

from __future__ import annotations

import pytest

from granpde import Params
from granpde.studies.cases import (
    CASES,
    EXTREME_CASES,
    FIGURE_CASES,
    HARD_CASES,
    PTC_TARGETS,
    get_case,
)
from granpde.studies.scene import (
    load_scene,
)

# --- moved from test_vocabulary.py ---


def test_the_catalogue_is_one_place():
    assert set(CASES) == set(FIGURE_CASES) | set(HARD_CASES)
    assert not set(FIGURE_CASES) & set(HARD_CASES)
    assert set(PTC_TARGETS) <= set(CASES)
    assert not set(EXTREME_CASES) & set(CASES)
    assert get_case("fig5") == Params(M2=94.0, alpha_deg=80.0)
    with pytest.raises(KeyError, match="'fig55' unknown; known: fig2"):
        get_case("fig55")
    with pytest.raises(TypeError):
        CASES["new"] = Params()  # read-only


@pytest.mark.parametrize("name", list(FIGURE_CASES))
def test_every_figure_case_is_a_curve_of_its_packaged_scene(name):
    scene = load_scene(name.split("_")[0])
    assert FIGURE_CASES[name] in scene.cases
