"""The folder lock and the last step of every write, under a race (issue 24,
items 1 and 2).

The race harness: a few processes forked once, which meet at a barrier
before every trial and then all try at once to take the folder's lock (or
to write one new file); a holder keeps the lock a moment and records how
many hold it with it. Before every other trial the folder holds the lock
file of a dead process (what any killed run leaves) or a dead writer's
temporary. No trial may have two holders, and of the writers of one new
file exactly one may succeed, its bytes being the file's.

On d2b46ae (a pid in ``.lock``, broken by read-unlink-create; ``os.replace``
after an early existence check), measured with ``tests/helpers/race_harness.py`` on
2 busy cores: the default sizes (60 lock trials, 40 file races) gave 0-1
trials with two holders and 2-4 races with several writers told they had
written (5 runs); the slow test's sizes (400, 300) gave 7 and 16 double
holders, 32 and 34 multiple writers (2 runs). This code: 0 in every run.
"""

from __future__ import annotations

import contextlib
import errno
import json
import multiprocessing as mp
import os
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import (
    one_line,
    run_cli,
    write_scene,
)
from helpers.fit_data import csv_data
from helpers.race_harness import dead_pid, race_files, race_lock

from granpde.core.errors import DiskFullError, FolderBusyError
from granpde.io.atomic import place, write_atomic, write_via
from granpde.io.disk import check_free_space
from granpde.io.lock import FolderLock
from granpde.io.netcdf import write_netcdf
from granpde.io.transaction import OutputSet


def test_race_harness_one_holder_one_writer(tmp_path):
    """60 lock races (30 with a dead process's lock left) and 40 races for a
    new file: never two holders, exactly one writer per file (0.6-1 s)."""
    (tmp_path / "lock").mkdir()
    (tmp_path / "files").mkdir()
    assert race_lock(tmp_path / "lock", 60) == (0, 0)
    assert race_files(tmp_path / "files", 40) == (0, 0)
    assert not (tmp_path / "lock" / ".lock").exists()  # the last holder's: removed
    assert [p.name for p in (tmp_path / "files").glob(".*")] == []


@pytest.mark.slow
def test_race_harness_many_trials(tmp_path):
    (tmp_path / "lock").mkdir()
    (tmp_path / "files").mkdir()
    assert race_lock(tmp_path / "lock", 400) == (0, 0)
    assert race_files(tmp_path / "files", 300) == (0, 0)


# -- the lock ------------------------------------------------------------------------
def test_lock_names_its_holder_and_is_freed_by_the_kernel(tmp_path):
    """A holder killed with SIGKILL frees the folder at once: the kernel
    drops its lock (the file it leaves locks nothing)."""
    ctx = mp.get_context("fork")
    ready, done = ctx.Event(), ctx.Event()

    def hold() -> None:
        with FolderLock(tmp_path, "fit"):
            ready.set()
            done.wait(30)

    proc = ctx.Process(target=hold)
    proc.start()
    try:
        assert ready.wait(30)
        with pytest.raises(FolderBusyError, match=f"busy: fit process {proc.pid}"):
            with FolderLock(tmp_path, "sweep"):
                pass
        assert (tmp_path / ".lock").read_text().startswith(f"{proc.pid}\n")
    finally:
        proc.kill()
        proc.join()
    assert (tmp_path / ".lock").exists()  # left by the kill
    with FolderLock(tmp_path, "fit"):
        assert (tmp_path / ".lock").read_text().startswith(f"{os.getpid()}\n")
    assert not (tmp_path / ".lock").exists()


def test_lock_reentered_by_its_holder_not_by_a_child(tmp_path):
    with FolderLock(tmp_path):
        with FolderLock(tmp_path):  # the same thread: a nested claim
            pass
        assert (tmp_path / ".lock").exists()  # still held
        pid = os.fork()
        if pid == 0:  # a forked child inherits the registry, not the claim
            try:
                with FolderLock(tmp_path):
                    os._exit(1)
            except FolderBusyError:
                os._exit(0)
            os._exit(2)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0
    assert not (tmp_path / ".lock").exists()


