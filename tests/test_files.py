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
after an early existence check), measured with ``tests/race_harness.py`` on
2 busy cores: the default sizes (60 lock trials, 40 file races) gave 0-1
trials with two holders and 2-4 races with several writers told they had
written (5 runs); the slow test's sizes (400, 300) gave 7 and 16 double
holders, 32 and 34 multiple writers (2 runs). This code: 0 in every run.
"""

from __future__ import annotations

import contextlib
import errno
import multiprocessing as mp
import os
from pathlib import Path

import pytest
from race_harness import race_files, race_lock

from granpde.io.files import (
    FolderBusyError,
    FolderLock,
    OutputSet,
    place,
    write_atomic,
    write_via,
)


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
    import signal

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
    import signal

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
