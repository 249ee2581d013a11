"""Full disks and output sets (issue 18, items 6, 7 and 8).

A full disk is a real one: a 300 kB tmpfs mounted for the test (skipped where
mounting is not allowed), filled up to the room the test wants. Every NetCDF
writer of the command line runs there as a process and must exit 3 with one
line naming the file and the room it needs, with no segfault, no h5py noise,
and nothing left that looks like a result: no temporary, no lock, no file
that says ``status = "running"``, no half of a set of outputs.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import SYNC, dead_pid, held_lock, one_line, run_cli, write_scene
from helpers.fit_data import csv_data

from granpde.cli import main
from granpde.io.files import DiskFullError, OutputSet, check_free_space
from granpde.io.netcdf import write_netcdf
from granpde.studies.sweeps import sweep

DISK_KB = 300


@contextlib.contextmanager
def tmpfs(where: Path, kb: int):
    """A ``kb`` kB tmpfs mounted at ``where`` (skipped where mounting is not
    allowed), unmounted afterwards."""
    where.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command")
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={kb}k", "tmpfs", str(where)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.fixture
def disk(tmp_path):
    """A 300 kB tmpfs at ``tmp_path/disk``, unmounted afterwards."""
    with tmpfs(tmp_path / "disk", DISK_KB) as where:
        yield where


@pytest.fixture
def big_disk(tmp_path):
    """A 2 MB tmpfs at ``tmp_path/disk`` (a scene's outputs, its GIF
    included, take about 850 kB)."""
    with tmpfs(tmp_path / "disk", 2000) as where:
        yield where


def fill(disk: Path, leave_kb: int) -> None:
    """Fill ``disk`` so that about ``leave_kb`` kB stay free."""
    free = shutil.disk_usage(disk).free
    size = free - leave_kb * 1024
    assert size > 0, (free, leave_kb)
    (disk / "fill").write_bytes(b"\0" * size)


def leftovers(disk: Path) -> list[str]:
    """What a failed writer left on ``disk``: temporaries, locks, files that
    claim to be running, (the fill itself not counted)."""
    bad = []
    for path in disk.rglob("*"):
        name = path.name
        if name.endswith(".tmp") or name == ".lock":
            bad.append(str(path.relative_to(disk)))
        elif name.endswith(".nc"):
            with xr.open_dataset(path) as ds:
                if ds.attrs.get("status") == "running":
                    bad.append(f"{path.relative_to(disk)} (running)")
    return bad


def assert_disk_full(code: int, err: str, *words: str) -> str:
    assert code == 3, err  # not 139 (segfault), not 70
    assert "Exception ignored" not in err and "Segmentation" not in err, err
    return one_line(err, "no space left on device", "needs", *words)


# -- 6. every NetCDF writer on a full disk ---------------------------------------------
SCENE = """
name = "full"
[grid]
N = [0.35, 0.4]
"""


@pytest.mark.parametrize(
    ("args", "name", "leave"),
    [
        (["steady", "--out", "{d}/s.nc"], "s.nc", 8),
        (["relax", "--n", "64", "--quiet", "--out", "{d}/r.nc"], "r.nc", 8),
        (["sensitivity", "--n", "64", "--out", "{d}/sens"], "sensitivity", 8),
        (
            ["sweep", "{scene}", "--scheduler", "synchronous", "--quiet"]
            + ["--out", "{d}/sw"],
            "batch-",
            12,
        ),
    ],
    ids=["steady", "relax", "sensitivity", "sweep"],
)
def test_full_disk_exits_3_one_line_nothing_left(tmp_path, disk, args, name, leave):
    scene = write_scene(tmp_path / "full.toml", SCENE)
    fill(disk, leave)
    argv = [a.format(d=disk, scene=scene) for a in args]
    # a process: a failed HDF5 write can crash the interpreter (segfault)
    code, _, err = run_cli(*argv)
    assert_disk_full(code, err, name)
    assert leftovers(disk) == []
    assert not list(disk.rglob("*.png")) and not list(disk.rglob("sweep.nc"))
    if args[0] in ("steady", "relax"):
        assert sorted(p.name for p in disk.iterdir()) == ["fill"]


def test_full_disk_during_trajectory_flushes_removes_running_file(disk):
    """The first flushes fit, a later one does not: the file the run wrote
    (status "running") is removed, not left for ever."""
    fill(disk, 48)
    out = disk / "r.nc"
    # a process: a failed HDF5 write can crash the interpreter (segfault)
    code, _, err = run_cli(
        "relax", "--n", "512", "--keep_trajectory", "--flush_interval", "0",
        "--quiet", "--out", str(out),
    )  # fmt: skip
    assert_disk_full(code, err, "r.nc")
    assert not out.exists()
    assert sorted(p.name for p in disk.iterdir()) == ["fill"]


@pytest.mark.slow
def test_full_disk_fit_leaves_no_outputs_and_keeps_the_old_set(tmp_path, disk):
    csv = csv_data(tmp_path)
    out = disk / "fit"
    args = ["fit", str(csv), "--free", "B31,Br", "--n", "64", "--out", str(out)]
    fill(disk, 40)
    # a process: a failed HDF5 write can crash the interpreter (segfault)
    code, _, err = run_cli(*args)
    assert_disk_full(code, err, "fit")
    assert not out.exists()  # created by the run, removed with it
    assert leftovers(disk) == []
    # an old complete set, then a full disk with --overwrite: the old set stays
    (disk / "fill").unlink()
    code, _, err = run_cli(*args)
    assert code == 0, err
    old = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(old) == ["fit.json", "fit.nc", "fit.png"]
    fill(disk, 40)
    code, _, err = run_cli(*args, "--starts", "2", "--overwrite")
    assert_disk_full(code, err, "fit")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old
    assert leftovers(disk) == []


def test_no_room_for_the_lock_refused_before_work(tmp_path, disk):
    """Not even the folder's lock fits: exit 3 before any work, naming it."""
    csv = csv_data(tmp_path)
    fill(disk, 0)
    out = disk / "fit"
    # a process: the exit status and stderr of the command on a full disk
    code, _, err = run_cli("fit", str(csv), "--free", "B31", "--out", str(out))
    assert_disk_full(code, err, ".lock")
    assert not out.exists()


