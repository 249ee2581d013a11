"""The test suite's own rules: the suite mirrors the package, and no module of
``tests/`` imports a test module.

``tests/<sub>/`` holds the tests of the subpackage ``granpde/<sub>/``, one file
per unit, named after it: ``test_<module>.py`` for ``granpde/<sub>/<module>.py``
(or a package of it), ``test_<package>_<module>.py`` for a module of such a
package, ``test_<sub>.py`` for the subpackage's face and ``test_<sub>_<module>.py``
where the bare name is taken by another folder (pytest's default import mode
needs unique basenames). ``tests/project/`` holds the tests of the project
itself (the architecture, the docs pages, CI, the citation, the package face).

Helpers shared by several test modules live in ``tests/helpers/`` (and the
fixtures in ``tests/conftest.py``): a test module that imports another runs
that module's top level (its imports, its constants, sometimes its optional
dependencies) wherever it is collected, and ties the two files' layouts
together.
"""

from __future__ import annotations

import ast
from collections import Counter

from helpers import ROOT, TESTS

#: the folders of tests/ that are no subpackage's
NOT_A_SUBPACKAGE = {"helpers": "shared helpers, no tests", "project": "the project's"}
#: test files that pin a concern across the modules of their subpackage, none of
#: whose names they can take: the reason each
ACROSS = {
    "analysis/test_fit_coverage.py": "the Monte-Carlo coverage of fit's error"
    " bars: a property of the whole fit (problem, solve, result) together",
}


def imported_test_modules(tree: ast.Module) -> list[str]:
    """The ``test_*`` modules (and their submodules) that a module imports,
    at its top or inside a function."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names = [node.module or ""]
        else:
            continue
        found += [name for name in names if name.split(".")[0].startswith("test_")]
    return found


def test_no_test_module_imports_another():
    found = {
        str(path.relative_to(TESTS)): imports
        for path in sorted(TESTS.rglob("*.py"))
        if (imports := imported_test_modules(ast.parse(path.read_text())))
    }
    assert found == {}, "move the shared helpers to tests/helpers/"


def test_the_check_sees_imports_at_the_top_and_in_functions():
    source = (
        "from test_fit import TRUTH\n"
        "import test_steady as s\n"
        "from helpers.cf import assert_cf_clean\n"
        "import testing, conftest\n"
        "def f():\n    from test_disk import csv_data\n"
    )
    assert imported_test_modules(ast.parse(source)) == [
        "test_fit",
        "test_steady",
        "test_disk",
    ]


def test_helpers_import_without_the_optional_test_dependencies():
    """The CF helpers import netCDF4 and compliance-checker when a check
    runs: the modules using them collect where those are missing."""
    tree = ast.parse((TESTS / "helpers" / "cf.py").read_text())
    top = [
        alias.name if isinstance(node, ast.Import) else node.module
        for node in tree.body
        if isinstance(node, ast.Import | ast.ImportFrom)
        for alias in node.names
    ]
    optional = ("netCDF4", "compliance_checker")
    assert [name for name in top if name.split(".")[0] in optional] == []


def subpackages() -> set[str]:
    return {p.parent.name for p in (ROOT / "granpde").glob("*/__init__.py")}


def unit_names(sub: str) -> set[str]:
    """The names a test file of ``tests/<sub>/`` may take (after ``test_``)."""
    folder = ROOT / "granpde" / sub
    names = {sub}
    for path in folder.rglob("*.py"):
        parts = path.relative_to(folder).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts and not any(part.startswith("_") for part in parts):
            names.add("_".join(parts))
    return names | {f"{sub}_{name}" for name in names - {sub}}


def test_every_folder_of_tests_is_a_subpackage_or_the_project():
    folders = {
        p.name for p in TESTS.iterdir() if p.is_dir() and p.name != "__pycache__"
    }
    assert folders == subpackages() | set(NOT_A_SUBPACKAGE)
    assert sorted(p.name for p in TESTS.glob("test_*.py")) == [], "into a folder"
    # no package: tests/ (through conftest.py) is the one root on sys.path
    assert sorted(str(p.relative_to(TESTS)) for p in TESTS.rglob("__init__.py")) == [
        "helpers/__init__.py"
    ]


def test_every_test_file_is_named_after_a_unit_of_its_subpackage():
    wrong = []
    for sub in sorted(subpackages()):
        allowed = unit_names(sub)
        for path in sorted((TESTS / sub).glob("test_*.py")):
            rel = str(path.relative_to(TESTS))
            if path.stem.removeprefix("test_") not in allowed and rel not in ACROSS:
                wrong.append(rel)
    assert wrong == []
    assert sorted(rel for rel in ACROSS if not (TESTS / rel).exists()) == [], "stale"


def test_the_unit_names_of_a_subpackage():
    names = unit_names("analysis")
    assert {"analysis", "comparison", "fit", "fit_data", "branch_fast"} <= names
    assert {"analysis_comparison", "sensitivity_terms"} <= names
    assert "data" not in names and "fit_coverage" not in names


def test_test_file_names_are_unique():
    """pytest imports a test file by its basename (no packages under tests/)."""
    counts = Counter(p.name for p in TESTS.rglob("test_*.py"))
    assert sorted(name for name, n in counts.items() if n > 1) == []
