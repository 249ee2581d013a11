"""One vocabulary and one package face: the row spec, the outcomes, the case
catalogue, the error measure, the names of the public keywords, the packaged
scenes (issue 17, items 4 and 5)."""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from helpers import ROOT

import granpde
from granpde import Params, RelaxSettings, SteadySettings, run_case
from granpde.analysis.comparison import profile_error
from granpde.core import errors as granpde_errors
from granpde.core.errors import OUTCOMES, RELAX_FAILURES, RelaxationError
from granpde.io.rows import DIFFERENCES, NUMBERS, ROW, TEXTS, row_attrs
from granpde.steady.solve import STATUS_OUTCOMES, SteadyStateError
from granpde.studies.cases import (
    CASES,
    EXTREME_CASES,
    FIGURE_CASES,
    HARD_CASES,
    PTC_TARGETS,
    get_case,
)
from granpde.studies.executor import MAX_CASES, Executor
from granpde.studies.scene import (
    SCENES_DIR,
    SceneError,
    load_scene,
    packaged_scenes,
    parse_scene,
    resolve_scene,
)
from granpde.studies.sweeps import SweepError, sweep

SMALL = RelaxSettings(n=32, keep_trajectory=False)
SYNC = Executor("synchronous", progress=False)


@pytest.fixture(scope="module")
def both():
    """One case with both solvers (the row has every entry)."""
    return run_case(Params(), SteadySettings(), SMALL)


# -- the row spec ---------------------------------------------------------------


def test_numbers_and_texts_derive_from_the_row_spec(both):
    names = [c.name for c in ROW]
    assert len(set(names)) == len(names)
    assert NUMBERS + TEXTS == tuple(sorted(names, key=lambda n: n in TEXTS))
    assert set(TEXTS) == {
        "steady_status",
        "steady_reason",
        "relax_status",
        "relax_reason",
    }
    # the four numbers the summary had and sweep.nc did not
    assert {"relax_peak_U", "relax_y_peak_U", "sediment_thickness", "phi_rms"} <= set(
        NUMBERS
    )
    # a converged case with both solvers fills every entry but the failures'
    # reasons, and only entries of ROW
    assert set(both.row) == set(names) - {"steady_reason", "relax_reason"}
    for name, value in both.row.items():
        assert isinstance(value, next(c.kind for c in ROW if c.name == name)), name


def test_compare_keys_are_the_row_keys(both):
    c = granpde.compare(both.relaxed, both.steady)
    assert set(c.data_vars) == set(DIFFERENCES)
    for name in DIFFERENCES:
        assert both.row[name] == float(c[name])
        assert c[name].attrs["long_name"] == row_attrs(name)["long_name"]


def test_row_attrs_and_unknown_entries():
    assert row_attrs("steady_wall_time") == {
        "long_name": "wall time of the steady solver",
        "units": "s",
    }
    assert "units" not in row_attrs("relax_steps")  # a count
    assert row_attrs("phi_rms")["units"] == "1"
    with pytest.raises(KeyError, match="'bogus' unknown; known: steady_status"):
        row_attrs("bogus")


def test_every_number_of_the_row_reaches_sweep_nc(tmp_path):
    ds = sweep(
        grid={"N": [0.35, 0.4]},
        relax=SMALL,
        executor=SYNC,
        out_dir=tmp_path,
        points=21,
    )
    with xr.open_dataset(tmp_path / "sweep.nc") as back:
        back.load()
    # the reasons are texts of failures, and these cases converged
    for name in (*NUMBERS, "steady_status", "relax_status"):
        assert name in ds, name
        attrs = row_attrs(name)
        assert back[name].attrs["long_name"] == attrs["long_name"], name
        if "units" in attrs:
            assert back[name].attrs["units"] == attrs["units"], name
    np.testing.assert_array_equal(back.phi_rms.values, ds.phi_rms.values)
    assert np.all(back.sediment_thickness.values >= 0)