def test_free_space_checked_before_writing(tmp_path, monkeypatch):
    """Where the size is known, a file that cannot fit is refused before a
    byte is written; the error names the file and both sizes."""

    class Tiny:
        f_frsize, f_bavail = 4096, 2  # 8 kB free

    monkeypatch.setattr(os, "statvfs", lambda path: Tiny)
    ds = xr.Dataset({"a": ("i", np.random.default_rng(0).random(4000))})
    path = tmp_path / "big.nc"
    with pytest.raises(DiskFullError) as info:
        write_netcdf(ds, path)
    err = info.value
    assert err.errno == errno.ENOSPC and err.filename == str(path)
    assert "needs" in err.strerror and "8.2 kB free" in err.strerror
    assert list(tmp_path.iterdir()) == []  # not even a temporary
    check_free_space(path, 100)  # small enough


def test_disk_full_error_pickles():
    err = DiskFullError("/x/y.nc", 2000, 1000)
    import pickle

    back = pickle.loads(pickle.dumps(err))
    assert (back.filename, back.need, back.free, back.errno) == (
        "/x/y.nc",
        2000,
        1000,
        errno.ENOSPC,
    )
    assert str(back) == str(err)


# -- 7. fit and sensitivity outputs: checked first, locked, written as a set -----------
def _never(*args, **kwargs):
    pytest.fail("the computation ran although the outputs were refused")


