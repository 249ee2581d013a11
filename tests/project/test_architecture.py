"""docs/architecture.md and the import graph are true of the code."""

from __future__ import annotations

import ast
import functools
import re

import pytest
from helpers import ROOT

PACKAGE = ROOT / "granpde"
#: the one subpackage allowed imports of granpde's own modules inside
#: functions: its commands import their modules when they run, so that
#: ``granpde --help`` loads no solver (the measured reason is beside its imports)
LAZY = "cli"


@functools.cache
def modules() -> dict[str, ast.Module]:
    """Every module of the package, by dotted name below ``granpde``
    (parsed once for the tests of this file, which only read the trees)."""
    return {
        ".".join(path.relative_to(PACKAGE).with_suffix("").parts): ast.parse(
            path.read_text(), filename=str(path)
        )
        for path in sorted(PACKAGE.rglob("*.py"))
    }


def mapped_modules(text: str) -> list[str]:
    """The file names of the first column of the module map's table."""
    section = text.split("## Module map", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `granpde/([\w/]+\.py)` \|", section, flags=re.M)


def test_the_module_map_names_every_module_and_only_those():
    text = (ROOT / "docs" / "architecture.md").read_text()
    mapped = mapped_modules(text)
    assert len(mapped) == len(set(mapped)), "a module appears twice in the map"
    files = {str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")}
    assert sorted(files - set(mapped)) == [], "modules missing from the map"
    assert sorted(set(mapped) - files) == [], "the map names modules that do not exist"


def test_the_module_map_has_no_hand_kept_line_counts():
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text.split("## Module map", 1)[1].split("\n## ", 1)[0]
    header = next(line for line in section.splitlines() if line.startswith("|"))
    assert "lines" not in header


def test_the_map_check_sees_a_missing_and_a_stale_row():
    table = "## Module map\n\n| module | job |\n|---|---|\n| `granpde/model.py` | x |\n"
    assert mapped_modules(table) == ["model.py"]
    assert mapped_modules(table.replace("model.py", "gone.py")) == ["gone.py"]


def imports_of(tree: ast.Module, *, top_level: bool) -> list[ast.ImportFrom]:
    """Relative imports of a module: at its top level, or anywhere else."""
    top = [n for n in tree.body if isinstance(n, ast.ImportFrom) and n.level]
    if top_level:
        return top
    return [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.ImportFrom) and n.level and n not in top
    ]


def imported_modules(name: str, tree: ast.Module, *, top_level=True) -> set[str]:
    """granpde modules that ``name`` imports at its top level (or elsewhere)."""
    package = package_of(name)
    out = set()
    for node in imports_of(tree, top_level=top_level):
        parts = package.split(".") if package else []
        base = ".".join(parts[: len(parts) - (node.level - 1)])
        if node.module:
            out.add(".".join(filter(None, [base, node.module])))
        else:
            out.update(".".join(filter(None, [base, a.name])) for a in node.names)
    return out


def late_imported_modules(name: str, tree: ast.Module) -> set[str]:
    return imported_modules(name, tree, top_level=False)


def package_of(name: str) -> str:
    """The package a module's relative imports start from (dotted, below
    ``granpde``): a package's ``__init__`` is its own package."""
    return name.rpartition(".")[0]


def test_internal_imports_are_at_the_top():
    late = {
        name: [node.lineno for node in imports_of(tree, top_level=False)]
        for name, tree in modules().items()
        if name.split(".")[0] != LAZY
    }
    assert {k: v for k, v in late.items() if v} == {}


def layers(text: str) -> dict[str, set[str]]:
    """The page's table of subpackages and what each may import."""
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    out = {}
    for name, allowed in re.findall(r"^\| `(\w+)` \| ([^|]*) \|", section, re.M):
        out[name] = set(re.findall(r"`(\w+)`", allowed))
    return out


def subpackage(module: str) -> str:
    """The subpackage (or top-level module) a dotted module name belongs to."""
    return module.split(".")[0] if module else "__init__"


def test_subpackages_import_only_the_layers_below_them():
    allowed = layers((ROOT / "docs" / "architecture.md").read_text())
    found = {}
    for name, tree in modules().items():
        here = subpackage(name)
        for dep in imported_modules(name, tree) | late_imported_modules(name, tree):
            there = subpackage(dep)
            if there != here and there not in allowed[here]:
                found.setdefault(name, set()).add(dep)
    assert found == {}
    # every subpackage and top-level module of the package is in the table
    names = {subpackage(name) for name in modules()}
    assert names == set(allowed)


def test_the_layer_table_has_no_cycle():
    allowed = layers((ROOT / "docs" / "architecture.md").read_text())
    order = []
    todo = dict(allowed)
    while todo:
        ready = [n for n, deps in todo.items() if deps <= set(order)]
        assert ready, f"the layers have a cycle among {sorted(todo)}"
        order += sorted(ready)
        for n in ready:
            del todo[n]


def test_the_import_graph_has_no_cycle():
    graph = {name: imported_modules(name, tree) for name, tree in modules().items()}
    done: set[str] = set()

    def visit(name: str, path: tuple[str, ...]) -> None:
        if name in path:
            pytest.fail(f"import cycle: {' -> '.join((*path, name))}")
        if name in done or name not in graph:
            return
        for dep in sorted(graph[name]):
            visit(dep, (*path, name))
        done.add(name)

    for name in graph:
        visit(name, ())


def defined_names(tree: ast.Module) -> set[str]:
    """Names a module defines itself at its top level (not imported ones)."""
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                for t in ast.walk(target):
                    if isinstance(t, ast.Name):
                        names.add(t.id)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


def exported_names(tree: ast.Module) -> list[str]:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return [
                e.value for e in node.value.elts if isinstance(e, ast.Constant)
            ]  # the package's own list is built from _EXPORTS: see test_import
    return []


def test_no_module_re_exports_another_modules_names():
    foreign = {}
    for name, tree in modules().items():
        if name == "__init__":
            continue  # the package face: tested in project/test_import.py
        own = defined_names(tree)
        stray = [n for n in exported_names(tree) if n not in own]
        if stray:
            foreign[name] = stray
    assert foreign == {}


#: the most code lines (docstring, comments and blank lines excluded) a function
#: of granpde/ may have; longer ones hold more than one job
MAX_FUNCTION_LINES = 80


def code_lines(node: ast.FunctionDef | ast.AsyncFunctionDef, lines: list[str]) -> int:
    """Lines of a function's body that hold code (its docstring left out)."""
    body = node.body
    start = body[0].lineno
    first = body[0]
    if (
        isinstance(first, ast.Expr)
        and isinstance(first.value, ast.Constant)
        and isinstance(first.value.value, str)
    ):
        start = first.end_lineno + 1
    text = lines[start - 1 : node.end_lineno]
    return sum(1 for line in text if line.strip() and not line.strip().startswith("#"))


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``name (n lines)`` of every function of ``source`` above ``limit``."""
    tree, lines = ast.parse(source), source.splitlines()
    return [
        f"{node.name} ({code_lines(node, lines)} lines)"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and code_lines(node, lines) > limit
    ]


def test_no_function_is_longer_than_the_limit():
    found = {
        str(path.relative_to(ROOT)): long
        for path in sorted(PACKAGE.rglob("*.py"))
        if (long := long_functions(path.read_text()))
    }
    assert found == {}


#: the most lines a module of granpde may have: a longer one is a subsystem
#: that wants a package of parts (issue 26 found six of 840-1900 lines)
MAX_MODULE_LINES = 600


def test_no_module_is_longer_than_the_limit():
    found = {
        str(path.relative_to(ROOT)): n
        for path in sorted(PACKAGE.rglob("*.py"))
        if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert found == {}


def test_every_subpackage_is_in_the_layer_table():
    allowed = layers((ROOT / "docs" / "architecture.md").read_text())
    folders = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    assert folders <= set(allowed), sorted(folders - set(allowed))


def test_the_length_check_counts_code_only():
    body = "\n".join(f"    x{i} = {i}" for i in range(5))
    source = f'def f():\n    """Doc.\n\n    More.\n    """\n    # why\n\n{body}\n'
    assert long_functions(source, limit=5) == []
    assert long_functions(source, limit=4) == ["f (5 lines)"]


#: private names of granpde a test may use: the version module pyproject reads
ALLOWED_PRIVATE = {"_version"}


#: the calls that name an attribute by a string: ``monkeypatch.setattr(C,
#: "_x", ...)``, ``setattr(C, "_x", ...)``; monkeypatch's one-string form
#: ``monkeypatch.setattr("granpde.a._x", ...)`` names the module too
BY_NAME = {"setattr", "getattr", "delattr", "hasattr"}


def private_uses(tree: ast.Module) -> list[str]:
    """granpde names with a leading underscore that a test imports, reads or
    patches (named by a string in a setattr/getattr/delattr call).

    Tests pin behaviour, not internals: a private name may change with no
    notice, and a test that pins it fails for the wrong reason.
    """

    def private(name: str) -> bool:
        return (
            name.startswith("_")
            and not name.startswith("__")
            and name not in ALLOWED_PRIVATE
        )

    modules: set[str] = set()  # local names bound to granpde modules
    imported: set[str] = set()  # local names bound to granpde's objects
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "granpde":
                    modules.add(alias.asname or "granpde")
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
            "granpde"
        ):
            for alias in node.names:
                if private(alias.name):
                    found.append(f"{node.module}.{alias.name}")
                # a submodule imported by name (from granpde import plotting)
                elif node.module == "granpde" and alias.name.islower():
                    modules.add(alias.asname or alias.name)
                else:
                    imported.add(alias.asname or alias.name)

    def of_granpde(target: ast.expr) -> bool:
        """``target`` is a granpde module or one of its objects: a name
        bound to one (or an attribute of it), or
        ``sys.modules["granpde..."]``."""
        while isinstance(target, ast.Attribute):
            target = target.value
        if isinstance(target, ast.Subscript):
            key = target.slice
            return isinstance(key, ast.Constant) and str(key.value).startswith(
                "granpde"
            )
        return isinstance(target, ast.Name) and target.id in modules | imported

    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and private(node.attr):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in modules:
                found.append(f"{ast.unparse(node)}")
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else None
            called = func.id if isinstance(func, ast.Name) else called
            if called not in BY_NAME:
                continue
            first, *rest = node.args
            if isinstance(first, ast.Constant) and isinstance(first.value, str):
                parts = first.value.split(".")  # monkeypatch's one-string form
                if parts[0] == "granpde" and any(map(private, parts)):
                    found.append(first.value)
            elif (
                rest
                and isinstance(rest[0], ast.Constant)
                and isinstance(rest[0].value, str)
                and private(rest[0].value)
                and of_granpde(first)
            ):
                found.append(f"{ast.unparse(first)}.{rest[0].value}")
    return found


#: the private names a test patches on purpose, by file, each with its reason
#: (a test here fails when the name moves: update the entry with it)
PATCHED_PRIVATE = {
    ("cli/test_cli.py", "solve._cmd_steady"): "a command that warns, to reach main()'s"
    " warning filter; no public seam below main() that runs no solve",
    (
        "studies/test_executor.py",
        "solve._cmd_compare",
    ): "a command that raises KilledWorker,"
    " to reach main()'s exit status for it from any command",
    ("studies/test_executor.py", "Executor._client"): "a Dask client whose workers die;"
    " Executor takes a real distributed.Client only",
    (
        "steady/test_collocation.py",
        "driver._COLD_ITERATIONS",
    ): "one Newton iteration per"
    " cold start: a failure without continuation (no setting caps it)",
    ("steady/test_collocation.py", "problem_module._newton_kernel"): "a compiled kernel"
    " that raises"
    " numba's ZeroDivisionError; the real reproducer (ZERO_DIVISION) needs a"
    " long continuation",
    ("steady/test_collocation.py", "problem_module._reduced_step_checked"): "as"
    " _newton_kernel,"
    " for the checked reduced step",
}


def test_tests_use_no_private_names_of_granpde():
    found = {
        (str(path.relative_to(ROOT / "tests")), use)
        for path in sorted((ROOT / "tests").rglob("*.py"))
        for use in private_uses(ast.parse(path.read_text()))
    }
    assert sorted(found - set(PATCHED_PRIVATE)) == []
    assert sorted(set(PATCHED_PRIVATE) - found) == [], "stale entries"


def test_the_private_name_check_sees_imports_and_attributes():
    source = (
        "import granpde.steady.collocation as C\n"
        "from granpde import plotting\n"
        "from granpde.steady.solve import _solve, solve_steady\n"
        "from granpde import _version\n"
        "C._coef(1)\nplotting._save\nplotting.plot_profiles\nC.__name__\n"
        "from granpde.cli import main\n"
        'monkeypatch.setattr(C, "_COLD", 1)\n'
        'monkeypatch.setattr(C.Solver, "__init__", f)\n'
        'monkeypatch.setattr("granpde.io.files._place", f)\n'
        'monkeypatch.setattr("sys.argv", ["granpde"])\n'
        'monkeypatch.delattr(sys.modules["granpde.cli"], "_cmd_fit")\n'
        'monkeypatch.setattr(sys.modules["granpde.cli"], "main", f)\n'
        'setattr(main, "_x", 1)\ngetattr(other, "_y")\n'
    )
    assert sorted(private_uses(ast.parse(source))) == sorted(
        [
            "granpde.steady.solve._solve",
            "C._coef",
            "plotting._save",
            "C._COLD",
            "granpde.io.files._place",
            "sys.modules['granpde.cli']._cmd_fit",
            "main._x",
        ]
    )
