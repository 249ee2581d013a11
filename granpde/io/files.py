"""Files written safely: atomic writes, free space, folder locks, output sets.

Every file granpde writes goes through here (NetCDF files through
:func:`granpde.io.netcdf.write_netcdf`, figures through :func:`write_via`): to a
temporary in the target's folder that takes the target's name only once
complete, after a check of the free space, so that neither a kill nor a full
disk leaves a half-written file (docs/netcdf.md, "How files are written").
The last step itself refuses to clobber (:func:`place`: a hard link, which
fails if the name exists), so no check made earlier can be overtaken by
another writer. A full device is a :class:`DiskFullError` naming the file and
the room it needs. Output folders are claimed with a :class:`FolderLock` (a
lock the kernel keeps); commands write their outputs as an
:class:`OutputSet`, all together or not at all.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import io
import os
import shlex
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from contextvars import ContextVar
from pathlib import Path

__all__ = [
    "DiskFullError",
    "FolderBusyError",
    "FolderLock",
    "OutputSet",
    "check_free_space",
    "check_output_path",
    "csv_bytes",
    "free_space",
    "held_signals",
    "pid_alive",
    "place",
    "recording_command",
    "remove_dead_temporaries",
    "running_command",
    "remove_stale_temporaries",
    "write_atomic",
    "write_via",
]


def check_output_path(
    path: str | os.PathLike, overwrite: bool = False, *, probe: bool = False
) -> Path:
    """Refuse to clobber an existing result; make sure the folder exists.

    Args:
        path: the output file.
        overwrite: replace an existing file.
        probe: also check, before any work, that the folder is writable.

    Raises:
        FileExistsError: ``path`` exists (a symbolic link to nothing
            included) and ``overwrite`` is false.
        IsADirectoryError: ``path`` is a folder.
        PermissionError: the folder cannot be created or written (``probe``).
    """
    path = Path(path)
    if path.is_dir():
        msg = f"output path {str(path)!r} is a directory, expected a file name"
        raise IsADirectoryError(msg)
    if os.path.lexists(path) and not overwrite:  # a dangling symlink counts
        raise FileExistsError(_exists_message(path))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if probe:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
            os.close(fd)
            os.unlink(tmp)
    except OSError as err:
        msg = f"output path {str(path)!r} is not writable: {err.strerror or err}"
        raise PermissionError(msg) from err
    return path


def _exists_message(path: Path) -> str:
    return f"output file {str(path)!r} exists; pass overwrite=True"


#: errors of :func:`os.link` on a file system without hard links
_NO_LINKS = {errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.ENOSYS, errno.EMLINK}


def place(staged: str | os.PathLike, path: str | os.PathLike, overwrite: bool) -> Path:
    """Give the complete file ``staged`` the name ``path``, in one step that
    itself refuses to clobber.

    Without ``overwrite`` the staged file is hard-linked as ``path`` (the link
    fails if the name exists, a dangling symbolic link included, however late
    another writer made it) and its staged name then removed; with
    ``overwrite`` it is renamed over ``path``. Both stay in one folder and
    need no room. On a file system without hard links the name is checked
    and the file renamed (not proof against a writer racing in between).

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false (the
            staged file is left as it was).
    """
    staged, path = Path(staged), Path(path)
    if overwrite:
        os.replace(staged, path)
        return path
    try:
        os.link(staged, path, follow_symlinks=False)
    except FileExistsError:
        raise FileExistsError(errno.EEXIST, _exists_message(path), str(path)) from None
    except OSError as err:
        if err.errno not in _NO_LINKS:
            raise
        if os.path.lexists(path):
            raise FileExistsError(
                errno.EEXIST, _exists_message(path), str(path)
            ) from None
        os.replace(staged, path)
        return path
    staged.unlink()
    return path


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's live process
    return True


class DiskFullError(OSError):
    """No room on the device for an output (``errno`` ENOSPC).

    ``filename`` is the output, ``strerror`` says how much room it needs (when
    known) and how much is free, so the command line's one line names both.

    Args:
        path: the output that did not fit.
        need: its size in bytes (None: not known).
        free: free bytes in its folder (default: measured now).
        more_than: ``need`` is a lower bound (a file whose size is known only
            once written, such as a figure, did not fit in ``need`` bytes).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        need: int | None,
        free: int | None = None,
        more_than: bool = False,
    ):
        if free is None:
            free = free_space(Path(path).parent)
        room = "?" if free is None else _size(free)
        if need is None:
            text = f"no space left on device ({room} free)"
        elif more_than:
            text = f"no space left on device: it needs more than the {_size(need)} left"
        else:
            text = f"no space left on device: it needs {_size(need)}, {room} free"
        super().__init__(errno.ENOSPC, text, str(path))
        self.need, self.free, self.more_than = need, free, more_than

    def __reduce__(self):  # OSError pickles its args, not these
        return (type(self), (self.filename, self.need, self.free, self.more_than))


