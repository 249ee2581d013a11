"""One name per concept on the package face (docs/architecture.md, "Names"):
``initial`` for a warm start, ``out`` for the one file a function writes,
``out_dir`` for a folder, ``progress=None``; the old names still work, with a
DeprecationWarning (issue 17, item 5)."""

from __future__ import annotations

import importlib
import inspect
import math
import pkgutil
import warnings

import numpy as np
import pytest

import granpde
from granpde import Params, RelaxSettings
from granpde.analysis.linear_stability import stability, steady_point
from granpde.analysis.sensitivity import steady_sensitivities, steady_state
from granpde.studies.executor import Executor
from granpde.studies.scene import (
    load_scene,
    parse_scene,
)
from granpde.studies.sweeps import sweep

SMALL = RelaxSettings(n=16)

#: the deprecated keywords of the face: (module.function, old name, new name)
DEPRECATED = {
    ("bench.run_bench", "out", "out_dir"),
    ("stress.run_stress", "out", "out_dir"),
    ("sweeps.sweep", "out", "out_dir"),
    ("runner.run_scene", "outdir", "out_dir"),
    ("tracker.ProfilePlotTracker.__init__", "outdir", "out_dir"),
    ("finite_volume.steady_sensitivities", "z0", "initial"),
    ("finite_volume.steady_state", "z0", "initial"),
    ("linear_stability.stability", "z0", "initial"),
    ("linear_stability.steady_point", "z0", "initial"),
}
#: old names of the concepts: a warm start, an output folder
OLD = {"z0", "outdir", "steady_initial", "relax_initial"}
#: where an old name is not the concept: the start of a traced path (with p0),
#: and the branch steady classes' start(params, z0) protocol
NOT_THE_CONCEPT = {"arclength.trace", "finite_volume.FiniteVolumeSteady.start",
                   "collocation.CollocationSteady.start"}  # fmt: skip
#: the functions whose ``out`` is the one file they write
OUT_IS_A_FILE = {"run.relax"}


def _public_signatures():
    """(module.qualname, signature) of every public function and method."""
    for info in pkgutil.walk_packages(granpde.__path__, "granpde."):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        module = importlib.import_module(info.name)
        short = info.name.rsplit(".", 1)[1]
        names = set(getattr(module, "__all__", ()))
        names |= {n for n, v in vars(module).items() if inspect.isfunction(v)}
        for name in sorted(names):
            obj = getattr(module, name)
            if name.startswith("_") or getattr(obj, "__module__", None) != (
                module.__name__
            ):
                continue
            if inspect.isfunction(obj):
                yield f"{short}.{name}", inspect.signature(obj)
            elif inspect.isclass(obj):
                for k, v in vars(obj).items():
                    if inspect.isfunction(v) and (k == "__init__" or k[0] != "_"):
                        yield f"{short}.{name}.{k}", inspect.signature(v)


SIGNATURES = dict(_public_signatures())


def test_the_scan_sees_the_face():
    assert {
        "run.relax",
        "case.run_case",
        "sweeps.sweep",
        "linear_stability.stability",
    } <= (set(SIGNATURES))
    assert "finite_volume.steady_state" in SIGNATURES


def test_old_names_are_only_deprecated_aliases():
    found = {
        (where, p)
        for where, sig in SIGNATURES.items()
        for p in sig.parameters
        if (p in OLD or (p == "out" and where not in OUT_IS_A_FILE))
        and where not in NOT_THE_CONCEPT
    }
    assert found == {(where, old) for where, old, _ in DEPRECATED}
    for where, old, new in DEPRECATED:
        sig = SIGNATURES[where]
        assert new in sig.parameters, where
        assert sig.parameters[old].default is None
        assert sig.parameters[old].kind is inspect.Parameter.KEYWORD_ONLY, where


def test_progress_defaults_to_none_everywhere():
    with_progress = {w: s for w, s in SIGNATURES.items() if "progress" in s.parameters}
    assert {"run.relax", "case.run_case", "runner.run_scene"} <= set(with_progress)
    for where, sig in with_progress.items():
        assert sig.parameters["progress"].default is None, where


@pytest.fixture(scope="module")
def state():
    """The steady state at 16 cells and its interleaved unknowns."""
    z, residual = steady_state(Params(), SMALL)
    return z, residual


