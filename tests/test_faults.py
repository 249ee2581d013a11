"""Faults, bad input and the files other tools read (issue 12).

One test per defect, named after it. Each reproduces the defect as reported
and asserts the rule of the command line: exit 0 success, 1 numerical failure,
2 the command or inputs must change, 3 environment, 70 internal error, 130
interrupted; every non-zero exit prints one line on stderr naming the thing,
and no traceback. Processes run as ``python -m granpde`` with this interpreter
where exit statuses, stderr or signals matter; elsewhere ``main()`` in-process.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import (
    GUARD,
    SYNC,
    cli_env,
    dead_pid,
    held_lock,
    interrupt,
    one_line,
    run_cli,
    start_cli,
    wait_for,
    write_scene,
)
from helpers.scenes import GRID_SCENE, SWEEP_SCENE
from pde.trackers.base import TrackerBase

import granpde
from granpde import Params, RelaxSettings
from granpde.cli import main
from granpde.core.params import PhysicalRangeWarning
from granpde.studies.executor import MAX_BATCH, Executor
from granpde.studies.scene import MAX_CASES, SceneError, load_scene
from granpde.studies.sweeps import SweepError, expand_grid, sweep


# -- 1. Ctrl-C is an interruption, not a numerical failure -----------------------------
def test_ctrl_c_relax_cli_exits_130_file_marked_interrupted(tmp_path):
    out = tmp_path / "int.nc"
    # a process: a real SIGINT while the compiled relaxation runs
    proc = start_cli(
        "relax", "--n", "16384", "--G", "10", "--rtol", "1e-6",
        "--flush_interval", "0", "--quiet", "--out", str(out),
    )  # fmt: skip
    wait_for(proc, out.exists, "the first flush")
    code, _, err = interrupt(proc)
    assert code == 130
    one_line(err, "interrupted")
    assert "t_max" not in err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "interrupted"
        assert int(ds.attrs["converged"]) == 0
        assert "t_max" not in str(ds.attrs.get("failure", ""))
        assert ds.sizes["t"] >= 1


class _CtrlCAfter(TrackerBase):
    """Raises KeyboardInterrupt (as Ctrl-C does) at its ``frames``-th call."""

    def __init__(self, frames: int):
        super().__init__(interrupts=0.001)
        self.frames, self.calls = frames, 0

    def handle(self, state, t: float) -> None:
        self.calls += 1
        if self.calls >= self.frames:
            raise KeyboardInterrupt


def test_ctrl_c_in_python_raises_relaxation_interrupted_with_partial(tmp_path):
    out = tmp_path / "int.nc"
    with pytest.raises(granpde.RelaxationInterrupted) as info:
        granpde.relax(
            n=64, out=out, progress=False, flush_interval=0, trackers=[_CtrlCAfter(3)]
        )
    err = info.value
    assert isinstance(err, KeyboardInterrupt)
    assert 0 < err.t < RelaxSettings().t_max
    assert err.partial.attrs["status"] == "interrupted"
    assert err.partial.attrs["converged"] == 0
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "interrupted"
        assert ds.sizes["t"] == err.partial.sizes["t"]


class _SigintAfter(_CtrlCAfter):
    """Sends this process a real SIGINT at its ``frames``-th call."""

    def handle(self, state, t: float) -> None:
        self.calls += 1
        if self.calls == self.frames:
            os.kill(os.getpid(), signal.SIGINT)


def test_ctrl_c_signal_stops_relax_at_next_chunk(tmp_path):
    """A real SIGINT (deferred to the stepper's next chunk boundary, where no
    compiler callback can swallow it) stops the run like a KeyboardInterrupt."""
    tracker, before = _SigintAfter(3), signal.getsignal(signal.SIGINT)
    with pytest.raises(granpde.RelaxationInterrupted) as info:
        granpde.relax(n=64, progress=False, trackers=[tracker])
    assert info.value.partial.attrs["status"] == "interrupted"
    assert tracker.calls <= 4  # stopped at once, not at the steady state
    assert signal.getsignal(signal.SIGINT) is before  # the handler is restored


SLOW_SCENE = """
name = "slow"
solvers = ["relax"]
[sweep]
G = [2.0, 2.5, 3.0]
[relax]
n = 8192
"""


#: ``granpde ARGS`` whose relaxations announce that they are stepping: a
#: tracker (the test's hook) creates the file named by the first argument at
#: its first call, so a signal sent after that comes while a relaxation runs
ANNOUNCING_CLI = """
import sys
from pathlib import Path
from pde.trackers.base import TrackerBase
import granpde.cli, granpde.studies.runner

