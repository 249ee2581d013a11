"""Scene files: validation, the runner, caching, the shipped figure scenes."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import SYNC, one_line, write_scene
from helpers import ROOT

from granpde import Params, solve_steady
from granpde.cli import main
from granpde.core.params import PARAM_INFO
from granpde.studies.case import SEDIMENT_MARGIN
from granpde.studies.executor import MAX_BATCH, MAX_CASES, Executor
from granpde.studies.runner import case_key, run_scene
from granpde.studies.scene import (
    MAX_POINTS,
    SCENES_DIR,
    SceneError,
    load_scene,
    packaged_scenes,
    parse_scene,
    resolve_scene,
)

RUNS = SCENES_DIR


# -- validation --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "key", "problem"),
    [
        ("colour = 1", "colour", "unknown key"),
        ("[params]\nBq = 1", "params.Bq", "unknown parameter"),
        ("[params]\nBr = 'hard'", "params.Br", "must be a number"),
        ("[params]\nBr = 10", "params", "Br = -10"),
        ("[sweep]\nGravity = [1, 2]", "sweep.Gravity", "unknown parameter"),
        ("[sweep]\nN = [0.2, 1.5]", "sweep.N[1]", "N=1.5"),
        ("[sweep]\nB31 = [1, 2]\nB32 = [1]", "sweep.B32", "zipped"),
        ("[relax]\nn = 'many'", "relax.n", "must be int"),
        ("[relax]\nn = 2", "relax.n", "out of range"),
        ("[relax]\nspeed = 2", "relax.speed", "unknown key"),
        ("solvers = ['fast']", "solvers", "not one of"),
        ("[outputs]\nanimation = 'avi'", "outputs.animation", "out of range"),
        ("[outputs]\ntrajectories = true", "outputs", "need 'relax'"),
        ("[grid]\nG = [1, -2]", "grid.G[1]", "G=-2"),
        ("[grid]\nFoo = [1]", "grid.Foo", "unknown parameter"),
        ("[sweep]\nG = [1]\n[grid]\nG = [2]", "grid.G", "one place"),
    ],
)
def test_invalid_scene_names_file_key_and_problem(tmp_path, text, key, problem):
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    msg = str(info.value)
    assert str(path) in msg and key in msg and problem in msg


def test_invalid_scene_exits_nonzero_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[sweep]\nBr = [-1, 5]\n")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "sweep.Br[1]" in err
    assert not out.exists()


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "nope.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("[sweep\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(bad)


def test_zipped_sweep_and_normal_stress_alias():
    s = parse_scene({"sweep": {"2M1+M2": [0, 100], "alpha_deg": [20, 80]}})
    assert [p.c_normal for p in s.cases] == [0, 100]
    assert [p.M1 for p in s.cases] == [3, 3]
    assert s.label(1) == "2M1+M2 = 100, alpha_deg = 80"


# -- runner: outputs, skipping, caching ------------------------------------------------


def test_steady_only_scene_runs_no_relaxation(tmp_path):
    s = parse_scene({"sweep": {"Br": [-1, -10]}, "outputs": {"figure": False}})
    r = run_scene(s, tmp_path, echo=False)
    assert r.relaxed is None and not (tmp_path / "relaxed.nc").exists()
    assert all("relax_status" not in row for row in r.summary)
    assert r.steady.sizes["case"] == 2 and "Br" in r.steady.coords


def test_final_state_only_keeps_no_trajectory(tmp_path):
    s = parse_scene(
        {"solvers": ["relax"], "relax": {"n": 32}, "outputs": {"figure": False}}
    )
    r = run_scene(s, tmp_path, echo=False)
    cache = list((tmp_path / "cache").glob("*.nc"))
    assert len(cache) == 1
    with xr.open_dataset(cache[0]) as ds:
        assert ds.sizes["t"] == 1
    assert not (tmp_path / "trajectories").exists()
    assert r.summary[0]["relax_status"] == "converged"


def test_cache_reuses_identical_cases_and_force_recomputes(tmp_path):
    data = {
        "sweep": {"Br": [-1, -10]},
        "solvers": ["steady", "relax"],
        "relax": {"n": 32},
        "outputs": {"figure": False},
    }
    first = run_scene(parse_scene(data), tmp_path, echo=False)
    assert not any(row["steady_cached"] or row["relax_cached"] for row in first.summary)
    with pytest.raises(FileExistsError, match="earlier run"):  # before any work
        run_scene(parse_scene(data), tmp_path, echo=False)
    # overwrite: the outputs are replaced, the cached cases still read
    again = run_scene(parse_scene(data), tmp_path, echo=False, overwrite=True)
    assert all(row["steady_cached"] and row["relax_cached"] for row in again.summary)
    np.testing.assert_array_equal(again.steady.phi.values, first.steady.phi.values)
    # a changed setting is a different computation
    data["relax"]["n"] = 64
    changed = run_scene(parse_scene(data), tmp_path, echo=False, overwrite=True)
    assert all(
        row["steady_cached"] and not row["relax_cached"] for row in changed.summary
    )
    forced = run_scene(parse_scene(data), tmp_path, force=True, echo=False)
    assert not any(row["steady_cached"] for row in forced.summary)


def test_warm_start_between_close_sweep_members(tmp_path):
    data = {"sweep": {"Br": [-10, -11, -12, -100]}, "outputs": {"figure": False}}
    r = run_scene(parse_scene(data), tmp_path, echo=False)
    warm = [row.get("steady_warm_start") for row in r.summary]
    assert warm == [False, True, True, False]


def test_quickstart_scene_writes_everything(tmp_path):
    scene = load_scene(RUNS / "quickstart.toml")
    # the outputs are the point, not their length: 12 frames, not up to 200
    # (encoding the GIF took most of this test's time)
    scene = dataclasses.replace(scene, relax=scene.relax.replace(max_frames=12))
    r = run_scene(scene, tmp_path, echo=False)
    assert r.failed == 0
    names = {p.name for p in r.files}
    for expected in (
        "profiles.nc",
        "relaxed.nc",
        "quickstart.png",
        "summary.json",
        "quickstart-case-1.gif",
        "quickstart-case-1-spacetime.png",
        "quickstart-case-1-residual.png",
        "case-0.nc",
        "case-1.nc",
    ):
        assert expected in names
    summary = json.loads((tmp_path / "summary.json").read_text())
    for row in summary["cases"]:
        assert row["steady_status"] == row["relax_status"] == "converged"
        assert row["diff_max_rel_U"] < 1e-4 and row["diff_max_phi"] < 1e-4


# -- the shipped figure scenes ----------------------------------------------------
# The paper's trends themselves are asserted once, on the steady solver's
# profiles (tests/steady/test_solve.py); here the scene files and the pipeline that
# turns a scene into files and a summary are checked.

#: per figure: the inclination of its caption and the swept values it plots
FIGURE_SCENES = {
    2: (20.0, {"Br": [-0.1, -1.0, -10.0, -100.0]}),
    3: (20.0, {"phi_c": [0.6, 0.64, 0.68, 0.72]}),
    4: (20.0, {"2M1+M2": [0.0, 3.0, 10.0, 30.0]}),
    5: (80.0, {"2M1+M2": [0.0, 3.0, 30.0, 100.0]}),
    6: (80.0, {"B31": [0.5, 1.0, 1.5], "B32": [1.0, 1.0, 20.0]}),
    7: (80.0, {"k": [0.0, 1.0, 10.0, 100.0]}),
    8: (None, {"alpha_deg": [10.0, 20.0, 45.0, 80.0]}),
    9: (20.0, {"G": [0.5, 1.0, 2.5, 5.0]}),
    10: (20.0, {"N": [0.2, 0.3, 0.4, 0.5]}),
}


@pytest.mark.parametrize("n", list(FIGURE_SCENES))
def test_shipped_figure_scene_holds_the_figures_cases(n):
    """Every case of the packaged figN.toml is the captions' base case (B31 = 1,
    B32 = 5, k = 10, 2M1+M2 = 3, Br = -10, ...) with the figure's inclination
    and its swept values, and both solvers are run."""
    alpha, swept = FIGURE_SCENES[n]
    scene = load_scene(RUNS / f"fig{n}.toml")
    assert set(scene.solvers) == {"steady", "relax"}
    assert scene.sweep == swept
    size = len(next(iter(swept.values())))
    expected = []
    for i in range(size):
        changes = {} if alpha is None else {"alpha_deg": alpha}
        for name, values in swept.items():
            if name == "2M1+M2":
                changes["M2"] = values[i] - 2 * Params().M1
            else:
                changes[name] = values[i]
        expected.append(Params().replace(**changes))
    assert scene.cases == expected


@pytest.fixture(scope="module")
def fig6(tmp_path_factory):
    """The packaged fig6.toml run once: a zipped sweep, [params], both solvers."""
    out = tmp_path_factory.mktemp("fig6")
    scene = load_scene(RUNS / "fig6.toml")
    return scene, run_scene(scene, out, echo=False), out


def test_figure_scene_writes_its_outputs(fig6):
    scene, r, out = fig6
    assert r.failed == 0
    assert (out / "fig6.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "fig6.png").stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scene"] == "fig6" and len(summary["cases"]) == 3
    with (
        xr.open_dataset(out / "profiles.nc") as st,
        xr.open_dataset(out / "relaxed.nc") as rx,
    ):
        for ds in (st, rx):
            assert list(ds.case.values) == [0, 1, 2]
            assert list(ds.B31.values) == scene.sweep["B31"]
            assert list(ds.B32.values) == scene.sweep["B32"]
        assert st.sizes["y"] == scene.points
        assert rx.sizes["y"] == scene.relax.n


def test_figure_scene_profiles_are_the_solvers_results(fig6):
    """profiles.nc holds solve_steady's result of each case (the runner may
    warm-start from the previous case: a different mesh, the same solution to
    the tolerance), relaxed.nc the last frame of the cached relaxation."""
    scene, r, out = fig6
    y = np.linspace(-1, 1, scene.points)
    with (
        xr.open_dataset(out / "profiles.nc") as st,
        xr.open_dataset(out / "relaxed.nc") as rx,
    ):
        for i, p in enumerate(scene.cases):
            direct = solve_steady(p, tol=scene.steady.tol, y=y)
            case = st.isel(case=i)
            # both solutions are within 1e-8 of the exact one (test_steady)
            scale = float(direct.U.max())
            assert np.abs(case.U.values - direct.U.values).max() < 2e-8 * scale
            assert np.abs(case.phi.values - direct.phi.values).max() < 2e-8
            key = case_key("relax", p, scene.relax.as_dict())
            with xr.open_dataset(out / "cache" / f"{key}.nc") as cached:
                last = cached.isel(t=-1)
                np.testing.assert_array_equal(rx.U.values[i], last.U.values)
                np.testing.assert_array_equal(rx.phi.values[i], last.phi.values)
                assert Params.from_attrs(cached.attrs) == p


def test_figure_scene_summary_is_computed_from_the_profiles(fig6):
    """Each summary number, recomputed from the written profiles with its
    documented definition; the solvers agree on every case."""
    scene, r, out = fig6
    rows = json.loads((out / "summary.json").read_text())["cases"]
    with (
        xr.open_dataset(out / "profiles.nc") as st,
        xr.open_dataset(out / "relaxed.nc") as rx,
    ):
        for i, (row, p) in enumerate(zip(rows, scene.cases, strict=True)):
            assert row["steady_status"] == row["relax_status"] == "converged"
            assert (row["B31"], row["B32"]) == (p.B31, p.B32)
            phi, U = st.phi.values[i], st.U.values[i]
            # the plates are nodes of both the solver mesh and the sample
            assert row["phi_bottom"] == pytest.approx(phi[0], rel=1e-14)
            assert row["phi_top"] == pytest.approx(phi[-1], rel=1e-14)
            assert row["phi_max"] == phi.max()
            dy = np.gradient(st.y.values)
            packed = phi > p.phi_c - SEDIMENT_MARGIN
            assert row["sediment_thickness"] == pytest.approx(dy[packed].sum())
            rms = np.sqrt(np.sum(dy * (phi - p.N) ** 2) / dy.sum())
            assert row["phi_rms"] == pytest.approx(rms, rel=1e-12)
            # the peak of the interpolant lies above every sample, within
            # the sample's spacing (U'' dy^2 / 8 ~ 1e-5 of the peak)
            assert U.max() <= row["peak_U"] < U.max() * (1 + 1e-4)
            j = int(np.argmax(U))
            assert abs(row["y_peak_U"] - st.y.values[j]) <= dy[j]
            assert row["relax_peak_U"] == rx.U.values[i].max()
            # second-order relaxation at n = 256: observed 1.6e-5 at most
            assert row["diff_max_rel_U"] < 1e-4 and row["diff_max_phi"] < 1e-4


def test_cli_run_and_watch_write_outputs(tmp_path, capsys):
    scene = tmp_path / "small.toml"
    scene.write_text(
        'title = "small"\nsolvers = ["steady", "relax"]\n[sweep]\nBr = [-1, -10]\n'
        "[relax]\nn = 32\nframes_per_decade = 2\n"
        "[outputs]\ntrajectories = true\nspacetime = true\n"
    )
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    assert (out / "small.png").is_file() and (out / "summary.json").is_file()
    assert (out / "trajectories" / "case-0.nc").is_file()
    assert (out / "small-case-1-spacetime.png").is_file()
    assert "Br = -10" in capsys.readouterr().out
    assert main(["watch", str(scene), "--out", str(out), "--quiet"]) == 0
    frames = sorted((out / "watch").glob("frame_*.png"))
    # geometric in time, 2 per decade from t = 0.01 to t ~ 40 (8 frames to
    # t = 31.6 and the final one): the whole relaxation is seen. 2, not 3 per
    # decade (12 frames, at least 10 asserted): a frame is most of the cost
    assert len(frames) >= 8


def test_unphysical_cases_are_flagged_in_the_summary(tmp_path, capsys):
    s = parse_scene({"sweep": {"N": [0.4, 0.7]}, "outputs": {"figure": False}})
    r = run_scene(s, tmp_path)
    assert "warnings" not in r.summary[0]
    assert "phi_c" in r.summary[1]["warnings"][0]
    assert "N=0.7" in capsys.readouterr().err


def test_run_refuses_a_cartesian_grid(tmp_path, capsys):
    path = tmp_path / "grid.toml"
    path.write_text("[grid]\nG = [1, 2]\n")
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "granpde sweep" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# -- issue 24, item 3: a run never replaces another run's outputs in silence -----------
def test_run_into_a_folder_of_another_scene_needs_force(tmp_path, capsys):
    """``granpde run fig2 --out X; granpde run fig3 --out X`` with two small
    scenes: the second exits 2 before any work and leaves the first's files
    as they were; with --force only the second's files remain (the cache
    stays), written as a set (on d2b46ae the second exited 0, replaced
    profiles.nc and summary.json and deleted the first's figure)."""
    first = write_scene(
        tmp_path / "first.toml",
        'name = "first"\nsolvers = ["steady", "relax"]\n[sweep]\nBr = [-1, -10]\n'
        "[relax]\nn = 32\n[outputs]\ntrajectories = true\n",
    )
    second = write_scene(
        tmp_path / "second.toml", 'name = "second"\n[sweep]\nBr = [-2, -20]\n'
    )
    out = tmp_path / "X"

    def files() -> dict:
        return {
            str(p.relative_to(out)): p.read_bytes()
            for p in out.rglob("*")
            if p.is_file() and p.parent.name != "cache"
        }

    assert main(["run", str(first), "--out", str(out), "--quiet"]) == 0
    before = files()
    assert sorted(before) == [
        "first.png",
        "profiles.nc",
        "relaxed.nc",
        "summary.json",
        "trajectories/case-0.nc",
        "trajectories/case-1.nc",
    ]
    capsys.readouterr()
    assert main(["run", str(second), "--out", str(out), "--quiet"]) == 2
    one_line(capsys.readouterr().err, "earlier run", "--overwrite")
    assert files() == before
    assert main(["run", str(second), "--out", str(out), "--quiet", "--overwrite"]) == 0
    after = files()
    assert sorted(after) == ["profiles.nc", "second.png", "summary.json"]
    assert json.loads(after["summary.json"])["scene"] == "second"
    assert sorted(p.name for p in out.iterdir()) == [
        "cache",
        "profiles.nc",
        "second.png",
        "summary.json",
    ]


def test_run_into_a_busy_folder_is_refused_before_work(tmp_path, capsys, monkeypatch):
    """Another run holds the folder: exit 2 naming it, nothing computed (on
    d2b46ae ``run`` took no lock: two at once both said "wrote 4 files")."""
    from conftest import held_lock

    import granpde.studies.runner

    def never(*args, **kwargs):
        pytest.fail("a case ran although the folder was busy")

    monkeypatch.setattr(granpde.studies.runner, "run_case", never)
    scene = write_scene(tmp_path / "s.toml", 'name = "s"\n[sweep]\nBr = [-1, -10]\n')
    out = tmp_path / "X"
    out.mkdir()
    with held_lock(out, "run") as holder:
        assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 2
        one_line(capsys.readouterr().err, "busy", f"run process {holder}")
    assert sorted(p.name for p in out.iterdir()) == []


# --- moved from test_input_edges.py ---
def test_bad_solver_options_in_a_scene_name_file_and_key(tmp_path):
    path = write_scene(
        tmp_path / "opts.toml",
        'solvers = ["relax"]\n[relax]\nmethod = "ptc"\nsolver_options = "abc"\n',
    )
    with pytest.raises(SceneError, match=r"opts\.toml: relax\.solver_options"):
        load_scene(path)


def test_scene_with_unknown_solver_option_refused_at_load(tmp_path, capsys):
    path = write_scene(
        tmp_path / "ptc.toml",
        'solvers = ["relax"]\n[relax]\nmethod = "py-pde:euler"\n'
        "solver_options = {foo = 1}\n",
    )
    with pytest.raises(SceneError, match=r"ptc\.toml: relax\.solver_options.*foo"):
        load_scene(path)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    one_line(capsys.readouterr().err, "ptc.toml", "foo")
    assert not (tmp_path / "out").exists()


# -- 17 and 11. scene files: BOM, nesting, points -------------------------------------


def test_scene_with_utf8_bom_loads(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbfname = 'bom'\n[params]\nBr = -5\n")
    scene = load_scene(path)
    assert scene.name == "bom" and scene.base.Br == -5.0


def test_deeply_nested_toml_exits_2_naming_the_file(tmp_path, capsys):
    # used to exit 70 with a RecursionError from tomllib
    path = write_scene(tmp_path / "deep.toml", "x = " + "[" * 2000 + "]" * 2000)
    with pytest.raises(SceneError, match=r"deep\.toml: .*nested too deeply"):
        load_scene(path)
    assert main(["run", str(path), "--quiet"]) == 2
    one_line(capsys.readouterr().err, "deep.toml", "nested")


def test_scene_points_capped_before_any_allocation(tmp_path, capsys):
    # points = 1e8 used to reach 8 GB before anything said no
    path = write_scene(tmp_path / "pts.toml", "[steady]\npoints = 100000000\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    msg = str(info.value)
    assert "steady.points" in msg and "100000000" in msg and str(MAX_POINTS) in msg
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    one_line(capsys.readouterr().err, "pts.toml", "100000000")
    assert not (tmp_path / "out").exists()
    ok = write_scene(tmp_path / "ok.toml", f"[steady]\npoints = {MAX_POINTS}\n")
    assert load_scene(ok).points == MAX_POINTS


# --- moved from test_faults.py ---
# -- 7. no stale results beside new ones -----------------------------------------------
def _scene_text(values, **relax) -> str:
    table = "".join(f"{k} = {v}\n" for k, v in {"n": 32, **relax}.items())
    return (
        'name = "stale"\nsolvers = ["relax"]\n'
        f"[sweep]\nN = {values}\n[relax]\n{table}"
        "[outputs]\ntrajectories = true\nspacetime = true\nwatch_case = -1\n"
    )


def test_stale_results_removed(tmp_path):
    out = tmp_path / "out"
    scene = tmp_path / "stale.toml"
    write_scene(scene, _scene_text([0.3, 0.35, 0.4, 0.45]))
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    assert (out / "trajectories" / "case-3.nc").exists()
    assert (out / "stale-case-2-spacetime.png").exists()
    write_scene(scene, _scene_text([0.3, 0.35]))
    before = {p: p.read_bytes() for p in out.rglob("*.nc") if p.parent.name != "cache"}
    # an earlier run's outputs are not replaced without --overwrite (issue 24)
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 2
    assert {p: p.read_bytes() for p in before} == before
    for force in (["--overwrite"],):
        assert main(["run", str(scene), "--out", str(out), "--quiet", *force]) == 0
        names = {p.name for p in (out / "trajectories").iterdir()}
        assert names == {"case-0.nc", "case-1.nc"}
        assert not (out / "stale-case-2-spacetime.png").exists()
        assert (out / "stale-case-1-spacetime.png").exists()
        listed = set(json.loads((out / "summary.json").read_text())["files"])
        assert (
            "trajectories/case-1.nc" in listed
            and "trajectories/case-2.nc" not in listed
        )
    # every case fails: the previous relaxed.nc and figure go too
    assert (out / "relaxed.nc").exists() and (out / "stale.png").exists()
    write_scene(scene, _scene_text([0.3, 0.35], method='"ptc"', t_max=0.001))
    assert main(["run", str(scene), "--out", str(out), "--quiet", "--overwrite"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert {c["relax_status"] for c in summary["cases"]} == {"residual stall"}
    assert not (out / "relaxed.nc").exists() and not (out / "stale.png").exists()
    assert not any((out / "trajectories").glob("*.nc"))
    assert all((out / name).exists() for name in summary["files"])


# -- 9. summary.json is strict JSON ----------------------------------------------------
def _no_constants(name: str):
    msg = f"not JSON: {name}"
    raise ValueError(msg)


def test_summary_json_strict_no_nan(tmp_path):
    scene = write_scene(
        tmp_path / "flat.toml",
        'name = "flat"\nsolvers = ["steady", "relax"]\n[params]\nalpha_deg = 0\n'
        "[relax]\nn = 32\n",
    )
    main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"])
    text = (tmp_path / "out" / "summary.json").read_text()
    summary = json.loads(text, parse_constant=_no_constants)
    case = summary["cases"][0]
    assert case["steady_status"] == "converged"
    assert case["peak_U"] == 0.0


# -- 10. size limits -------------------------------------------------------------------
def _zipped_scene(tmp_path: Path, cases: int) -> Path:
    values = ", ".join(str(0.3 + i * 1e-7) for i in range(cases))
    return write_scene(
        tmp_path / "zip.toml", f'name = "zip"\n[sweep]\nN = [{values}]\n'
    )


@pytest.mark.slow
def test_size_limit_of_a_million_case_zipped_run(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(_zipped_scene(tmp_path, 10**6)), "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, "1000000 values", f"at most {MAX_CASES}")
    assert not out.exists()


def test_size_limits(tmp_path, capsys):
    values = ", ".join(str(0.3 + i * 1e-4) for i in range(1000))
    s_values = ", ".join(str(10.0 + i) for i in range(1000))
    big = write_scene(
        tmp_path / "big.toml",
        f'name = "big"\n[grid]\nN = [{values}]\nS = [{s_values}]\n',
    )
    out = tmp_path / "out"
    args = ["sweep", str(big), "--scheduler", "synchronous", "--out", str(out)]
    assert main([*args, "--quiet"]) == 2
    line = one_line(capsys.readouterr().err, "1000000 cases", "MiB", "max_cases")
    assert "--max_cases" in line
    assert not out.exists()
    assert (
        main(["run", str(_zipped_scene(tmp_path, MAX_CASES + 1)), "--out", str(out)])
        == 2
    )
    one_line(capsys.readouterr().err, f"{MAX_CASES + 1} values", f"at most {MAX_CASES}")
    assert not out.exists()
    with pytest.raises(ValueError, match="max_cases"):
        Executor("synchronous", max_cases=3).check_size(4, 1000)
    Executor("synchronous", max_cases=4).check_size(4, 1000)  # raised on purpose
    assert max(len(b) for b in SYNC.batches(list(range(10**4)), 1)) == MAX_BATCH == 64


# -- 12. smaller defects ---------------------------------------------------------------
def test_scene_name_with_nul_refused(tmp_path):
    with pytest.raises(SceneError, match="name"):
        load_scene(write_scene(tmp_path / "nul.toml", 'name = "a\\u0000b"\n'))


def test_binary_toml_error_names_file(tmp_path, capsys):
    path = tmp_path / "bin.toml"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(SceneError, match="bin.toml"):
        load_scene(path)
    assert main(["run", str(path)]) == 2
    one_line(capsys.readouterr().err, "bin.toml")


# --- moved from test_vocabulary.py ---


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


# --- moved from test_scene_tables.py ---


KNOWN = f"unknown parameter; known: {', '.join(PARAM_INFO)}"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"params": 3}, "params: must be a table of parameter = value"),
        ({"sweep": [1, 2]}, "sweep: must be a table of parameter = [values]"),
        (
            {"grid": "G"},
            "grid: must be a table of parameter = [values] (Cartesian product)",
        ),
        ({"params": {"Gx": 1.0}}, f"params.Gx: {KNOWN}"),
        ({"sweep": {"Gx": [1.0]}}, f"sweep.Gx: {KNOWN}"),
        ({"grid": {"Gx": [1.0]}}, f"grid.Gx: {KNOWN}"),
        (
            {"params": {"G": 1.0}, "sweep": {"G": [2.0]}},
            "sweep.G: is also set in [params]; set it in one place",
        ),
        (
            {"params": {"G": 1.0}, "grid": {"G": [2.0]}},
            "grid.G: is also set in [params] or [sweep]; set it in one place",
        ),
        (
            {"sweep": {"G": [1.0]}, "grid": {"G": [2.0]}},
            "grid.G: is also set in [params] or [sweep]; set it in one place",
        ),
        (
            {"params": {"M2": 1.0}, "sweep": {"2M1+M2": [0.0]}},
            "sweep.2M1+M2: sets M2 = (2M1+M2) - 2 M1; do not also set M2",
        ),
    ],
)
def test_parameter_tables_name_the_key_and_the_rule(data, message):
    with pytest.raises(SceneError) as info:
        parse_scene(data)
    assert str(info.value) == f"<scene>: {message}"


def test_first_bad_key_of_a_table_is_the_one_named():
    # a wrong type before an unknown name: the keys are checked in file order
    with pytest.raises(SceneError, match=r"params\.G: must be a number"):
        parse_scene({"params": {"G": "fast", "Gx": 1.0}})


def test_normal_stress_alias_is_a_sweep_key_only():
    assert [p.c_normal for p in parse_scene({"sweep": {"2M1+M2": [0.0]}}).cases] == [
        0.0
    ]
    with pytest.raises(SceneError, match=r"params\.2M1\+M2: unknown parameter"):
        parse_scene({"params": {"2M1+M2": 0.0}})
    with pytest.raises(SceneError, match=r"grid\.2M1\+M2: unknown parameter"):
        parse_scene({"grid": {"2M1+M2": [0.0]}})


# -- 13. the solvers' own times from Python -------------------------------------------
@pytest.mark.slow
def test_run_scene_times_are_the_solvers_own_on_a_cold_cache(tmp_path):
    """``granpde.run_scene`` from Python, fresh numba cache: the kernels are
    compiled before the first case's clock starts (one line on stderr says
    so), so its recorded steady time is the solve's, as on the command line."""
    scene = write_scene(
        tmp_path / "two.toml",
        'name = "two"\nsolvers = ["steady"]\n[sweep]\nN = [0.3, 0.4]\n',
    )
    code = (
        "import json, granpde; from granpde.studies.scene import load_scene; "
        f"r = granpde.run_scene(load_scene({str(scene)!r}), "
        f"{str(tmp_path / 'out')!r}, echo=False); "
        "print(json.dumps([row['steady_wall_time'] for row in r.summary]))"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env["PYTHONPATH"] = str(ROOT)
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    times = json.loads(proc.stdout.splitlines()[-1])
    notices = [x for x in proc.stderr.splitlines() if "compiling the solvers" in x]
    assert len(notices) == 1, proc.stderr
    # measured on 2 shared cores: first case 0.024 s, second 0.012 s (the
    # whole run 37 s, compilation before the clocks); without the warm-up the
    # first case took 26.96 s (compilation in its clock), the second 0.012 s
    assert times[0] < 2.0, times