def test_steady_state_initial_and_its_old_name(state):
    z, _ = state
    warm = steady_state(Params(), SMALL, initial=z)
    np.testing.assert_array_equal(warm[0], steady_state(Params(), SMALL, z)[0])
    with pytest.warns(
        DeprecationWarning, match=r"steady_state\(z0=...\) is deprecated"
    ):
        old = steady_state(Params(), SMALL, z0=z)
    np.testing.assert_array_equal(old[0], warm[0])
    with pytest.raises(TypeError, match="give initial= only"):
        steady_state(Params(), SMALL, initial=z, z0=z)


def test_steady_sensitivities_initial_and_its_old_name(state):
    z, _ = state
    new = steady_sensitivities(Params(), ["B31"], SMALL, initial=z)
    with pytest.warns(DeprecationWarning, match="use initial="):
        old = steady_sensitivities(Params(), ["B31"], SMALL, z0=z)
    np.testing.assert_array_equal(old.dU, new.dU)
    with pytest.raises(TypeError, match="steady_sensitivities: give initial="):
        steady_sensitivities(Params(), ["B31"], SMALL, initial=z, z0=z)


def test_stability_initial_and_its_old_name(state):
    z, _ = state
    p = Params()
    point = steady_point(p, SMALL, initial=z)
    with pytest.warns(DeprecationWarning, match=r"steady_point\(z0=...\)"):
        np.testing.assert_array_equal(steady_point(p, SMALL, z0=z)[0], point[0])
    new = stability(p, settings=SMALL, initial=z, check_convergence=False, modes=2)
    with pytest.warns(DeprecationWarning, match=r"stability\(z0=...\)"):
        old = stability(p, settings=SMALL, z0=z, check_convergence=False, modes=2)
    np.testing.assert_array_equal(old["U"], new["U"])  # the same steady state
    # ARPACK's start vector is random: the eigenvalues agree to round-off only
    np.testing.assert_allclose(old["growth_rate"], new["growth_rate"], rtol=1e-10)
    with pytest.raises(TypeError, match="stability: give initial= only"):
        stability(p, settings=SMALL, initial=z, z0=z)


def test_default_out_dir_and_its_old_name():
    from granpde.studies import runner

    scene = load_scene("fig2")
    assert "default_outdir" not in runner.__all__
    with pytest.warns(DeprecationWarning, match="use default_out_dir"):
        old = runner.default_outdir
    assert old is runner.default_out_dir
    with pytest.raises(AttributeError, match="no attribute 'default_outdirs'"):
        runner.default_outdirs  # noqa: B018
    assert old(scene) == runner.default_out_dir(scene)


# --- moved from test_vocabulary.py ---


SYNC = Executor("synchronous", progress=False)


def test_folders_are_out_dir_and_the_old_names_warn(tmp_path):
    from granpde.studies.bench import run_bench
    from granpde.studies.runner import run_scene
    from granpde.studies.stress import run_stress

    for func in (sweep, run_scene, run_bench, run_stress):
        assert "out_dir" in inspect.signature(func).parameters, func
    with pytest.warns(DeprecationWarning, match="sweep\\(out=...\\) is deprecated"):
        sweep(grid={"N": [0.4]}, executor=SYNC, out=tmp_path / "s", points=21)
    assert (tmp_path / "s" / "sweep.nc").is_file()
    with pytest.raises(TypeError, match="give out_dir= only"):
        sweep(grid={"N": [0.4]}, executor=SYNC, out=tmp_path, out_dir=tmp_path)
    scene = parse_scene(
        {"name": "q", "sweep": {"G": [2.5]}, "outputs": {"figure": False}}
    )
    with pytest.warns(DeprecationWarning, match="run_scene\\(outdir=...\\)"):
        result = run_scene(scene, outdir=tmp_path / "q", echo=False)
    assert result.out_dir == tmp_path / "q"
    with pytest.warns(DeprecationWarning, match="out_dir"):
        assert result.outdir == result.out_dir


def test_renamed_keyword_passes_the_new_name_silently():
    from granpde.core.deprecation import renamed_keyword

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert renamed_keyword("f", "old", None, "new", 3) == 3
    assert math.isnan(renamed_keyword("f", "old", None, "new", math.nan))
