"""Sweeps on dask.distributed: equality with serial runs, worker loss, resume."""

from __future__ import annotations

import contextlib
import json
import linecache
import os
import signal
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import (
    SYNC,
    held_lock,
    interrupt_when,
    one_line,
    run_cli,
    start_cli,
    write_scene,
)
from helpers.race_harness import dead_pid
from helpers.scenes import GRID_SCENE, SWEEP_SCENE
from helpers.signals import (
    assert_quiet_interrupt,
    ctrl_c_while_computing,
    start_group,
)

import granpde
from granpde import Params, RelaxSettings, SteadySettings
from granpde.cli import main
from granpde.io.rows import NUMBERS, row_attrs
from granpde.studies.executor import Executor
from granpde.studies.scene import (
    SceneError,
    load_scene,
)
from granpde.studies.sweeps import SweepError, expand_grid, sweep

distributed = pytest.importorskip("distributed")

GRID = {
    "alpha_deg": [20.0, 80.0],
    ("B31", "B32"): [(1.0, 5.0), (0.5, 1.0)],
    "N": [0.3, 0.4],
}


@contextlib.contextmanager
def local_cluster():
    """A Client on a two-process LocalCluster, closed on exit."""
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # any free port: two clusters may run at once
        host="127.0.0.1",
    )
    c = distributed.Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


@pytest.fixture(scope="module")
def client():
    """Shared by the tests that leave the cluster as they found it."""
    with local_cluster() as c:
        yield c


def assert_same(a: xr.Dataset, b: xr.Dataset):
    for name in a.data_vars:
        if a[name].dtype == object:
            assert (a[name].values == b[name].values).all(), name
        elif not name.endswith("_time"):
            np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_grid_expansion_and_zipped_dimension():
    dims, cases = expand_grid(GRID, Params())
    assert [d[0] for d in dims] == ["alpha_deg", "B31,B32", "N"]
    assert len(cases) == 8
    assert (cases[3].alpha_deg, cases[3].B31, cases[3].B32, cases[3].N) == (
        20,
        0.5,
        1,
        0.4,
    )
    with pytest.raises(SweepError, match="unknown parameter 'Gx'"):
        expand_grid({"Gx": [1]}, Params())
    with pytest.raises(SweepError, match="Br=5"):
        expand_grid({"Br": [-1, 5]}, Params())


def test_localcluster_equals_serial_case_by_case(client, tmp_path):
    both = {"steady": True, "relax": RelaxSettings(n=32)}
    serial = sweep(grid=GRID, **both, executor=SYNC)
    parallel = sweep(grid=GRID, **both, executor=Executor(client), out_dir=tmp_path)
    assert parallel.sizes["alpha_deg"] == 2 and parallel.sizes["B31,B32"] == 2
    assert (parallel.steady_status == "converged").all()
    assert (parallel.relax_status == "converged").all()
    assert float(parallel.diff_max_phi.max()) < 2e-3
    # the steady profiles are given on the relaxation's grid
    assert parallel.U.dims[-1] == "y_face" and parallel.phi.dims[-1] == "y"
    assert_same(serial, parallel)
    with xr.open_dataset(tmp_path / "sweep.nc") as back:
        np.testing.assert_array_equal(back.phi.values, parallel.phi.values)


def test_failed_case_is_recorded_and_sweep_goes_on():
    ds = sweep(
        grid={"S": [100.0], "G": [10.0, 2.5]},  # the failure first
        # solve_bvp needs more than 1000 nodes at G = 10 (the collocation
        # default solves it on fewer)
        steady=SteadySettings(method="bvp", max_nodes=1000),
        executor=SYNC,
    )
    status = ds.steady_status.values
    assert status[0, 0] in ("node limit", "no steady solution")
    assert np.isnan(ds.phi.values[0, 0]).all()  # no profile for a failed case
    assert status[0, 1] == "converged"  # the sweep went on
    assert np.isfinite(ds.phi.values[0, 1]).all()


def test_resume_computes_only_missing_cases(client, tmp_path):
    grid = {"alpha_deg": [10.0, 20.0, 45.0, 80.0], "G": [1.0, 2.5]}
    pairs = Executor(client, batch_size=2)
    full = sweep(grid=grid, executor=pairs, out_dir=tmp_path)
    batches = sorted((tmp_path / "batches").glob("*.nc"))
    assert len(batches) == 4
    with xr.open_dataset(batches[0]) as ds:
        lost = ds.sizes["case"]
    batches[0].unlink()
    with pytest.raises(FileExistsError):
        sweep(grid=grid, executor=pairs, out_dir=tmp_path)
    with pytest.raises(SweepError, match="different sweep"):
        sweep(grid={"alpha_deg": [10.0]}, executor=pairs, out_dir=tmp_path, resume=True)
    again = sweep(grid=grid, executor=pairs, out_dir=tmp_path, resume=True)
    assert again.attrs["cases_computed"] == lost
    assert_same(full, again)


