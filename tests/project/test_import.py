"""The package face: light to import, complete, every name from its own module."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from types import ModuleType

import pytest
from helpers import ROOT

import granpde
from granpde.core.deprecation import MOVED_MODULES

#: what ``import granpde`` and ``granpde --help`` must not load
HEAVY = ("numba", "pde", "xarray", "scipy", "dask", "distributed", "matplotlib")


def loaded_after(code: str) -> list[str]:
    """The heavy top-level modules in ``sys.modules`` after ``code`` ran in a
    fresh interpreter (run from a neutral folder, importing this tree)."""
    probe = (
        "import sys, json\n"
        f"{code}\n"
        f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # a process: a fresh interpreter (what importing loads)
    out = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT.parent,
        check=True,
        timeout=120,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_granpde_loads_no_heavy_module():
    assert loaded_after("import granpde; granpde.__version__") == []


def test_light_names_stay_light():
    """The settings, parameters and exceptions need none of the solvers."""
    code = (
        "import granpde\n"
        "granpde.Params, granpde.RelaxSettings, granpde.SteadySettings\n"
        "granpde.RelaxationError, granpde.NumericalError, granpde.Executor"
    )
    assert loaded_after(code) == []


@pytest.mark.parametrize("argv", [["--help"], ["relax", "--help"], ["sweep", "-h"]])
def test_cli_help_loads_no_heavy_module(argv):
    code = (
        "import contextlib, io\n"
        "from granpde.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        f"        main({argv!r})\n"
        "    except SystemExit as exc:\n"
        "        assert exc.code == 0, exc.code"
    )
    # no heavy module, and not even numpy (one interpreter checks both)
    assert loaded_after(f"{code}\nimport sys\nassert 'numpy' not in sys.modules") == []


def test_plotting_loads_matplotlib_only_for_a_figure():
    # moved from plotting/test_plotting.py: one helper for fresh-interpreter probes
    assert "matplotlib" not in loaded_after("import granpde.plotting.figures")


def test_a_solver_name_loads_its_module():
    assert "numba" in loaded_after("import granpde; granpde.relax")


def test_all_is_complete_and_every_name_resolves():
    for name in granpde.__all__:
        assert getattr(granpde, name) is not None, name
    # besides the submodules loaded so far, dir() shows exactly __all__
    public = {
        n
        for n in dir(granpde)
        if not n.startswith("_") and not isinstance(getattr(granpde, n), ModuleType)
    }
    assert public == set(granpde.__all__) - {"__version__"}
    # the names issue 17 asked for in the face
    wanted = {
        "Executor",
        "ExecutorError",
        "PhysicalRangeWarning",
        "Scene",
        "load_scene",
        "run_scene",
        "SceneError",
        "write_netcdf",
    }
    assert wanted <= set(granpde.__all__)


@pytest.mark.parametrize("name", [n for n in granpde.__all__ if n != "__version__"])
def test_a_face_name_is_the_object_of_its_home_module(name):
    value = getattr(granpde, name)
    home = importlib.import_module(value.__module__)
    assert home.__name__.startswith("granpde.")
    assert getattr(home, name) is value
    assert name in home.__all__


#: the public functions whose old flat module had their name
SHARED_NAMES = (
    "relax",
    "compare",
    "sensitivity",
    "stability",
    "branch",
    "fit",
    "fit_joint",
)


def test_a_function_is_not_shadowed_by_its_module():
    """The modules that define relax, compare, ... live in subpackages whose
    names differ from the functions: loading them (as ``granpde.studies.case``
    does) leaves ``granpde.relax`` the function, with no guard on the package."""
    code = (
        "import granpde.studies.case, granpde.analysis.fit, granpde.analysis.branch\n"
        "import granpde.relaxation.run, types\n"
        "assert not any(isinstance(getattr(granpde, n), types.ModuleType)\n"
        f"    for n in {SHARED_NAMES!r})\n"
        "assert type(granpde).__setattr__ is types.ModuleType.__setattr__"
    )
    loaded_after(code)  # raises CalledProcessError if the assertion fails


def test_old_module_paths_work_with_a_deprecation_warning():
    """``import granpde.<old>`` (the flat layout of 0.2) gives the module at
    its new path, read and written through, with a DeprecationWarning that
    names the new path; a function of the same name still calls. One fresh
    interpreter for all of them: binding an old path on the package is what
    is tested, and it must not leak into the other tests."""
    code = (
        "import importlib, warnings, granpde\n"
        "from granpde.core.deprecation import MOVED_MODULES\n"
        "for old, new in MOVED_MODULES.items():\n"
        "    new = 'granpde.' + new\n"
        "    with warnings.catch_warnings(record=True) as w:\n"
        "        warnings.simplefilter('always')\n"
        "        alias = importlib.import_module('granpde.' + old)\n"
        "    assert any(issubclass(x.category, DeprecationWarning)\n"
        "               and new in str(x.message) for x in w), (old, w)\n"
        "    target = importlib.import_module(new)\n"
        "    name = next(n for n in dir(target) if not n.startswith('__'))\n"
        "    assert getattr(alias, name) is getattr(target, name), old\n"
        "    alias.PATCHED_THROUGH_OLD_PATH = old\n"
        "    assert target.PATCHED_THROUGH_OLD_PATH == old\n"
        f"    if old in {SHARED_NAMES!r}:\n"
        "        assert callable(getattr(granpde, old)), old\n"
    )
    loaded_after(code)
    assert len(MOVED_MODULES) == 36  # every flat module of 0.2 but the four kept


def test_submodules_are_attributes_and_unknown_names_are_not():
    assert granpde.steady.solve.__name__ == "granpde.steady.solve"
    from granpde.relaxation import banded

    assert banded.KL == banded.KU == 3
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        granpde.no_such_name  # noqa: B018


def test_version_has_one_home():
    from granpde import _version

    assert granpde.__version__ == _version.__version__
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'attr = "granpde._version.__version__"' in pyproject


def test_params_take_numpy_reals_but_not_complex_without_importing_numpy():
    """Params checks numbers with numbers.Real (params imports no numpy)."""
    import numpy as np

    p = granpde.Params(B31=np.float32(1.5), M2=np.int64(3))
    assert (p.B31, p.M2) == (1.5, 3.0)
    assert type(p.B31) is float
    for bad in (np.complex128(1.0), np.bool_(True), True, "1"):
        with pytest.raises(TypeError, match="B31=.* must be a real number"):
            granpde.Params(B31=bad)