def test_stress_rows_use_the_row_keys():
    from granpde.studies.stress import COLUMNS, LEVELS, RELAX, STEADY, run_batch

    base = [100.0, 3.0, 20.0, 2.5, 0.4, -10.0, 10.0]
    (row,) = run_batch([dict(zip(LEVELS, base, strict=True))], STEADY, RELAX)
    assert set(row) - set(LEVELS) <= {c.name for c in (*ROW, *COLUMNS)}
    assert row["steady_status"] == row["relax_status"] == "converged"
    for old in ("steady", "relax", "steady_time", "relax_time"):
        assert old not in row


# -- outcomes -------------------------------------------------------------------


def test_relaxation_error_reasons_are_outcomes():
    assert set(RELAX_FAILURES) <= set(OUTCOMES)
    for reason in RELAX_FAILURES:
        err = RelaxationError(reason, 1.0, None, "residual")
        assert err.reason == reason and f"({reason})" in str(err)
    for bad in ("NaN", "no convergence"):  # the words of before
        with pytest.raises(ValueError, match=f"reason '{bad}'.*'blow-up'"):
            RelaxationError(bad, 1.0, None, "residual")


def test_steady_status_maps_to_outcomes():
    assert set(STATUS_OUTCOMES.values()) <= set(OUTCOMES)
    assert SteadyStateError(Params(), "x", status=1).outcome == "node limit"
    for status in (2, 3, 4):
        err = SteadyStateError(Params(), "x", status=status)
        assert err.outcome == "no steady solution"
    with pytest.raises(ValueError, match="status 7 unknown"):
        SteadyStateError(Params(), "x", status=7)


def test_outcome_words_are_written_in_the_status_long_names():
    for name in ("steady_status", "relax_status"):
        text = row_attrs(name)["long_name"]
        assert all(outcome in text for outcome in OUTCOMES)
    assert granpde_errors.__all__.count("OUTCOMES") == 1


def test_a_stall_and_a_blow_up_have_their_outcome_as_reason():
    with pytest.raises(RelaxationError) as info:
        granpde.relax(n=32, keep_trajectory=False, t_max=1e-3)
    assert info.value.reason == "residual stall"
    # the frames of the failed run carry the same word as their status
    partial = info.value.partial.attrs
    assert partial["status"] == "residual stall" and partial["converged"] == 0
    case = run_case(Params(), None, SMALL.replace(t_max=1e-3))
    assert case.row["relax_status"] == info.value.reason


# -- the case catalogue and the error measure -----------------------------------


def test_the_catalogue_is_one_place():
    assert set(CASES) == set(FIGURE_CASES) | set(HARD_CASES)
    assert not set(FIGURE_CASES) & set(HARD_CASES)
    assert set(PTC_TARGETS) <= set(CASES)
    assert not set(EXTREME_CASES) & set(CASES)
    assert get_case("fig5") == Params(M2=94.0, alpha_deg=80.0)
    with pytest.raises(KeyError, match="'fig55' unknown; known: fig2"):
        get_case("fig55")
    with pytest.raises(TypeError):
        CASES["new"] = Params()  # read-only


@pytest.mark.parametrize("name", list(FIGURE_CASES))
def test_every_figure_case_is_a_curve_of_its_packaged_scene(name):
    scene = load_scene(name.split("_")[0])
    assert FIGURE_CASES[name] in scene.cases


def test_profile_error_is_the_one_measure_of_compare(both):
    relaxed, steady = both.relaxed, both.steady
    c = granpde.compare(relaxed, steady)
    spline = granpde.steady.solve.SteadyInterpolant(steady)
    last = relaxed.isel(t=-1)
    eU, ephi = profile_error(
        last.U.values,
        last.phi.values,
        spline.U(last.y_face.values),
        spline.phi(last.y.values),
        U_scale=np.max(np.abs(steady.U.values)),
    )
    assert (eU, ephi) == (float(c.diff_max_rel_U), float(c.diff_max_phi))