def make_gate(gate_dir: str, first_held: int):
    """The kill test's hook, to install on every worker with ``client.run``.

    It wraps ``granpde.studies.sweeps.run_batch`` in the worker process: a batch
    computes as usual, but one holding a case >= ``first_held`` then announces
    itself (file ``held-<pid>`` in ``gate_dir``) and returns only once the file
    ``open`` exists. Workers started later (the replacement of a killed one)
    run the plain function. A nested function, so cloudpickle sends it by value.
    """

    def install() -> int:
        import os
        import time

        import granpde.studies.sweeps

        compute = granpde.studies.sweeps.run_batch
        gate = Path(gate_dir)

        def held_run_batch(batch, **options):
            rows = compute(batch, **options)
            if max(case for case, _ in batch) >= first_held:
                (gate / f"held-{os.getpid()}").touch()
                while not (gate / "open").exists():
                    time.sleep(0.01)
            return rows

        held_run_batch.__wrapped__ = compute
        granpde.studies.sweeps.run_batch = held_run_batch
        return os.getpid()

    return install


def synchronous_sweep(
    tmp_path: Path, scene: str, name: str = "s.toml", out: str = "out"
) -> tuple[Path, list[str]]:
    """The scene file ``name`` of the text ``scene`` in tmp_path and the
    command line of its sweep in this process (the synchronous scheduler)
    into ``tmp_path / out``: (that folder, the arguments)."""
    path = write_scene(tmp_path / name, scene)
    folder = tmp_path / out
    return folder, [
        "sweep",
        str(path),
        "--scheduler",
        "synchronous",
        "--out",
        str(folder),
    ]


def remove_gate() -> None:
    """Undo :func:`make_gate`'s hook in a worker (``client.run``)."""
    import granpde.studies.sweeps

    hooked = granpde.studies.sweeps.run_batch
    granpde.studies.sweeps.run_batch = getattr(hooked, "__wrapped__", hooked)


