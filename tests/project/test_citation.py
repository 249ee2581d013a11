"""CITATION.cff: granpde and the paper it implements, cited in README and docs."""

from __future__ import annotations

import re

import yaml
from helpers import ROOT

import granpde

TITLE = "Normal stress effects in the gravity driven flow of granular materials"
AUTHORS = ("Wu", "Aubry", "Antaki", "Massoudi")


def test_citation_file_names_granpde_and_the_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["version"] == granpde.__version__
    assert cff["license"] == "MIT"
    (paper,) = [r for r in cff["references"] if r["type"] == "article"]
    assert paper["title"] == TITLE
    assert tuple(a["family-names"] for a in paper["authors"]) == AUTHORS
    for key in ("message", "title", "authors"):
        assert cff[key], key


def test_readme_and_landing_page_cite_the_paper():
    for page in ("README.md", "docs/index.md"):
        text = re.sub(r"\s+", " ", (ROOT / page).read_text())
        assert TITLE in text, page
        assert "Wu, Nadine Aubry, James F. Antaki and Mehrdad Massoudi" in text, page
        assert "CITATION.cff" in text, page
