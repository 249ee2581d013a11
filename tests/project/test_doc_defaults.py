"""The pages that describe solve_steady name its current default method.

The defaults come from the settings specs (granpde.settings.specs); a page that
still calls solve_steady "scipy's solve_bvp" after the default changed fails
here, as the landing page, the quick start and help(granpde) once did.
"""

from __future__ import annotations

import re

import pytest
from helpers import ROOT

import granpde
from granpde import RelaxSettings, SteadySettings

PAGES = ["README.md", "docs/index.md", "docs/tutorials/quickstart.md"]


def _texts() -> list[tuple[str, str]]:
    texts = [(page, (ROOT / page).read_text()) for page in PAGES]
    return [*texts, ("help(granpde)", granpde.__doc__)]


def _sentences(text: str) -> list[str]:
    """Sentences of the prose (code blocks left out), line breaks joined."""
    prose = re.sub(r"```.*?```", " ", text, flags=re.DOTALL)
    flat = re.sub(r"\s+", " ", prose)
    return re.split(r"(?<=[.;:])\s+(?=[A-Z*`{(])", flat)


def _methods() -> list[str]:
    return re.findall(r"'(\w+)'", SteadySettings.spec("method").allowed)


def test_the_methods_are_read_from_the_spec():
    assert SteadySettings.spec("method").default in _methods()
    assert len(_methods()) >= 2


@pytest.mark.parametrize(("page", "text"), _texts(), ids=[p for p, _ in _texts()])
def test_pages_name_the_default_steady_method(page, text):
    default = SteadySettings.spec("method").default
    others = [m for m in _methods() if m != default]
    named = 0
    for s in _sentences(text):
        if "solve_steady" not in s:
            continue
        mentions_bvp = "solve_bvp" in s
        if mentions_bvp or default in s:
            named += 1
            # the sentence says which method is the default, and it is the spec's
            assert re.search(rf"default[^.;]*{default}|{default}[^.;]*default", s), (
                page,
                s,
            )
        for other in others:
            if mentions_bvp and other == "bvp":
                # scipy's solver is named only as the non-default method
                assert f'method="{other}"' in s or f"``method={other!r}``" in s, (
                    page,
                    s,
                )
    assert named, f"{page} does not say how solve_steady solves"


def test_pages_give_the_default_tolerance():
    # method-dependent: the default method's, as SteadySettings() resolves it
    tol = SteadySettings().tol
    for page, text in _texts():
        for value in re.findall(r"`tol` = ([0-9.e-]+)", text):
            assert float(value) == tol, (page, value)


# --- moved from test_settings_spec.py ---


def test_the_scene_docs_name_every_field():
    # docs/scenes.md's tables are the one hand-written list of the fields: they
    # may not fall behind the specs
    text = (ROOT / "docs" / "scenes.md").read_text()
    for cls, heading in ((SteadySettings, "[steady]"), (RelaxSettings, "[relax]")):
        section = text.split(f"### `{heading}`")[1].split("\n### ")[0]
        missing = [
            name
            for name in cls.names()
            if name != "keep_trajectory" and f"`{name}`" not in section
        ]
        assert not missing, (heading, missing)