def test_sweep_command_writes_dataset_and_maps(tmp_path, capsys):
    from granpde.cli import main

    out, args = synchronous_sweep(
        tmp_path, "[grid]\nalpha_deg = [20, 80]\nG = [1, 2.5]\n"
    )
    assert main([*args, "--quiet"]) == 0
    assert "4 cases" in capsys.readouterr().out
    with xr.open_dataset(out / "sweep.nc") as ds:
        assert ds.sizes["alpha_deg"] == 2 and (ds.steady_status == "converged").all()
    assert (out / "s-sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert main([*args, "--quiet"]) == 2  # an existing sweep needs --resume


def test_sweep_command_holds_its_folder_once_for_sweep_and_map(
    tmp_path, capsys, monkeypatch
):
    """The map is drawn under the lock the sweep took: the folder is claimed
    once (before: released after sweep.nc and taken again for the map, so a
    sweep started in between held the folder and this one was refused)."""
    import granpde.io.lock
    from granpde.cli import main

    claims = []
    real_flock = granpde.io.lock.fcntl.flock

    def counting_flock(fd, operation):
        claims.append(operation)
        return real_flock(fd, operation)

    monkeypatch.setattr(granpde.io.lock.fcntl, "flock", counting_flock)
    out, args = synchronous_sweep(tmp_path, "[grid]\nalpha_deg = [20, 80]\n")
    assert main([*args, "--quiet"]) == 0
    assert "s-sweep.png" in capsys.readouterr().out
    assert len(claims) == 1, claims


def test_a_workers_warnings_are_given_in_this_process(client):
    """A warning on a worker is warned again here (where the command line
    prints it as one line), not printed to the worker's stderr."""

    def warning_batch(batch):  # nested: cloudpickle sends it by value
        import warnings

        from granpde import ToleranceWarning

        for item in batch:
            warnings.warn(f"item {item}", ToleranceWarning, stacklevel=1)
        return list(batch)

    got = []
    with pytest.warns(granpde.ToleranceWarning) as record:
        Executor(client, batch_size=1).map(warning_batch, [1, 2], on_result=got.extend)
    assert sorted(got) == [1, 2]
    assert sorted(str(w.message) for w in record) == ["item 1", "item 2"]


def test_scheduler_given_by_address(client):
    client.wait_for_workers(2, timeout=60)
    address = client.scheduler.address
    ds = granpde.sweep(grid={"G": [1.0, 2.5]}, executor=Executor(address))
    assert (ds.steady_status == "converged").all()
    assert ds.attrs["workers"] == 2


def _odd_warnings(batch):
    """A batch function by name (its warnings' file is this one, on a worker
    too) that warns a RuntimeWarning and one of a class defined here."""

    class CodedWarning(UserWarning):  # defined here: no pickle by name
        def __init__(self, text, code):
            super().__init__(text, code)

    warnings.warn("plain", RuntimeWarning, stacklevel=1)
    warnings.warn(CodedWarning("coded", 7), stacklevel=1)
    return list(batch)


def test_a_workers_warning_keeps_its_location_and_odd_categories(client):
    """A worker's warning is given here at its own file and line (a filter by
    module, the location shown: as with the synchronous executor), and one
    whose category does not come back from pickle or takes other constructor
    arguments arrives as a UserWarning naming it, not as a failed sweep."""
    got = []
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        Executor(client, batch_size=1).map(_odd_warnings, [1], on_result=got.extend)
    assert got == [1]
    by_text = {str(w.message): w for w in record}
    plain = by_text["plain"]
    assert plain.category is RuntimeWarning
    assert plain.filename == __file__
    assert 'warnings.warn("plain"' in linecache.getline(__file__, plain.lineno)
    (coded,) = [w for w in record if "coded" in str(w.message)]
    assert coded.category is UserWarning
    assert "CodedWarning" in str(coded.message)


def test_a_workers_warning_under_an_error_filter_keeps_its_batch(client):
    """A caller's "error" filter turns a worker's warning into an exception
    here, as the synchronous executor would, after its batch is handed over
    (stored: a resume does not compute it again)."""
    got = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(RuntimeWarning, match="plain"):
            Executor(client, batch_size=1).map(_odd_warnings, [1], on_result=got.extend)
    assert got == [1]


def _repeating_warning(batch):
    """A batch function by name whose warning repeats, as in a kernel's loop."""
    for _ in range(1000):
        warnings.warn("overflow", RuntimeWarning, stacklevel=1)
    return list(batch)


def test_a_warning_repeated_on_a_worker_is_sent_once(client):
    got = []
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")  # would show every one that arrived
        Executor(client, batch_size=1).map(
            _repeating_warning, [1], on_result=got.extend
        )
    assert got == [1]
    assert [str(w.message) for w in record] == ["overflow"]  # was 1000 of them


def test_killed_worker_loses_no_finished_case(client, tmp_path):
    """A worker killed while it holds an unfinished case: the finished cases
    stay on disk, the lost one is rerun, the result equals a serial sweep.

    It kills a worker of the module's cluster and leaves the cluster as it
    found it: two workers (the nanny's replacement for the killed one), the
    plain batch function on both. A cluster of its own cost a second
    cluster's start and its workers' imports (studies/test_sweeps.py 10.7 -> 7.6 s).
    It is the file's last test all the same.
    """
    grid = {"alpha_deg": [20.0, 45.0, 80.0], "N": [0.3, 0.4]}
    relax = RelaxSettings(n=64)
    serial = sweep(grid=grid, steady=False, relax=relax, executor=SYNC)
    gate, out = tmp_path / "gate", tmp_path / "out"
    gate.mkdir()
    batch_dir = out / "batches"
    result = {}
    pids = client.run(make_gate(str(gate), first_held=2))

    def run():
        result["ds"] = sweep(
            grid=grid,
            steady=False,
            relax=relax,
            executor=Executor(client, batch_size=1),
            out_dir=out,
        )

    thread = threading.Thread(target=run)
    thread.start()
    try:
        deadline = time.monotonic() + 120  # a guard against a hang, not a race
        while not (
            list(gate.glob("held-*"))
            and batch_dir.exists()
            and len(list(batch_dir.glob("*.nc"))) >= 2
        ):
            assert thread.is_alive(), "the sweep ended before any case was held"
            assert time.monotonic() < deadline, "no case was held within 120 s"
            time.sleep(0.01)
        # cases 0 and 1 are finished and stored; every other case is held
        done_before = len(list(batch_dir.glob("*.nc")))
        victim = int(sorted(gate.glob("held-*"))[0].name.split("-")[1])
        assert victim in pids.values()
        os.kill(victim, signal.SIGKILL)
    finally:
        (gate / "open").touch()
        thread.join(120)
        client.wait_for_workers(2, timeout=60)
        client.run(remove_gate)
    assert not thread.is_alive()
    assert done_before == 2
    ds = result["ds"]
    assert (ds.relax_status == "converged").all()
    assert_same(serial, ds)
    assert len(list(batch_dir.glob("*.nc"))) == 6
    # the cluster as the other tests use it
    now = client.run(os.getpid)
    assert len(now) == 2 and victim not in now.values()  # the replacement
    functions = client.run(
        lambda: __import__("granpde.studies.sweeps").studies.sweeps.run_batch
    )
    assert not any(hasattr(f, "__wrapped__") for f in functions.values())


def test_resume_refuses_a_folder_without_a_sweep(tmp_path):
    # --resume on a folder that does not exist started a new sweep in silence
    grid = {"alpha_deg": [10.0, 20.0]}
    missing = tmp_path / "nope"
    with pytest.raises(SweepError, match=r"out_dir=.*nope' does not exist"):
        sweep(grid=grid, executor=SYNC, out_dir=missing, resume=True)
    assert not missing.exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(
        SweepError, match=r"holds no sweep \(no sweep-settings.json, no batches\)"
    ):
        sweep(grid=grid, executor=SYNC, out_dir=tmp_path / "empty", resume=True)
    assert list((tmp_path / "empty").iterdir()) == []


# --- moved from test_faults.py ---
@pytest.mark.slow
def test_ctrl_c_sweep_synchronous_resume_recomputes_interrupted(tmp_path):
    out, args = synchronous_sweep(tmp_path, SWEEP_SCENE)
    # a process: a real SIGINT during a sweep
    proc = start_cli(*args, "--quiet")
    code, _, err = interrupt_when(
        proc, lambda: any((out / "batches").glob("batch-*.nc")), "the first batch"
    )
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
    out, args = synchronous_sweep(tmp_path, GRID_SCENE, "g.toml")
    out.mkdir()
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
    changed = GRID_SCENE.replace("0.35, 0.4", "0.4, 0.45")
    _, args = synchronous_sweep(tmp_path, changed, "g.toml")  # into out, as above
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
    grid = PTC_SCENE + "[grid]\nN = [0.35, 0.4]\n"
    out, args = synchronous_sweep(tmp_path, grid, "ptcg.toml", out="sw")
    assert main([*args, "--quiet"]) == 0
    with xr.open_dataset(out / "sweep.nc") as ds:
        assert set(ds["relax_status"].values) == {"residual stall"}
        assert json.loads(ds.attrs["relax_settings"])["method"] == "ptc"


def test_duplicate_grid_values_refused(tmp_path):
    with pytest.raises(SweepError, match="twice"):
        expand_grid({"N": [0.3, 0.3]}, Params())
    with pytest.raises(SceneError, match=r"grid\.N"):
        load_scene(write_scene(tmp_path / "d.toml", "[grid]\nN = [0.3, 0.4, 0.3]\n"))


# --- moved from test_disk.py ---
# -- 8. a killed sweep's batch temporaries are removed on resume -----------------------
def test_resume_removes_dead_batch_temporaries(tmp_path):
    out = tmp_path / "sw"
    grid = {"N": [0.35, 0.4]}
    sweep(grid=grid, executor=SYNC, out_dir=out, points=21)
    batches = out / "batches"
    dead = batches / f".batch-0123456789ab.nc.{dead_pid()}.k3j_x9.tmp"
    live = batches / f".batch-ba9876543210.nc.{os.getppid()}.q1w2e3.tmp"
    dead.write_bytes(b"\0" * 110_000)  # a batch being written at the kill
    live.write_bytes(b"busy")  # a live writer's file is not touched
    sweep(grid=grid, executor=SYNC, out_dir=out, points=21, resume=True)
    assert not dead.exists()
    assert live.exists()


def test_fresh_sweep_not_blocked_by_dead_temporary(tmp_path):
    """A folder whose only content is a dead writer's temporary holds no sweep."""
    out = tmp_path / "sw"
    (out / "batches").mkdir(parents=True)
    dead = out / "batches" / f".batch-0123456789ab.nc.{dead_pid()}.abc.tmp"
    dead.write_bytes(b"half")
    ds = sweep(grid={"N": [0.35]}, executor=SYNC, out_dir=out, points=21)
    assert not dead.exists()
    assert set(np.ravel(ds["steady_status"].values)) == {"converged"}


# --- moved from test_vocabulary.py ---


SMALL = RelaxSettings(n=32, keep_trajectory=False)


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


class _LosingExecutor(Executor):
    """Runs every case but the last two, as if their results were lost: the
    sweep must refuse to assemble a result with holes."""

    def map(self, func, items, **kwargs):
        super().map(func, items[:-2], **kwargs)


def test_incomplete_sweep_raises_sweep_error():
    losing = _LosingExecutor("synchronous", progress=False)
    with pytest.raises(SweepError, match="sweep incomplete: 2 cases have no result"):
        sweep(grid={"G": [2.0, 3.0]}, executor=losing)


# --- moved from test_interrupts.py ---


# -- 9. Ctrl-C on a LocalCluster: no worker tracebacks ---------------------------------
def test_ctrl_c_sweep_on_workers_is_quiet(tmp_path):
    scene = write_scene(tmp_path / "s.toml", SWEEP_SCENE)
    proc = start_group(
        "sweep", str(scene), "--workers", "2", "--out", str(tmp_path / "o"), "--quiet"
    )
    code, _, err = ctrl_c_while_computing(proc, 1.0)
    assert_quiet_interrupt(code, err)