# -- the last step refuses to clobber ------------------------------------------------
def test_place_refuses_an_existing_name_and_a_dangling_link(tmp_path):
    staged = tmp_path / "staged"
    staged.write_bytes(b"new")
    (tmp_path / "old").write_bytes(b"old")
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    for name in ("old", "link"):
        with pytest.raises(FileExistsError, match="exists") as info:
            place(staged, tmp_path / name, overwrite=False)
        assert info.value.errno == errno.EEXIST
    assert staged.read_bytes() == b"new"  # left for the caller to remove
    assert (tmp_path / "link").is_symlink() and (
        tmp_path / "old"
    ).read_bytes() == b"old"
    place(staged, tmp_path / "link", overwrite=True)  # the link itself is replaced
    assert not (tmp_path / "link").is_symlink()
    assert (tmp_path / "link").read_bytes() == b"new" and not staged.exists()


def test_write_atomic_dangling_symlink_is_an_existing_file(tmp_path):
    link = tmp_path / "s.nc"
    link.symlink_to(tmp_path / "gone.nc")
    with pytest.raises(FileExistsError, match="exists"):
        write_atomic(link, b"data")
    assert link.is_symlink() and not (tmp_path / "gone.nc").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.nc"]


def test_write_via_stages_with_the_real_name(tmp_path):
    seen = []

    def writer(path: Path) -> None:
        seen.append(path)
        path.write_bytes(b"png")

    path = tmp_path / "fig.png"
    assert write_via(path, writer) == path
    assert seen[0].name == "fig.png" and seen[0].parent != tmp_path
    assert path.read_bytes() == b"png"
    with pytest.raises(FileExistsError):
        write_via(path, writer)
    write_via(path, lambda p: p.write_bytes(b"new"), overwrite=True)
    assert path.read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]


def test_output_set_commit_refuses_a_file_made_meanwhile(tmp_path):
    """Another program makes one output while the set is written: the commit
    refuses it and takes back the outputs it had placed."""
    with OutputSet(tmp_path, ["a.json", "b.json"]) as outputs:
        outputs.write_bytes("a.json", b"{}")
        outputs.write_bytes("b.json", b"{}")
        (tmp_path / "b.json").write_bytes(b"theirs")
        with pytest.raises(FileExistsError, match="b.json"):
            outputs.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.json"]
    assert (tmp_path / "b.json").read_bytes() == b"theirs"


def test_output_set_replaces_an_earlier_set_whole(tmp_path):
    """With ``overwrite`` and the names of an earlier run, only this run's
    outputs remain; without it, the earlier run's names are refused."""
    (tmp_path / "sub").mkdir()
    for name in ("old.png", "sub/x.nc", "keep.txt"):
        (tmp_path / name).write_bytes(b"old")
    earlier = ["old.png", "sub/x.nc"]
    with pytest.raises(FileExistsError, match="old.png"):
        with OutputSet(tmp_path, ["new.nc"], replaces=earlier):
            pass
    with OutputSet(
        tmp_path, ["new.nc"], True, optional=["sub/y.nc", "z.nc"], replaces=earlier
    ) as outputs:
        outputs.write_bytes("new.nc", b"new")
        outputs.write_bytes("sub/y.nc", b"new")
        assert outputs.commit() == [tmp_path / "new.nc", tmp_path / "sub/y.nc"]
    found = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert found == ["keep.txt", "new.nc", "sub", "sub/y.nc"]


