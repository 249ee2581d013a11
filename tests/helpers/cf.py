"""The CF check of a written NetCDF file: the IOOS compliance-checker's findings
at cf:1.11, and the file read back by the netCDF-C library.

netCDF4 and compliance-checker are imported when a check runs (a test without
them skips), so that modules using these helpers collect without them.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest

from granpde.io.netcdf import CONVENTIONS

_SUITE = None  # the checker, loaded by the first cf_findings


def cf_findings(path: Path) -> list[str]:
    """Every error, warning and suggestion of the checker at cf:1.11 (and any
    check that crashed), as readable lines."""
    global _SUITE
    if _SUITE is None:
        CheckSuite = pytest.importorskip("compliance_checker.runner").CheckSuite
        _SUITE = CheckSuite()
        with warnings.catch_warnings():
            # compliance-checker warns about its own deprecated IOOS SOS
            # checker when it loads them all (wherever the first file is
            # checked: analysis/test_fit.py, analysis/test_sensitivity.py use this too)
            warnings.filterwarnings(
                "ignore", "The ioos_sos checker is deprecated", DeprecationWarning
            )
            _SUITE.load_all_available_checkers()
    ds = _SUITE.load_dataset(str(path))
    with _geophysical_variables_once():
        results, crashed = _SUITE.run_all(ds, ["cf:1.11"], skip_checks=[])["cf:1.11"]
    report = _SUITE.build_structure("cf:1.11", results, str(path), 1)
    lines = [f"check {name} crashed: {err[0]!r}" for name, err in crashed.items()]
    for level in ("high_priorities", "medium_priorities", "low_priorities"):
        lines += [
            f"{level}: {r.name}: {msg}"
            for r in report[level]
            if r.value[0] != r.value[1]
            for msg in r.msgs or ["(no message)"]
        ]
    return lines


@contextlib.contextmanager
def _geophysical_variables_once() -> Iterator[None]:
    """The checker's list of a file's geophysical variables worked out once
    per file, not in each of the 9 checks that ask for it.

    ``CFBaseCheck._find_geophysical_vars`` means to cache it, but stores the
    list under ``str(ds)`` and looks it up under ``ds`` (compliance-checker
    6.1), so every check recomputes it, and each time asks every variable
    whether it is one (:func:`compliance_checker.cf.util.is_geophysical`):
    40 % of a check. The list depends on the file alone, which the checks
    only read: the results are the same (all 770 of the 32 files the default
    suite checks compared: name, value, messages, weight), in 0.17 s instead
    of 0.33 s a file (32 files, 3 interleaved runs: 10.5 -> 5.5 s).
    """
    from compliance_checker.cf import util

    real = util.get_geophysical_variables
    found: dict[int, list[str]] = {}

    def once(nc) -> list[str]:
        if id(nc) not in found:
            found[id(nc)] = real(nc)
        return list(found[id(nc)])  # a copy: a caller may change its list

    util.get_geophysical_variables = once  # the checks call it through util
    try:
        yield
    finally:
        util.get_geophysical_variables = real


def assert_cf_clean(path: Path) -> None:
    netCDF4 = pytest.importorskip("netCDF4")
    findings = cf_findings(path)
    assert not findings, f"{path.name}:\n" + "\n".join(findings)
    with netCDF4.Dataset(path) as nc:  # the netCDF-C library reads it
        assert nc.getncattr("Conventions") == CONVENTIONS
        assert nc.getncattr("title") and nc.getncattr("history")
        for name, var in nc.variables.items():
            if name in nc.dimensions:
                assert "_FillValue" not in var.ncattrs(), name
