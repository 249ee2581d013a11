"""The test suite's own rules: no module of ``tests/`` imports a test module.

Helpers shared by several test modules live in ``tests/helpers/`` (and the
fixtures in ``tests/conftest.py``): a test module that imports another runs
that module's top level (its imports, its constants, sometimes its optional
dependencies) wherever it is collected, and ties the two files' layouts
together.
"""

from __future__ import annotations

import ast

from helpers import TESTS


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
