"""Helpers shared by test modules (no tests here): a test module imports them as
``from helpers.cf import assert_cf_clean`` (``tests/`` is on the path, through
``tests/conftest.py``).

:data:`ROOT` is the repository's root: the one way a test finds ``docs/``,
``README.md`` or ``benchmarks/``, wherever under ``tests/`` its file is.
"""

from __future__ import annotations

from pathlib import Path

#: the repository's root (the folder holding ``tests/``)
ROOT = Path(__file__).resolve().parents[2]
#: the test suite's folder
TESTS = ROOT / "tests"