def _size(nbytes: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= scale:
            return f"{nbytes / scale:.1f} {unit}"
    return f"{nbytes} B"


def free_space(folder: str | os.PathLike) -> int | None:
    """Bytes free for this user in ``folder`` (None if it cannot be measured)."""
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def check_free_space(path: str | os.PathLike, need: int) -> None:
    """Refuse, before writing, an output of ``need`` bytes that cannot fit.

    The device must hold the file rounded up to whole blocks, plus one block
    (the file's metadata, and the temporary living beside an old version).

    Raises:
        DiskFullError: less room in the folder of ``path`` than that.
    """
    folder = Path(path).parent
    try:
        st = os.statvfs(folder)
    except OSError:
        return  # cannot measure: the write itself is guarded
    block = st.f_frsize or 4096
    free = st.f_bavail * block
    if (-(-need // block) + 1) * block > free:
        raise DiskFullError(path, need, free)


def _temporary_pid(name: str) -> int | None:
    """The pid in a temporary's name ``.<name>.<pid>.<random>.tmp``, else None."""
    if not (name.startswith(".") and name.endswith(".tmp")):
        return None
    parts = name[: -len(".tmp")].rsplit(".", 2)
    if len(parts) == 3 and parts[1].isdigit():
        return int(parts[1])
    return None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Delete the temporary files a killed writer left beside ``path``.

    Temporaries are named ``.<name>.<pid>.<random>.tmp``; those of a process
    that no longer runs are left-overs of a kill during a flush.
    """
    import glob

    removed = []
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid = _temporary_pid(tmp.name)
        if pid is not None and tmp.name[1:].startswith(f"{path.name}.{pid}."):
            if not pid_alive(pid):
                _remove(tmp)
                removed.append(tmp)
    return removed


def remove_dead_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete every temporary (file or staging folder) in ``folder`` whose
    writer no longer runs: ``.<name>.<pid>.<random>.tmp`` of a dead pid.

    A sweep's batches get new names when it resumes, so the temporary of a
    batch being written when the sweep was killed has no later write of the
    same name to clean it up (:func:`remove_stale_temporaries`); this does.
    """
    removed = []
    for tmp in Path(folder).glob(".*.tmp"):
        pid = _temporary_pid(tmp.name)
        if pid is not None and not pid_alive(pid):
            _remove(tmp)
            removed.append(tmp)
    return removed


def _temporary(path: Path, *, folder: bool = False) -> Path:
    """A new temporary beside ``path``, named ``.<name>.<pid>.<random>.tmp``."""
    prefix = f".{path.name}.{os.getpid()}."
    if folder:
        return Path(tempfile.mkdtemp(prefix=prefix, suffix=".tmp", dir=path.parent))
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; results are shared files
    return Path(tmp)


def _write_file(path: Path, data) -> None:
    """``data`` (bytes) into ``path``; a full device raises :class:`DiskFullError`."""
    try:
        with open(path, "wb") as fh:
            fh.write(data)
    except OSError as err:
        if err.errno in (errno.ENOSPC, errno.EDQUOT):
            raise DiskFullError(path, len(data)) from err
        raise


def write_atomic(path: str | os.PathLike, data, overwrite: bool = False) -> Path:
    """Write the bytes ``data`` to ``path`` through a temporary in its folder.

    The free space is checked first; the temporary takes the name ``path``
    only once complete (:func:`place`: without ``overwrite`` a step that fails
    if the name exists by then), so a full disk or a kill leaves the previous
    version (or nothing) and no temporary, and of several writers racing for
    a new name exactly one succeeds.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false (also when
            another writer made it while this one wrote).
        DiskFullError: the device has no room for ``data``.
    """
    path = check_output_path(path, overwrite)
    remove_stale_temporaries(path)
    check_free_space(path, len(data))
    tmp = _temporary(path)
    try:
        try:
            _write_file(tmp, data)
        except DiskFullError as err:
            raise DiskFullError(path, err.need) from err  # name the output
        place(tmp, path, overwrite)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def csv_bytes(rows: list[dict], fields: list[str] | None = None) -> bytes:
    """The rows as CSV (a header, then a line per row), UTF-8 bytes."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=fields or list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return text.getvalue().encode()


def _disk_full(err: OSError) -> bool:
    return err.errno in (errno.ENOSPC, errno.EDQUOT)


def write_via(path: str | os.PathLike, writer, overwrite: bool = False) -> Path:
    """Write ``path`` by calling ``writer(staged)`` (a figure, an animation),
    atomically: into a staging folder ``.<name>.<pid>.<random>.tmp`` beside
    ``path`` (the staged file has the real name, so that a writer that reads
    the format from the suffix sees it), then :func:`place`.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false.
        DiskFullError: the device filled up while ``writer`` wrote; nothing
            of it is left.
    """
    path = check_output_path(path, overwrite)
    remove_stale_temporaries(path)
    room = free_space(path.parent)
    stage = _temporary(path, folder=True)
    try:
        staged = stage / path.name
        try:
            writer(staged)
        except OSError as err:
            if _disk_full(err):
                raise DiskFullError(path, room, more_than=room is not None) from err
            raise
        if not staged.is_file():
            msg = f"{path}: its writer returned without writing the file"
            raise RuntimeError(msg)
        place(staged, path, overwrite)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return path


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


class FolderBusyError(ValueError):
    """Another running granpde process writes into the output folder."""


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


class OutputSet:
    """The outputs of one command in one folder, written all together or not
    at all (``granpde fit``: ``fit.json``, ``fit.nc``, ``fit.png``): the one
    output transaction of granpde's commands.

    Entering, before any work: the folder is created, locked
    (:class:`FolderLock`), cleared of dead writers' temporaries, each output
    is refused if it exists (without ``overwrite``), and a staging folder
    ``.<owner>.<pid>.<random>.tmp`` is made in it (which proves the folder
    writable). Outputs are written into the staging folder
    (:meth:`write_bytes` checks the free space first; :meth:`write_with`
    lets a writer such as a plotting function write there) and
    :meth:`commit` gives them their names, each by :func:`place` (which
    refuses, without ``overwrite``, a name that exists by then; the outputs
    already placed are then taken back). Leaving without a commit (an
    error, Ctrl-C, SIGTERM) removes the staging folder, the lock, and the
    folder and its parents as far as this created them, so nothing of a
    failed run is left and the old outputs stay as they were.

    Args:
        folder: the output folder.
        names: the file names of the outputs (a name may hold a sub-folder,
            ``trajectories/case-0.nc``).
        overwrite: replace existing outputs.
        owner: what writes the set (for the lock's message and the staging
            folder's name).
        optional: names of outputs that a run may not write (checked like
            ``names`` on entering; :meth:`commit` places those staged).
        replaces: the names of an earlier run's outputs (relative to
            ``folder``) that this set replaces: they count as existing
            outputs, and a commit with ``overwrite`` removes those it did not
            write again, so that only this run's outputs remain.

    Raises:
        ValueError: ``folder`` is a file, or a name is not one of ``names``.
        FileExistsError: an output exists and ``overwrite`` is false.
        FolderBusyError: another running process writes into ``folder``.
        PermissionError: ``folder`` cannot be created or written.
        DiskFullError: no room for an output (or for the lock).
    """

    def __init__(
        self,
        folder: str | os.PathLike,
        names: Sequence[str],
        overwrite: bool = False,
        *,
        owner: str = "granpde",
        optional: Sequence[str] = (),
        replaces=(),
    ):
        self.folder, self.names = Path(folder), list(names)
        self.optional = [n for n in optional if n not in self.names]
        self.overwrite, self.owner = overwrite, owner
        self.replaces = replaces
        self.staging: Path | None = None
        self._lock = FolderLock(self.folder, owner)
        #: the folders this set made, the output folder first, then its
        #: parents up to the first that existed: removed again on failure
        self._created: list[Path] = []

    @property
    def paths(self) -> list[Path]:
        """Where the outputs end up."""
        return [self.folder / name for name in self.names]

    def __enter__(self) -> OutputSet:
        if self.folder.exists() and not self.folder.is_dir():
            msg = f"--out {str(self.folder)!r} is a file, expected a folder"
            raise ValueError(msg)
        self._created = [
            p for p in (self.folder, *self.folder.parents) if not p.exists()
        ]
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            self._remove_folder()  # the parents made before the failure
            msg = f"--out {str(self.folder)!r} cannot be created: {err.strerror or err}"
            raise PermissionError(msg) from err
        try:
            self._lock.__enter__()
        except BaseException:
            self._remove_folder()  # not ours to unlock: only what this made
            raise
        try:
            remove_dead_temporaries(self.folder)
            if callable(self.replaces):  # read under the lock
                self.replaces = list(self.replaces())
            self.replaces = list(self.replaces)
            for name in [*self.names, *self.optional, *self.replaces]:
                path = self.folder / name  # (no folder made for it here)
                if path.is_dir():
                    msg = f"output {str(path)!r} is a directory, expected a file"
                    raise IsADirectoryError(msg)
                if os.path.lexists(path) and not self.overwrite:
                    raise FileExistsError(_exists_message(path))
            try:
                self.staging = _temporary(self.folder / self.owner, folder=True)
            except OSError as err:
                msg = f"--out {str(self.folder)!r} is not writable: {err.strerror}"
                raise PermissionError(msg) from err
        except BaseException:
            self._release()
            raise
        return self

    def _staged(self, name: str) -> Path:
        if name not in self.names and name not in self.optional:
            msg = f"{name!r} is not one of the outputs {self.names + self.optional}"
            raise ValueError(msg)
        if self.staging is None:
            msg = "OutputSet: use it in a with statement"
            raise ValueError(msg)
        staged = self.staging / name
        staged.parent.mkdir(parents=True, exist_ok=True)
        return staged

    def write_bytes(self, name: str, data) -> Path:
        """Stage output ``name`` with the bytes ``data`` (space checked first).

        Returns:
            Where the output will be once committed.

        Raises:
            DiskFullError: no room for ``data``; names the output.
        """
        staged = self._staged(name)
        try:
            check_free_space(staged, len(data))
            _write_file(staged, data)
        except DiskFullError as err:
            staged.unlink(missing_ok=True)
            raise DiskFullError(self.folder / name, err.need, err.free) from err
        return self.folder / name

    def write_with(self, name: str, writer) -> Path:
        """Stage output ``name`` by calling ``writer(path)`` (e.g. a plotting
        function), whose size is not known before.

        Returns:
            Where the output will be once committed.

        Raises:
            DiskFullError: the device filled up while ``writer`` wrote.
        """
        staged = self._staged(name)
        room = free_space(self.folder)
        try:
            writer(staged)
        except OSError as err:
            if _disk_full(err):
                staged.unlink(missing_ok=True)
                path = self.folder / name
                raise DiskFullError(path, room, more_than=room is not None) from err
            raise
        return self.folder / name

    def commit(self) -> list[Path]:
        """Give every staged output its name (links or renames: no space
        needed); with ``overwrite``, remove the outputs of :attr:`replaces`
        that this set did not write again.

        Ctrl-C, SIGTERM and SIGHUP wait until the last name is given
        (:func:`held_signals`): stopped half-way, a commit with
        ``overwrite`` would leave half of the new set over half of the old.

        Returns:
            The outputs written: every one of ``names``, then the optional
            ones staged.

        Raises:
            ValueError: an output of ``names`` was not staged.
            FileExistsError: an output appeared meanwhile (``overwrite``
                false); the outputs placed before it are taken back.
        """
        missing = [n for n in self.names if not self._staged(n).exists()]
        if missing:
            msg = f"outputs {missing} were not written"
            raise ValueError(msg)
        with held_signals():
            return self._commit()

    def _commit(self) -> list[Path]:
        written = self.names + [n for n in self.optional if self._staged(n).exists()]
        placed: list[Path] = []
        try:
            for name in written:
                path = self.folder / name
                if path.parent != self.folder and not path.parent.is_dir():
                    path.parent.mkdir(parents=True, exist_ok=True)
                placed.append(place(self._staged(name), path, self.overwrite))
        except BaseException:
            if not self.overwrite:
                for path in placed:  # ours: linked by this commit
                    path.unlink(missing_ok=True)
            raise
        if self.overwrite:
            keep = {os.path.normpath(n) for n in written}
            for name in self.replaces:
                if os.path.normpath(name) not in keep:
                    stale = self.folder / name
                    stale.unlink(missing_ok=True)
                    with contextlib.suppress(OSError):  # emptied by this: gone
                        if stale.parent != self.folder:
                            stale.parent.rmdir()
        self._created = []  # the folder now holds results
        return placed

    def __exit__(self, *exc) -> None:
        self._release()

    def _release(self) -> None:
        # a second Ctrl-C or SIGTERM (systemd's, a user's twice) waits for
        # the clean-up, which it would cut short: staging folder and lock left
        with held_signals():
            self._clean_up()

    def _clean_up(self) -> None:
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        self._lock.__exit__()
        self._remove_folder()

    def _remove_folder(self) -> None:
        # only empty ones, deepest first: nothing of this run stays (the
        # default runs/out/fit made no runs/out either), nothing else goes
        for folder in self._created:
            try:
                folder.rmdir()
            except OSError:
                break
        self._created = []


#: the command line of the running ``granpde`` command, which the files it
#: writes record in their history (set by :func:`recording_command`), else
#: None. A context variable, not ``sys.argv``: a program or a test calling
#: ``main([...])`` or ``write_netcdf`` has an ``argv`` of its own.
_COMMAND: ContextVar[str | None] = ContextVar("granpde_command", default=None)


@contextlib.contextmanager
def recording_command(argv: Sequence[str]) -> Iterator[None]:
    """A context in which the files written record ``granpde ARGV``.

    The ``granpde`` command runs its sub-command inside it, so the files
    written deep inside a scene or a sweep name the command line that made
    them without each layer passing it on (:func:`granpde.io.netcdf.write_netcdf`
    reads it through :func:`running_command`).

    Args:
        argv: the command's arguments, without the program name.
    """
    token = _COMMAND.set(shlex.join(argv))
    try:
        yield
    finally:
        _COMMAND.reset(token)


def running_command() -> str | None:
    """The arguments of the running ``granpde`` command (one shell line), or
    None outside it (:func:`recording_command`)."""
    return _COMMAND.get()