def test_compare_at_zero_velocity_is_exact_not_nan():
    # alpha = 0: U = 0 in both solutions; the old measure gave NaN here
    case = run_case(CASES["alpha0"], SteadySettings(), SMALL)
    assert case.row["diff_max_rel_U"] == 0.0


# -- one name per concept -------------------------------------------------------


def test_initial_is_the_warm_start_of_run_case():
    first = run_case(Params(), SteadySettings(), SMALL)
    p = Params(G=2.6)
    warm = run_case(p, None, SMALL, initial={"relax": first.relaxed})
    direct = granpde.relax(p, SMALL, initial=first.relaxed)
    assert warm.relaxed.attrs["steps"] == direct.attrs["steps"]
    np.testing.assert_array_equal(warm.relaxed.phi.values, direct.phi.values)
    with pytest.warns(DeprecationWarning, match="relax_initial=.*initial="):
        old = run_case(p, None, SMALL, relax_initial=first.relaxed)
    np.testing.assert_array_equal(old.relaxed.phi.values, direct.phi.values)
    with pytest.raises(TypeError, match="keys \\['relaxed'\\]"):
        run_case(p, None, SMALL, initial={"relaxed": first.relaxed})
    with pytest.raises(TypeError, match="unexpected keyword argument 'z0'"):
        run_case(p, None, SMALL, z0=first.relaxed)


def test_progress_defaults_agree():
    from granpde.studies.runner import run_scene

    for func in (granpde.relax, run_case, run_scene):
        assert inspect.signature(func).parameters["progress"].default is None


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


class _LosingExecutor(Executor):
    """Runs every case but the last two, as if their results were lost: the
    sweep must refuse to assemble a result with holes."""

    def map(self, func, items, **kwargs):
        super().map(func, items[:-2], **kwargs)


def test_incomplete_sweep_raises_sweep_error():
    losing = _LosingExecutor("synchronous", progress=False)
    with pytest.raises(SweepError, match="sweep incomplete: 2 cases have no result"):
        sweep(grid={"G": [2.0, 3.0]}, executor=losing)


def test_one_max_cases():
    from granpde.studies import scene

    assert scene.MAX_CASES is MAX_CASES
    assert Executor("synchronous").max_cases == MAX_CASES


def test_fit_result_is_a_frozen_dataclass():
    from granpde.analysis.fit import FitResult

    assert dataclasses.is_dataclass(FitResult)
    names = {f.name for f in dataclasses.fields(FitResult)}
    assert {"params", "stderr", "chi2", "fitted", "full_covariance"} <= names
    assert not any(name.startswith("_") for name in names)
    assert "__init__" in FitResult.__dict__  # the dataclass's, not **kw
    assert "kw" not in inspect.signature(FitResult).parameters
    params = inspect.signature(FitResult).parameters
    assert list(params) == [f.name for f in dataclasses.fields(FitResult)]


def test_profile_plot_tracker_is_not_py_pdes_name():
    from granpde.plotting import tracker as plotting

    assert "LivePlotTracker" not in plotting.__all__
    with pytest.warns(DeprecationWarning, match="use ProfilePlotTracker"):
        old = plotting.LivePlotTracker
    assert old is plotting.ProfilePlotTracker
    with pytest.warns(DeprecationWarning, match="outdir=...\\) is deprecated"):
        tracker = plotting.ProfilePlotTracker(outdir="x", show=False)
    assert tracker.out_dir == Path("x")


# -- the packaged scenes --------------------------------------------------------


