"""granpde.studies.executor: the LocalCluster it starts, and repeated worker deaths
as the environment failing (issue 24, item 10). For the deaths the cluster
is a stand-in: a client whose every task ends in Dask's ``KilledWorker``, as
after its workers died ``allowed-failures + 1`` times (killing real workers
five times took minutes)."""

from __future__ import annotations

import socket
import warnings

import distributed
import pytest
from conftest import one_line, write_scene

from granpde.cli import main
from granpde.studies.executor import MAX_CASES, Executor, ExecutorError


class _Worker:
    address = "tcp://127.0.0.1:40001"


class _DeadFuture:
    def result(self):
        raise distributed.KilledWorker("run_batch-8f3a", _Worker(), 3)


class _DyingClient:
    """A client whose tasks all end in KilledWorker."""

    def scheduler_info(self):
        return {"workers": {"tcp://127.0.0.1:40001": {}}}

    def run(self, func):
        return {}

    def map(self, func, batches, **kwargs):
        return [_DeadFuture() for _ in batches]


@pytest.fixture
def dying(monkeypatch):
    monkeypatch.setattr(
        Executor, "_client", lambda self: (_DyingClient(), lambda interrupted: None)
    )
    monkeypatch.setattr(distributed, "as_completed", iter)


def test_killed_workers_are_an_executor_error_of_one_line(dying):
    executor = Executor("tcp://127.0.0.1:40000", progress=False)
    with pytest.raises(ExecutorError) as info:  # was KilledWorker itself
        executor.map(len, [1, 2, 3], on_result=lambda result: None)
    msg = str(info.value)
    assert "\n" not in msg
    assert "died running task 'run_batch-8f3a' (4 workers in turn" in msg
    assert "tcp://127.0.0.1:40001" in msg
    assert "Inspecting worker logs" not in msg  # not Dask's paragraph


def test_killed_workers_end_a_sweep_with_exit_3_and_one_line(dying, tmp_path, capsys):
    # was "internal error (KilledWorker ...)", exit 70, and Dask's paragraph
    text = 'name = "dying"\nsolvers = ["relax"]\n[grid]\nG = [2.0, 2.5]\n'
    scene = write_scene(tmp_path / "s.toml", text + "[relax]\nn = 64\n")
    args = ["sweep", str(scene), "--scheduler", "tcp://127.0.0.1:40000", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "out")]) == 3
    one_line(
        capsys.readouterr().err,
        "granpde sweep: environment: the Dask workers died running task",
        "out of memory or killed from outside",
    )


def test_a_killed_worker_anywhere_is_the_environment(monkeypatch, capsys):
    # wherever a KilledWorker reaches the command (not only through map)
    import granpde.cli.solve as solve

    def dies(args):
        raise distributed.KilledWorker("warm-up", _Worker(), 3)

    monkeypatch.setattr(solve, "_cmd_compare", dies)
    assert main(["compare", "r.nc"]) == 3
    one_line(capsys.readouterr().err, "granpde compare: environment: the Dask workers")


@pytest.mark.slow
def test_local_cluster_leaves_port_8787_alone():
    """With port 8787 taken (another cluster on the machine, as when several
    people share it), a new LocalCluster says nothing about it: before, its
    scheduler's HTTP server went for 8787 and every sweep and stress printed
    Dask's "Port 8787 is already in use" (and an "unclosed socket")."""
    holder = socket.socket()
    try:
        holder.bind(("", 8787))
        holder.listen()
    except OSError:
        pass  # taken already: by another cluster, the case of the test
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            results = []
            Executor(workers=1, progress=False).map(
                sorted, [3, 1, 2], on_result=results.append
            )
    finally:
        holder.close()
    assert sorted(x for r in results for x in r) == [1, 2, 3]
    said = [str(w.message) for w in caught]
    assert not [s for s in said if "8787" in s or "unclosed" in s], said


# --- moved from test_vocabulary.py ---


def test_one_max_cases():
    from granpde.studies import scene

    assert scene.MAX_CASES is MAX_CASES
    assert Executor("synchronous").max_cases == MAX_CASES
