"""Scene files: validation, the runner, caching, and the paper's trends.

The trend tests run the shipped scene files ``runs/fig2.toml`` ... ``fig10.toml``
(both solvers) and check every trend sentence of the paper's section 5 on the
numbers of the summaries they write.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from granpde.cli import main
from granpde.runner import run_scene
from granpde.scene import SceneError, load_scene, parse_scene

RUNS = Path(__file__).resolve().parent.parent / "runs"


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
    import xarray as xr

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
    again = run_scene(parse_scene(data), tmp_path, echo=False)
    assert all(row["steady_cached"] and row["relax_cached"] for row in again.summary)
    np.testing.assert_array_equal(again.steady.phi.values, first.steady.phi.values)
    # a changed setting is a different computation
    data["relax"]["n"] = 64
    changed = run_scene(parse_scene(data), tmp_path, echo=False)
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
    r = run_scene(load_scene(RUNS / "quickstart.toml"), tmp_path, echo=False)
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


# -- the paper's trends, from the shipped scenes ------------------------------------


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    results = {}
    for n in range(2, 11):
        scene = load_scene(RUNS / f"fig{n}.toml")
        r = run_scene(scene, out / scene.name, echo=False)
        assert r.failed == 0
        summary = json.loads((out / scene.name / "summary.json").read_text())["cases"]
        assert (out / scene.name / f"{scene.name}.png").stat().st_size > 10_000
        results[n] = {
            key: np.array([row[key] for row in summary])
            for key in summary[0]
            if isinstance(summary[0][key], (int, float))
        }
    yield results
    shutil.rmtree(out, ignore_errors=True)


def decreasing(a):
    return bool(np.all(np.diff(a) < 0))


def increasing(a):
    return bool(np.all(np.diff(a) > 0))


def test_both_solvers_agree_on_every_figure_case(paper):
    for n, s in paper.items():
        assert np.all(s["diff_max_rel_U"] < 1e-4), n
        assert np.all(s["diff_max_phi"] < 1e-4), n


def test_fig2_compaction(paper):
    s = paper[2]  # Br = -0.1, -1, -10, -100
    assert decreasing(s["phi_bottom"])  # larger |Br|: lower phi at the bottom
    assert increasing(s["peak_U"])  # larger |Br|: larger peak velocity
    assert np.all(s["y_peak_U"] > 0)  # peak nearer the top plate
    assert np.all(s["phi_bottom"] > s["phi_top"])  # particles settle at the bottom
    assert abs(s["phi_max"][2] - 0.68) < 0.01  # Br = -10: bottom phi ~ phi_c


def test_fig3_critical_fraction(paper):
    s = paper[3]  # phi_c = 0.6, 0.64, 0.68, 0.72
    assert decreasing(s["peak_U"])  # larger phi_c: lower velocity
    assert decreasing(s["sediment_thickness"])  # thinner sedimentation layer
    assert increasing(s["phi_bottom"])  # phi near the bottom follows phi_c


def test_fig4_normal_stress_at_20_degrees(paper):
    s = paper[4]  # 2M1+M2 = 0, 3, 10, 30
    assert decreasing(s["peak_U"])
    assert increasing(s["phi_top"])  # more particles near the top plate
    assert np.ptp(s["phi_bottom"]) < 0.02  # bottom plate hardly changes


def test_fig5_normal_stress_at_80_degrees(paper):
    s = paper[5]  # 2M1+M2 = 0, 3, 30, 100
    assert decreasing(s["peak_U"])
    assert increasing(s["phi_top"]) and increasing(s["phi_bottom"])  # towards plates
    assert abs(s["phi_bottom"][-1] - 0.68) < 0.01  # approaching phi_c
    # more symmetric than at 20 degrees: the peak is nearer the centre line
    assert np.all(np.abs(s["y_peak_U"]) < np.abs(paper[4]["y_peak_U"][1]))


def test_fig6_viscosity(paper):
    s = paper[6]  # (B31, B32) = (0.5, 1), (1, 1), (1.5, 20)
    assert decreasing(s["peak_U"])  # larger viscosity: smaller velocity
    assert decreasing(s["phi_bottom"])  # larger viscosity: lower phi at the bottom
    assert s["phi_max"][-1] < 0.68 - 0.05  # (1.5, 20) stays below phi_c
    assert np.all(s["phi_max"][:-1] > 0.68 - 0.02)  # the others reach it
    assert decreasing(s["phi_top"])  # small viscosity: more particles at the top


def test_fig7_shear_thinning(paper):
    s = paper[7]  # k = 0, 1, 10, 100
    assert increasing(s["peak_U"])  # smaller k: lower velocity
    assert increasing(s["phi_rms"])  # larger k: less uniform phi


def test_fig8_inclination(paper):
    s = paper[8]  # alpha = 10, 20, 45, 80
    assert increasing(s["peak_U"])  # larger alpha: larger velocity
    assert decreasing(s["y_peak_U"])  # peak moves towards the lower plate
    assert decreasing(s["sediment_thickness"])  # smaller alpha: more sediment
    assert abs(s["phi_max"][0] - 0.68) < 0.01  # the sediment is near phi_c


def test_fig9_gravity(paper):
    s = paper[9]  # G = 0.5, 1, 2.5, 5
    assert increasing(s["peak_U"])
    assert increasing(s["y_peak_U"])  # peak shifts towards the upper plate
    assert increasing(s["sediment_thickness"])


def test_fig10_mean_fraction(paper):
    s = paper[10]  # N = 0.2, 0.3, 0.4, 0.5
    assert increasing(s["sediment_thickness"])  # more particles at the bottom
    assert increasing(s["phi_bottom"])
    assert increasing(s["peak_U"])  # larger velocity


def test_cli_run_and_watch_write_outputs(tmp_path, capsys):
    scene = tmp_path / "small.toml"
    scene.write_text(
        'title = "small"\nsolvers = ["steady", "relax"]\n[sweep]\nBr = [-1, -10]\n'
        "[relax]\nn = 32\n[outputs]\ntrajectories = true\nspacetime = true\n"
    )
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    assert (out / "small.png").is_file() and (out / "summary.json").is_file()
    assert (out / "trajectories" / "case-0.nc").is_file()
    assert (out / "small-case-1-spacetime.png").is_file()
    assert "Br = -10" in capsys.readouterr().out
    assert main(["watch", str(scene), "--out", str(out), "--quiet"]) == 0
    frames = sorted((out / "watch").glob("frame_*.png"))
    assert len(frames) >= 10  # geometric in time: the whole relaxation is seen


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
