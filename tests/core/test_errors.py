"""The one errors module: every exception and warning of granpde is defined in
granpde.core.errors, and its old homes still import it."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import granpde
from granpde.core import errors

#: classes still defined in their own modules, moved by the other helpers of
#: issue 26 (steady; fit/branch/continuation; settings/checks/io). The
#: integrator empties this set once their branches are merged; a name stays
#: here only while its class is defined outside granpde.core.errors (checked
#: below, so the list cannot go stale).
PENDING: set[str] = set()

#: classes that stay where they are, and why
EXEMPT = {
    # subclasses py-pde's FinishedSimulation (how a py-pde run ends, not a
    # failure): defining it here would import py-pde with every error
    # (test_import keeps ``import granpde`` free of it)
    "SteadyStateReached",
    # private control flow, raised and caught inside one module, never seen
    # by a caller: a continuation corrector's failure (the step is halved)
    "_Failure",
}


def _exception_classes() -> dict[str, type]:
    """Every exception or warning class defined in a module of granpde, by
    ``module:name``."""
    found = {}
    for info in pkgutil.walk_packages(granpde.__path__, "granpde."):
        if info.name.endswith("__main__"):
            continue  # running it would run the command line
        module = importlib.import_module(info.name)
        for obj in vars(module).values():
            if (
                inspect.isclass(obj)
                and issubclass(obj, BaseException)
                and obj.__module__.split(".")[0] == "granpde"
            ):
                found[f"{obj.__module__}:{obj.__qualname__}"] = obj
    return found


CLASSES = _exception_classes()


def test_the_walk_sees_the_classes():
    # a walk that imported nothing would pass the test below vacuously
    assert "granpde.core.errors:NumericalError" in CLASSES
    assert len(CLASSES) >= 20, sorted(CLASSES)


def test_every_exception_and_warning_is_defined_in_the_errors_module():
    outside = sorted(
        key
        for key, cls in CLASSES.items()
        if cls.__module__ != "granpde.core.errors"
        and cls.__name__ not in PENDING | EXEMPT
    )
    assert outside == [], (
        "define these in granpde/core/errors.py (and import them back "
        f"where they were): {outside}"
    )


def test_pending_names_are_still_outside():
    # once a class has moved, its name must leave PENDING
    moved = sorted(
        name
        for name in PENDING
        if any(
            cls.__name__ == name and cls.__module__ == "granpde.core.errors"
            for cls in CLASSES.values()
        )
    )
    assert moved == [], f"moved to granpde.core.errors: drop from PENDING: {moved}"


@pytest.mark.parametrize(
    ("module", "name"),
    [
        ("granpde.datasets", "DatasetError"),
        ("granpde.studies.executor", "ExecutorError"),
        ("granpde.studies.scene", "SceneError"),
        ("granpde.studies.sweeps", "SweepError"),
        ("granpde.analysis.linear_stability", "StabilityError"),
        ("granpde.core.params", "ParameterWarning"),
        ("granpde.core.params", "PhysicalRangeWarning"),
        ("granpde.core.interrupt", "Terminated"),
        ("granpde.relaxation.fv_steady", "FiniteVolumeSteadyError"),
        ("granpde", "StabilityError"),
        ("granpde", "ParameterWarning"),
    ],
)
def test_old_homes_import_the_class_back(module, name):
    assert getattr(importlib.import_module(module), name) is getattr(errors, name)


def test_the_table_names_every_class():
    # the module's docstring is the one table of granpde's exceptions
    table = errors.__doc__
    names = {cls.__name__ for cls in CLASSES.values() if cls.__name__[0] != "_"}
    missing = sorted(name for name in names if f"\n{name} " not in table)
    assert missing == [], f"rows missing from granpde.core.errors' table: {missing}"


def test_errors_module_imports_no_granpde_module():
    # params, checks, interrupt import it: it must import none of them back
    source = inspect.getsource(errors)
    assert "from ." not in source
    assert "import granpde" not in source


@pytest.mark.parametrize(
    ("nbytes", "text"),
    [
        (512, "512 B"),
        (999.6, "1 kB"),
        (8_200, "8.2 kB"),
        (999_949, "999.9 kB"),
        # these wrote "1000 kB" and "1000 MB": the unit chosen before rounding
        (999_950, "1 MB"),
        (999_950_000, "1 GB"),
        (820e6, "820 MB"),
        (3.24e9, "3.2 GB"),
        (1.1e12, "1.1 TB"),
    ],
)
def test_format_bytes_never_writes_1000_of_a_unit(nbytes, text):
    assert errors.format_bytes(nbytes) == text