def test_packaged_scenes_resolve_by_bare_name(tmp_path, monkeypatch):
    shipped = packaged_scenes()
    assert {f"fig{n}" for n in range(2, 11)} | {"quickstart"} <= set(shipped)
    assert all(p.parent == SCENES_DIR for p in shipped.values())
    monkeypatch.chdir(tmp_path)
    assert resolve_scene("fig5") == SCENES_DIR / "fig5.toml"
    scene = load_scene("fig5")
    assert scene.packaged and scene.name == "fig5"
    # a file of that name in the working folder wins over the packaged scene
    (tmp_path / "fig5").write_text('name = "mine"\n')
    assert load_scene("fig5").name == "mine" and not load_scene("fig5").packaged
    with pytest.raises(SceneError, match="fig55: scene file not found.*fig10"):
        load_scene("fig55")
    with pytest.raises(SceneError, match="not found"):
        load_scene("fig5.toml")  # a path, not a bare name: no fallback
    # the outputs of a packaged scene go under the working folder
    from granpde.studies.runner import default_out_dir

    assert default_out_dir(load_scene("fig2")) == Path("runs/out/fig2")


def test_no_scene_is_left_in_runs():
    assert not list((ROOT / "runs").glob("*.toml"))
    for path in (ROOT / "runs").glob("*.md"):
        assert "granpde/scenes" in path.read_text()


def test_granpde_run_fig5_outside_the_repository(tmp_path, monkeypatch, capsys):
    """``granpde run fig5 --out TMP`` from a folder outside the clone."""
    from granpde.cli import main

    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    out = tmp_path / "fig5-out"
    assert main(["run", "fig5", "--out", str(out), "--quiet"]) == 0
    assert f"files to {out}" in capsys.readouterr().out
    assert (out / "summary.json").is_file() and (out / "fig5.png").is_file()
    with xr.open_dataset(out / "profiles.nc") as ds:
        assert ds.sizes["case"] == 4
    assert list(cwd.iterdir()) == []  # --out was used, nothing else written


@pytest.mark.slow
def test_granpde_run_fig5_in_a_fresh_process_outside_the_repository(tmp_path):
    """The same as a command in a new process (the package found through the
    environment, as after pip install)."""
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    out = tmp_path / "fig5-out"
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, "-m", "granpde", "run", "fig5", "--out", str(out), "--quiet"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert (out / "summary.json").is_file() and (out / "fig5.png").is_file()
    with xr.open_dataset(out / "profiles.nc") as ds:
        assert ds.sizes["case"] == 4
    assert not (cwd / "runs").exists()  # --out was used, nothing else written


@pytest.mark.slow
def test_an_installed_wheel_runs_a_packaged_scene(tmp_path):
    """The wheel holds granpde/scenes/*.toml (pyproject package-data), and the
    package installed from it (not the clone) runs ``granpde run fig5``."""
    import zipfile

    pip = [sys.executable, "-m", "pip"]
    proc = subprocess.run(
        [*pip, "wheel", "--no-deps", "-w", str(tmp_path / "wheel"), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    offline = ("No matching distribution", "Could not fetch", "connection")
    if proc.returncode != 0 and any(text in proc.stderr for text in offline):
        pytest.skip("no package index to build the wheel (setuptools>=77)")
    assert proc.returncode == 0, proc.stderr
    (wheel,) = (tmp_path / "wheel").glob("granpde-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for scene in packaged_scenes():
        assert f"granpde/scenes/{scene}.toml" in names
    site = tmp_path / "site"
    subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    code = (
        "import granpde.studies.scene as s, granpde.cli as c, sys; "
        "print(s.SCENES_DIR); sys.exit(c.main(sys.argv[1:]))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, "run", "fig5", "--out", "o", "--quiet"],
        cwd=cwd,
        env=dict(os.environ, PYTHONPATH=str(site), MPLBACKEND="Agg"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0] == str(site / "granpde" / "scenes")
    assert (cwd / "o" / "summary.json").is_file()


def test_renamed_keyword_passes_the_new_name_silently():
    from granpde.core.deprecation import renamed_keyword

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert renamed_keyword("f", "old", None, "new", 3) == 3
    assert math.isnan(renamed_keyword("f", "old", None, "new", math.nan))
