"""The package face: light to import, complete, every name from its own module."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

import granpde

ROOT = Path(__file__).resolve().parents[1]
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
    # moved from test_plotting.py: one helper for fresh-interpreter probes
    assert "matplotlib" not in loaded_after("import granpde.plotting")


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


def test_a_function_is_not_shadowed_by_its_module():
    """relax, compare, sensitivity and fit are functions and modules: loading
    the modules first (as ``granpde.case`` and ``granpde.fit`` do) must not
    make ``granpde.relax`` the module."""
    code = (
        "import granpde.case, granpde.fit, types\n"
        "assert not any(isinstance(getattr(granpde, n), types.ModuleType)\n"
        "    for n in ('relax', 'compare', 'sensitivity', 'fit'))"
    )
    loaded_after(code)  # raises CalledProcessError if the assertion fails
    for name in ("relax", "compare", "sensitivity", "fit"):
        module = importlib.import_module(f"granpde.{name}")
        assert getattr(granpde, name) is getattr(module, name)


def test_submodules_are_attributes_and_unknown_names_are_not():
    assert granpde.steady.__name__ == "granpde.steady"
    from granpde import banded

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