sentinel = Path(sys.argv.pop(1))
module = sys.modules["granpde.relaxation.relax"]
real = module.relax

class Announce(TrackerBase):
    def handle(self, state, t):
        sentinel.touch()

def relax(*args, trackers=None, **kwargs):
    return real(*args, trackers=[*(trackers or []), Announce(0.01)], **kwargs)

# every module that bound the function (relax's own, case's, ...) gets the hook
for loaded in list(sys.modules.values()):
    if getattr(loaded, "__name__", "").startswith("granpde."):
        for key, value in list(vars(loaded).items()):
            if value is real:
                setattr(loaded, key, relax)
sys.exit(granpde.cli.main(sys.argv[1:]))
"""


def test_ctrl_c_run_exits_130_without_further_cases(tmp_path):
    scene = write_scene(tmp_path / "slow.toml", SLOW_SCENE)
    out, sentinel = tmp_path / "out", tmp_path / "stepping"
    # a process: a real SIGINT between the cases of a scene
    proc = subprocess.Popen(
        [sys.executable, "-c", ANNOUNCING_CLI, str(sentinel)]
        + ["run", str(scene), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(),
    )
    wait_for(proc, sentinel.exists, "the first case's relaxation")
    code, stdout, err = interrupt(proc)
    assert code == 130
    one_line(err, "interrupted")
    cached = list((out / "cache").glob("*.nc")) if (out / "cache").exists() else []
    assert len(cached) < 3  # it stopped: no further cases
    assert (
        not (out / "summary.json").exists()
        or "failed" not in (out / "summary.json").read_text()
    )


@pytest.mark.slow
def test_ctrl_c_sweep_synchronous_resume_recomputes_interrupted(tmp_path):
    scene = write_scene(tmp_path / "s.toml", SWEEP_SCENE)
    out = tmp_path / "out"
    args = ["sweep", str(scene), "--scheduler", "synchronous", "--out", str(out)]
    # a process: a real SIGINT during a sweep
    proc = start_cli(*args, "--quiet")
    wait_for(proc, lambda: any((out / "batches").glob("batch-*.nc")), "the first batch")
    code, _, err = interrupt(proc)
    assert code == 130
    one_line(err, "interrupted")
    stored = 0
    for path in (out / "batches").glob("batch-*.nc"):
        with xr.open_dataset(path) as ds:
            assert set(ds["relax_status"].values) == {"converged"}
            stored += ds.sizes["case"]
    assert 0 < stored < 8
    code, _, err = run_cli(*args, "--resume", "--quiet")
    assert code == 0, err
    with xr.open_dataset(out / "sweep.nc") as ds:
        assert ds.attrs["cases_computed"] == 8 - stored
        assert set(np.ravel(ds["relax_status"].values)) == {"converged"}


# -- 2. a sweep folder is locked -------------------------------------------------------


def test_sweep_folder_lock_busy_and_stale(tmp_path, capsys):
    scene = write_scene(tmp_path / "g.toml", GRID_SCENE)
    out = tmp_path / "out"
    out.mkdir()
    args = ["sweep", str(scene), "--scheduler", "synchronous", "--out", str(out)]
    with held_lock(out, "sweep") as holder:
        assert main([*args, "--quiet"]) == 2
        one_line(capsys.readouterr().err, "busy", f"sweep process {holder}")
        assert not (out / "sweep.nc").exists()
    # a killed holder's lock file (its pid, now dead) locks nothing
    (out / ".lock").write_text(f"{holder}\nsweep\n")
    assert main([*args, "--quiet"]) == 0
    assert (out / "sweep.nc").exists()
    assert not (out / ".lock").exists()


# -- 3. resume checks the cases, not just their indices --------------------------------
def test_resume_without_stamp_refuses_changed_grid(tmp_path, capsys):
    out = tmp_path / "out"
    sweep(grid={"N": [0.35, 0.4]}, executor=SYNC, out_dir=out, points=21)
    (out / "sweep-settings.json").unlink()
    with pytest.raises(SweepError, match="case"):
        sweep(
            grid={"N": [0.4, 0.45]}, executor=SYNC, out_dir=out, points=21, resume=True
        )
    scene = write_scene(
        tmp_path / "g.toml", GRID_SCENE.replace("0.35, 0.4", "0.4, 0.45")
    )
    args = ["sweep", str(scene), "--scheduler", "synchronous", "--out", str(out)]
    assert main([*args, "--resume", "--quiet"]) == 2
    one_line(capsys.readouterr().err, "resume")


# -- 4. sweep reads the whole [relax] table --------------------------------------------
PTC_SCENE = """
name = "ptc"
solvers = ["relax"]
[relax]
method = "ptc"
t_max = 0.001
n = 64
"""


def test_sweep_honours_scene_relax_table(tmp_path):
    run_text = PTC_SCENE + "[sweep]\nN = [0.35, 0.4]\n"
    run_scene = write_scene(tmp_path / "ptc.toml", run_text)
    assert main(["run", str(run_scene), "--out", str(tmp_path / "run"), "--quiet"]) == 1
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert {c["relax_status"] for c in summary["cases"]} == {"residual stall"}
    grid_scene = write_scene(
        tmp_path / "ptcg.toml", PTC_SCENE + "[grid]\nN = [0.35, 0.4]\n"
    )
    out = tmp_path / "sw"
    args = ["sweep", str(grid_scene), "--scheduler", "synchronous", "--out", str(out)]
    assert main([*args, "--quiet"]) == 0
    with xr.open_dataset(out / "sweep.nc") as ds:
        assert set(ds["relax_status"].values) == {"residual stall"}
        assert json.loads(ds.attrs["relax_settings"])["method"] == "ptc"


# -- 5. --compare does not sink a good run ---------------------------------------------
def test_relax_compare_does_not_sink_good_run(tmp_path, capsys):
    out = tmp_path / "cmp.nc"
    args = ["relax", "--compare", "--Br=-1e4", "--S", "5000", "--quiet"]
    code = main([*args, "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "peak U" in captured.out and "vs steady" in captured.out
    assert main(["compare", str(out)]) == 0
    assert "diff_max_rel_U" in capsys.readouterr().out


# -- 6. frame and flush options checked before any work --------------------------------
@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("frames_per_decade", "1e17"),
        ("frames_per_decade", "0.001"),
        ("flush_interval", "nan"),
        ("flush_interval", "-1"),
    ],
)
def test_bad_frame_and_flush_options_exit_2(tmp_path, capsys, option, value):
    out = tmp_path / "never.nc"
    assert main(["relax", f"--{option}", value, "--out", str(out)]) == 2
    line = one_line(capsys.readouterr().err, option)
    assert "must be" in line
    assert not out.exists()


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


# -- 8. OS and input errors: exit 2 (or 3) with one line, no traceback -----------------
def _foreign_nc(tmp_path: Path) -> Path:
    path = tmp_path / "foreign.nc"
    xr.Dataset({"x": ("i", np.random.default_rng(0).random(5))}).to_netcdf(path)
    return path


def _no_phi_nc(tmp_path: Path) -> Path:
    ds = granpde.relax(n=16, keep_trajectory=False, progress=False)
    path = tmp_path / "nophi.nc"
    ds.drop_vars("phi").to_netcdf(path)
    return path


def _long_name_scene(tmp_path: Path) -> Path:
    return write_scene(tmp_path / "long.toml", f'name = "{"a" * 300}"\n')


def _huge_params_scene(tmp_path: Path) -> Path:
    return write_scene(tmp_path / "huge.toml", f"[params]\nS = {2**2000}\n")


def _huge_sweep_scene(tmp_path: Path) -> Path:
    return write_scene(tmp_path / "huges.toml", f"[sweep]\nS = [1, {2**2000}]\n")


def _grid_scene(tmp_path: Path) -> Path:
    return write_scene(tmp_path / "g.toml", GRID_SCENE)


def _a_file(tmp_path: Path) -> Path:
    path = tmp_path / "file"
    path.write_text("not a folder")
    return path


#: not writable, even for root: /proc refuses new files with ENOENT, /sys
#: with a PermissionError (EACCES for files, EPERM for folders)
UNWRITABLE = ("/proc", "/sys")
#: arguments (placeholders in capitals: files made in tmp_path, see MAKERS)
#: and a word the one line on stderr must contain
OS_AND_INPUT_ERRORS: dict[str, tuple[list[str], str]] = {}
for _root in UNWRITABLE:
    OS_AND_INPUT_ERRORS.update(
        {
            f"steady{_root}": (["steady", "--out", f"{_root}/x.nc"], f"{_root}/x.nc"),
            f"relax{_root}": (["relax", "--out", f"{_root}/x.nc"], f"{_root}/x.nc"),
        }
    )
OS_AND_INPUT_ERRORS.update(
    {
        # a folder: mkdir in /sys is a PermissionError, even for root
        "sweep/sys": (
            ["sweep", "GRID", "--scheduler", "synchronous", "--out", "/sys/x"],
            "/sys/x",
        ),
        "stress/sys": (["stress", "--quick", "--out", "/sys/x"], "/sys/x"),
        "bench/sys": (["bench", "--quick", "--out", "/sys/x"], "/sys/x"),
        "sweep-out-file": (
            ["sweep", "GRID", "--scheduler", "synchronous", "--out", "FILE"],
            "file",
        ),
        "long-scene-name": (["run", "LONG"], "name"),
        "compare-foreign": (["compare", "FOREIGN"], "foreign.nc"),
        "compare-no-phi": (["compare", "NOPHI"], "phi"),
        "huge-int-params": (["run", "HUGE_PARAMS"], "params"),
        "huge-int-sweep": (["run", "HUGE_SWEEP"], "sweep.S"),
        "n-1e8": (["relax", "--n", "100000000"], "n="),
    }
)
MAKERS = {
    "GRID": _grid_scene,
    "FILE": _a_file,
    "LONG": _long_name_scene,
    "FOREIGN": _foreign_nc,
    "NOPHI": _no_phi_nc,
    "HUGE_PARAMS": _huge_params_scene,
    "HUGE_SWEEP": _huge_sweep_scene,
}


@pytest.mark.parametrize("case", list(OS_AND_INPUT_ERRORS))
def test_os_and_input_errors_exit_2_one_line(tmp_path, capsys, monkeypatch, case):
    template, word = OS_AND_INPUT_ERRORS[case]
    args = [str(MAKERS[a](tmp_path)) if a in MAKERS else a for a in template]
    capsys.readouterr()
    monkeypatch.chdir(tmp_path)  # default output folders stay in tmp_path
    assert main(args) == 2
    one_line(capsys.readouterr().err, word)


@pytest.mark.slow
def test_unreachable_scheduler_exits_3_leaves_no_folder(tmp_path):
    scene = _grid_scene(tmp_path)
    out = tmp_path / "out"
    # a process: the exit status of a command that cannot reach its scheduler
    code, _, err = run_cli(
        "sweep", str(scene), "--scheduler", "tcp://127.0.0.1:1", "--out", str(out)
    )
    assert code == 3
    one_line(err, "tcp://127.0.0.1:1")
    assert not out.exists()


def test_broken_pipe_has_no_traceback():
    """``granpde steady | head -1``: the reader is gone when the summary comes."""
    # a process: a real closed pipe on its standard output
    proc = start_cli("steady")
    proc.stdout.close()  # before anything is written: every write hits EPIPE
    try:
        err = proc.stderr.read()
        proc.wait(GUARD)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert proc.returncode == 141  # 128 + SIGPIPE, as a shell pipeline reports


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


# -- 11. an infinite 2 M1 + M2 names M1 ------------------------------------------------
def test_infinite_c_normal_names_m1(capsys):
    with pytest.raises(ValueError, match=r"M1=1e\+308.*2 M1 \+ M2 = inf"):
        Params(M1=1e308)
    assert main(["steady", "--M1", "1e308"]) == 2
    line = one_line(capsys.readouterr().err, "M1")
    assert "M2=-inf" not in line and "M2 = -inf" not in line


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


def test_killed_flush_temporaries_cleaned_on_next_write(tmp_path):
    from granpde.io.netcdf import write_netcdf

    path = tmp_path / "x.nc"
    dead = tmp_path / f".x.nc.{dead_pid()}.abc123.tmp"
    live = tmp_path / f".x.nc.{os.getppid()}.def456.tmp"  # a live writer's file
    dead.write_bytes(b"half")
    live.write_bytes(b"busy")
    write_netcdf(xr.Dataset({"a": ("i", [1.0, 2.0])}), path)
    assert not dead.exists()
    assert live.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, live.name])


@pytest.mark.parametrize("method", ["collocation", "bvp"])
@pytest.mark.parametrize(
    ("y", "match"), [([0.0, math.nan], "finite"), ([2.0], r"\[-1, 1\]"), ([], "empty")]
)
def test_solve_steady_bad_y_refused_before_solving(method, y, match):
    # a solve would first refuse the initial guess, which is no steady result
    with pytest.raises(ValueError, match=match):
        granpde.solve_steady(method=method, y=y, initial=xr.Dataset())


def test_relax_empty_initial_clear_error():
    with pytest.raises(ValueError, match="initial"):
        granpde.relax(n=16, initial=(np.array([]), np.array([])), progress=False)


@pytest.mark.parametrize("change", [{"G": 20.0}, {"Br": -0.1}])
def test_phi_above_one_flagged_everywhere(tmp_path, capsys, change):
    p = Params(**change)
    with pytest.warns(PhysicalRangeWarning):
        st = granpde.solve_steady(p)
    assert st.attrs["status"] == "phi leaves [0, 1]"
    assert float(st["phi"].max()) > 1
    with pytest.warns(PhysicalRangeWarning):
        rx = granpde.relax(p, n=64, keep_trajectory=False, progress=False)
    assert rx.attrs["status"] == "phi leaves [0, 1]"
    # run_case's row: through the scene's summary below (run_case itself:
    # test_case.py::test_phi_outside_unit_interval_is_flagged_for_both_solvers)
    name, value = next(iter(change.items()))
    scene = write_scene(
        tmp_path / "hi.toml",
        f'name = "hi"\nsolvers = ["steady", "relax"]\n[params]\n{name} = {value}\n'
        "[relax]\nn = 64\n",
    )
    main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"])
    # the CLI prints each warning as one line, like its errors
    assert "warning: solve_steady: converged, but phi leaves [0, 1]" in (
        capsys.readouterr().err
    )
    row = json.loads((tmp_path / "out" / "summary.json").read_text())["cases"][0]
    assert row["steady_status"] == row["relax_status"] == "phi leaves [0, 1]"


def test_duplicate_grid_values_refused(tmp_path):
    with pytest.raises(SweepError, match="twice"):
        expand_grid({"N": [0.3, 0.3]}, Params())
    with pytest.raises(SceneError, match=r"grid\.N"):
        load_scene(write_scene(tmp_path / "d.toml", "[grid]\nN = [0.3, 0.4, 0.3]\n"))


def test_bogus_scheduler_leaves_no_out_folder(tmp_path, capsys):
    scene = _grid_scene(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(scene), "--scheduler", "bogus", "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, "bogus")
    assert not out.exists()