@pytest.mark.parametrize("command", ["fit", "sensitivity"])
def test_busy_output_folder_refused_before_work(tmp_path, capsys, monkeypatch, command):
    """Another run writing into the folder (its lock is held by a live
    process): refused with exit 2, with or without --overwrite, before any
    work; the lock file of a dead process locks nothing."""
    csv = csv_data(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", _never)
    monkeypatch.setattr(
        sys.modules["granpde.analysis.sensitivity"], "sensitivity", _never
    )
    args = {
        "fit": ["fit", str(csv), "--free", "B31", "--n", "64"],
        "sensitivity": ["sensitivity", "--n", "64"],
    }[command] + ["--out", str(out)]
    with held_lock(out, "fit") as holder:
        for extra in ([], ["--overwrite"]):
            assert main([*args, *extra]) == 2
            one_line(capsys.readouterr().err, "busy", f"fit process {holder}")
        assert sorted(p.name for p in out.iterdir()) == [".lock"]
    monkeypatch.undo()
    (out / ".lock").write_text(str(dead_pid()))
    assert main(args) == 0
    assert not (out / ".lock").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


@pytest.mark.slow
def test_two_fits_into_one_folder_do_not_mix(tmp_path):
    """Two fits a second apart into the same folder: the second is refused
    while the first runs, and the set on disk is the first one's."""
    import json
    import time

    from conftest import start_cli

    csv = csv_data(tmp_path)
    out = tmp_path / "fit"
    args = ["fit", str(csv), "--free", "B31,Br", "--n", "128", "--out", str(out)]
    # a process: a second live writer holding the folder's lock
    first = start_cli(*args, "--starts", "3")
    deadline = time.monotonic() + 60
    while not (out / ".lock").exists():
        assert first.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    code, _, err = run_cli(*args, "--overwrite")
    assert code == 2, err
    one_line(err, "busy", str(first.pid))
    _, err1 = first.communicate(timeout=120)
    assert first.returncode == 0, err1
    d = json.loads((out / "fit.json").read_text())
    with xr.open_dataset(out / "fit.nc") as ds:
        assert ds.attrs["B31"] == pytest.approx(d["estimates"]["B31"], rel=1e-12)
    assert sorted(p.name for p in out.iterdir()) == ["fit.json", "fit.nc", "fit.png"]


def test_unwritable_out_refused_before_work(tmp_path, capsys, monkeypatch):
    csv = csv_data(tmp_path)
    (tmp_path / "afile").write_text("x")
    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", _never)
    bad = tmp_path / "afile" / "fit"  # under a file: cannot be created
    assert main(["fit", str(csv), "--free", "B31", "--out", str(bad)]) == 2
    one_line(capsys.readouterr().err, str(bad))


def test_existing_output_refused_before_work(tmp_path, capsys, monkeypatch):
    """One output of the set exists (``fit.nc`` only): refused before work,
    and nothing else is written."""
    csv = csv_data(tmp_path)
    out = tmp_path / "fit"
    out.mkdir()
    (out / "fit.nc").write_bytes(b"old")
    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", _never)
    assert main(["fit", str(csv), "--free", "B31", "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, "fit.nc", "exists")
    assert sorted(p.name for p in out.iterdir()) == ["fit.nc"]


def test_output_set_commit_is_all_or_nothing(tmp_path):
    out = tmp_path / "set"
    with pytest.raises(RuntimeError, match="boom"):
        with OutputSet(out, ["a.json", "b.nc"]) as outputs:
            outputs.write_bytes("a.json", b"{}")
            raise RuntimeError("boom")
    assert not out.exists()  # created by the set, removed with it
    with OutputSet(out, ["a.json", "b.nc"]) as outputs:
        outputs.write_bytes("a.json", b"{}")
        with pytest.raises(ValueError, match="not written"):
            outputs.commit()
        outputs.write_bytes("b.nc", b"nc")
        assert outputs.commit() == [out / "a.json", out / "b.nc"]
    assert sorted(p.name for p in out.iterdir()) == ["a.json", "b.nc"]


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


# -- issue 24, item 5: every file, not only NetCDF ------------------------------------
def truncated(disk: Path) -> list[str]:
    """The files on ``disk`` that are not whole: NetCDF that does not open,
    PNG or GIF whose frames do not decode, JSON that does not parse."""
    from PIL import Image, ImageSequence

    bad = []
    for path in disk.rglob("*"):
        if not path.is_file() or path.name == "fill":
            continue
        try:
            if path.suffix == ".nc":
                xr.open_dataset(path).close()
            elif path.suffix in (".png", ".gif"):
                with Image.open(path) as image:
                    for frame in ImageSequence.Iterator(image):
                        frame.load()
            elif path.suffix == ".json":
                json.loads(path.read_text())
        except Exception as err:  # noqa: BLE001 - any failure to read: not whole
            bad.append(f"{path.relative_to(disk)} ({type(err).__name__})")
    return bad


RUN_SCENE = """
name = "full"
solvers = ["steady", "relax"]
[sweep]
Br = [-1, -10]
[relax]
n = 32
max_frames = 20
[outputs]
trajectories = true
animation = "gif"
spacetime = true
watch_case = 1
"""


@pytest.mark.parametrize("leave", [660, 200], ids=["at-the-gif", "at-the-cache"])
def test_full_disk_run_leaves_no_truncated_file(tmp_path, big_disk, leave):
    """``granpde run`` with a GIF on a full disk: exit 3, one line naming the
    file and the room, no truncated file of any type, no set half written.
    Its outputs take about 850 kB: the cache (246 kB) and NetCDF files
    (243 kB), the figure (84 kB), then the GIF (221 kB): with 660 kB left the
    device fills during the GIF (before: quickstart's GIF was left truncated,
    110,592 of 414,822 bytes, and the line named no file), with 200 kB in the
    cache."""
    scene = write_scene(tmp_path / "full.toml", RUN_SCENE)
    fill(big_disk, leave)
    out = big_disk / "o"
    # a process: the exit status and the one line of the command
    code, _, err = run_cli("run", str(scene), "--out", str(out), "--quiet")
    line = assert_disk_full(code, err)
    assert str(out) in line
    assert truncated(big_disk) == [] and leftovers(big_disk) == []
    kept = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert kept in ([], ["cache"]), kept  # the cases computed stay for the next run


def test_figure_writer_on_a_full_device_leaves_nothing(tmp_path):
    """A writer that fills the device half-way (as matplotlib or Pillow
    does): DiskFullError naming the output, nothing left of it, the old file
    (with overwrite) untouched; the same inside an output set."""
    from granpde.io.files import write_via

    def half_then_full(path: Path) -> None:
        path.write_bytes(b"\x89PNG half")
        raise OSError(errno.ENOSPC, "No space left on device")

    path = tmp_path / "fig.png"
    path.write_bytes(b"old")
    with pytest.raises(DiskFullError, match="needs more than") as info:
        write_via(path, half_then_full, overwrite=True)
    assert info.value.filename == str(path)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]
    out = tmp_path / "set"
    with pytest.raises(DiskFullError) as info:
        with OutputSet(out, ["a.gif"]) as outputs:
            outputs.write_with("a.gif", half_then_full)
    assert info.value.filename == str(out / "a.gif")
    assert not out.exists()


@pytest.mark.slow
def test_full_disk_run_quickstart(tmp_path, tmp_path_factory):
    """The issue's case: ``granpde run quickstart`` with 1300 kB free."""
    with tmpfs(tmp_path / "disk", 3000) as disk:
        fill(disk, 1300)
        out = disk / "q"
        code, _, err = run_cli("run", "quickstart", "--out", str(out), "--quiet")
        assert str(out) in assert_disk_full(code, err)
        assert truncated(disk) == [] and leftovers(disk) == []


@pytest.mark.slow
@pytest.mark.parametrize(
    "args",
    [
        ["stress", "--quick", "--workers", "1", "--quiet"],
        ["bench", "--quick", "--quiet"],
    ],
    ids=["stress", "bench"],
)
def test_full_disk_reports_and_csv(disk, args):
    """``stress --quick`` and ``bench --quick`` with 8 kB left: exit 3, one
    line naming the file and the room; none of their outputs is left."""
    fill(disk, 8)
    out = disk / "o"
    code, _, err = run_cli(*args, "--out", str(out), timeout=1800)
    # the harnesses' hard cases warn (a tolerance below round-off): the
    # warnings are the cases' own; the error is one line
    err = "\n".join(line for line in err.splitlines() if ": warning: " not in line)
    assert str(out) in assert_disk_full(code, err)
    assert truncated(disk) == [] and leftovers(disk) == []
    assert not out.exists()