@contextlib.contextmanager
def another_thread():
    """A second thread alive meanwhile (as Dask's and tqdm's are in a
    command): a signal the main thread blocks is delivered to it."""
    import threading

    done = threading.Event()
    thread = threading.Thread(target=done.wait, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


def test_output_set_commit_is_not_cut_by_a_signal(tmp_path, monkeypatch):
    """SIGTERM between two renames of a commit with ``overwrite`` waits for
    the last one: the new set whole, then the stop (before: the first output
    new, the second still the old run's)."""

    import granpde.io.transaction as transaction
    from granpde.core.interrupt import Terminated, terminate_as_interrupt

    for name in ("a.nc", "b.nc"):
        (tmp_path / name).write_bytes(b"old")
    real_place = transaction.place  # OutputSet's last step, where it is called

    def place_then_signal(staged, path, overwrite):
        placed = real_place(staged, path, overwrite)
        os.kill(os.getpid(), signal.SIGTERM)  # after the first rename
        return placed

    monkeypatch.setattr(transaction, "place", place_then_signal)
    with another_thread(), terminate_as_interrupt(), pytest.raises(Terminated):
        with OutputSet(tmp_path, ["a.nc", "b.nc"], True) as outputs:
            outputs.write_bytes("a.nc", b"new")
            outputs.write_bytes("b.nc", b"new")
            outputs.commit()
    assert (tmp_path / "a.nc").read_bytes() == b"new"
    assert (tmp_path / "b.nc").read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.nc", "b.nc"]


def test_output_set_clean_up_is_not_cut_by_a_second_signal(tmp_path, monkeypatch):
    """A second SIGTERM while a stopped set cleans up (systemd's, or Ctrl-C
    pressed twice) waits for it: no staging folder, no lock left (before:
    both left, the clean-up cut at its first step)."""
    import shutil

    from granpde.core.interrupt import Terminated, terminate_as_interrupt

    real_rmtree = shutil.rmtree

    def rmtree_after_a_signal(path, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        return real_rmtree(path, *args, **kwargs)

    monkeypatch.setattr(shutil, "rmtree", rmtree_after_a_signal)
    out = tmp_path / "out"
    with another_thread(), terminate_as_interrupt(), pytest.raises(Terminated):
        with OutputSet(out, ["a.nc"]) as outputs:
            outputs.write_bytes("a.nc", b"new")
            raise KeyboardInterrupt  # the first stop
    assert not out.exists()  # staging folder, lock and the folder it made: gone


# --- moved from test_faults.py ---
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


# --- moved from test_disk.py ---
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
    # in this process: files are built in memory and written with plain file
    # I/O, so HDF5 never meets the full disk (it could crash the interpreter)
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
    # in this process: files are built in memory and written with plain file
    # I/O, so HDF5 never meets the full disk (it could crash the interpreter)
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
    # in this process: files are built in memory and written with plain file
    # I/O, so HDF5 never meets the full disk (it could crash the interpreter)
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
    from granpde.io.atomic import write_via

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
    code, _, err = run_cli(*args, "--out", str(out))
    # the harnesses' hard cases warn (a tolerance below round-off): the
    # warnings are the cases' own; the error is one line
    err = "\n".join(line for line in err.splitlines() if ": warning: " not in line)
    assert str(out) in assert_disk_full(code, err)
    assert truncated(disk) == [] and leftovers(disk) == []
    assert not out.exists()


# --- moved from test_output_folders.py ---


def test_a_failed_output_set_removes_the_parents_it_made(tmp_path):
    out = tmp_path / "a" / "b" / "set"
    with pytest.raises(RuntimeError, match="boom"):
        with OutputSet(out, ["a.json"]):
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []  # a/, a/b/ and set/ are gone


def test_a_failed_output_set_keeps_the_parents_it_found(tmp_path):
    kept = tmp_path / "a"
    (kept / "other").mkdir(parents=True)
    with pytest.raises(RuntimeError, match="boom"):
        with OutputSet(kept / "b" / "set", ["a.json"]):
            raise RuntimeError("boom")
    assert sorted(p.name for p in kept.iterdir()) == ["other"]
    (kept / "other").rmdir()
    with pytest.raises(RuntimeError, match="boom"):
        with OutputSet(kept / "set", ["a.json"]):
            raise RuntimeError("boom")
    assert kept.is_dir()  # it existed before, empty or not


def test_a_committed_output_set_keeps_its_parents(tmp_path):
    out = tmp_path / "a" / "set"
    with OutputSet(out, ["a.json"]) as outputs:
        outputs.write_bytes("a.json", b"{}")
        outputs.commit()
    assert [p.name for p in out.iterdir()] == ["a.json"]


def test_the_old_module_still_gives_every_name_from_its_home():
    """``granpde.io.files``, the old single module (the tests import from the
    defining modules), gives the same objects as they do."""
    import importlib

    import granpde.io.files as old

    names = [n for n in vars(old) if not n.startswith("__") and n != "annotations"]
    assert {"FolderLock", "write_atomic", "recording_command", "OutputSet"} <= set(
        names
    )
    for name in names:
        obj = getattr(old, name)
        home = importlib.import_module(obj.__module__)
        assert home.__name__ != old.__name__ and getattr(home, name) is obj, name
