"""The claim on an output folder: :class:`FolderLock` (``fcntl.flock`` on
``.lock``, kept by the kernel, so a killed run leaves no claim), refused with
a :class:`~granpde.core.errors.FolderBusyError` while another process holds
it; :func:`held_signals`, the context that Ctrl-C, SIGTERM and SIGHUP do not
cut (the lock's and an output set's steps that must not stop half-way).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shlex
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from ..core.errors import DiskFullError, FolderBusyError
from .command import running_command
from .disk import _disk_full

__all__ = ["FolderLock", "held_signals"]


#: the signals that stop a run (Ctrl-C, SIGTERM, SIGHUP)
_STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def held_signals() -> Iterator[None]:
    """A context that Ctrl-C, SIGTERM and SIGHUP do not interrupt: each is
    noted while it runs and arrives, as it would have, once it ends. For
    steps that must not stop half-way, such as the renames of an output set.
    Only in the main thread (where Python handles signals).

    The handlers are swapped, not the signal mask: a mask is per thread, and
    a signal blocked in the main thread goes to another (Dask's, tqdm's),
    whose Python handler then runs in the main thread all the same.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    previous = {}
    for signum in _STOPS:
        handler = signal.getsignal(signum)
        if handler is not signal.SIG_IGN and handler is not None:  # None: not Python's
            previous[signum] = signal.signal(signum, lambda n, f: came.append(n))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if came:
            signal.raise_signal(came[0])  # to its own handler, now


#: the locks this process holds: resolved lock path -> [(pid, thread id),
#: depth] (the pid: a forked child inherits this dict, not the locks)
_HELD: dict[str, list] = {}
_HELD_LOCK = threading.Lock()


def _me() -> tuple[int, int]:
    return os.getpid(), threading.get_ident()


class FolderLock:
    """An exclusive claim on an output folder, kept by the kernel.

    ``folder/.lock`` is opened and locked with ``fcntl.flock`` (exclusive,
    non-blocking) and held open for the whole run; the kernel releases the
    lock when the process ends, however it ends, so a killed run leaves no
    claim (at most the file, which locks nothing) and no pid has to be read
    to decide whether a lock is stale. The holder writes its pid, ``owner``
    and command line into the file, for the message of the run it keeps out. Leaving
    removes the file while still holding it; a run that opened the old file
    meanwhile sees, once it has the lock, that the name is no longer that
    file, and starts again on the new one. The same thread may enter the
    lock of a folder it holds again (a command that holds it calls a
    function that takes it).

    Args:
        folder: the output folder (it must exist).
        owner: what takes it, for the message (``"sweep"``, ``"fit"``).

    Raises:
        FolderBusyError: (on entering) another process (or thread) holds the
            folder (:attr:`error`, which subclasses may change).
        DiskFullError: no room for the lock file.
    """

    error: type[Exception] = FolderBusyError

    def __init__(self, folder: str | os.PathLike, owner: str = "granpde"):
        self.path, self.owner = Path(folder) / ".lock", owner
        self._fd: int | None = None
        self._key: str | None = None

    def __enter__(self):
        key = os.path.realpath(self.path)
        with _HELD_LOCK:
            held = _HELD.get(key)
            if held is not None and held[0] == _me():
                held[1] += 1  # re-entered by its holder
                self._key = key
                return self
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as err:
                if _disk_full(err):
                    raise DiskFullError(self.path, 0) from err
                raise
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self._holder(fd)
                os.close(fd)
                msg = (
                    f"out={str(self.path.parent)!r} is busy: {holder} is writing "
                    "into it; wait for it or use another out"
                )
                raise self.error(msg) from None
            except BaseException:
                os.close(fd)
                raise
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # its holder removed that file on leaving: the new one
        try:
            self._write_holder(fd)
        except BaseException:
            self._unlock(fd)
            raise
        self._fd, self._key = fd, key
        with _HELD_LOCK:
            _HELD[key] = [_me(), 1]
        return self

    def _write_holder(self, fd: int) -> None:
        command = running_command()
        command = f"granpde {command}" if command is not None else shlex.join(sys.argv)
        data = f"{os.getpid()}\n{self.owner}\n{command}\n".encode()
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, data, 0)
        except OSError as err:
            if _disk_full(err):
                raise DiskFullError(self.path, len(data)) from err
            raise

    def _holder(self, fd: int) -> str:
        """Who holds the lock, from its file (lines: pid, owner, command):
        ``OWNER process PID (COMMAND)``."""
        text = ""
        deadline = time.monotonic() + 0.5
        while True:  # the holder writes it just after taking the lock
            try:
                text = os.pread(fd, 4096, 0).decode(errors="replace")
            except OSError:
                text = ""
            if text.endswith("\n") or time.monotonic() > deadline:
                break
            time.sleep(0.005)
        pid, owner, command = ([*text.strip().split("\n", 2), "", ""])[:3]
        if not pid.isdigit():
            return "another granpde process"
        command = command.strip()
        return f"{owner or 'granpde'} process {pid}" + (
            f" ({command})" if command else ""
        )

    def _unlock(self, fd: int) -> None:
        with contextlib.suppress(OSError):
            self.path.unlink()  # while still held: see the class docstring
        os.close(fd)  # releases the lock

    def __exit__(self, *exc) -> None:
        with held_signals():  # not cut short by a second signal
            self._leave()

    def _leave(self) -> None:
        if self._key is None:
            return
        key, self._key = self._key, None
        with _HELD_LOCK:
            if self._fd is None:  # a re-entry: its holder keeps the lock
                if key in _HELD:
                    _HELD[key][1] -= 1
                return
            _HELD.pop(key, None)
        fd, self._fd = self._fd, None
        self._unlock(fd)
