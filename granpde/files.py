"""Files written safely: atomic writes, free space, folder locks, output sets.

Every result granpde writes goes through here (NetCDF files through
:func:`granpde.storage.write_netcdf`): to a temporary in the target's folder
that replaces the target only once complete, after a check of the free space,
so that neither a kill nor a full disk leaves a half-written file
(docs/netcdf.md, "How files are written"). A full device is a
:class:`DiskFullError` naming the file and the room it needs. Output folders
are claimed with a :class:`FolderLock`; commands with several outputs write
them as an :class:`OutputSet`, all together or not at all.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shlex
import shutil
import tempfile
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
    "free_space",
    "pid_alive",
    "recording_command",
    "remove_dead_temporaries",
    "running_command",
    "remove_stale_temporaries",
    "write_atomic",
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
        FileExistsError: ``path`` exists and ``overwrite`` is false.
        IsADirectoryError: ``path`` is a folder.
        PermissionError: the folder cannot be created or written (``probe``).
    """
    path = Path(path)
    if path.exists() and path.is_dir():
        msg = f"output path {str(path)!r} is a directory, expected a file name"
        raise IsADirectoryError(msg)
    if path.exists() and not overwrite:
        msg = f"output file {str(path)!r} exists; pass overwrite=True"
        raise FileExistsError(msg)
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

    The free space is checked first; the temporary replaces ``path`` only once
    complete, so a full disk or a kill leaves the previous version (or
    nothing) and no temporary.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false.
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
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


class FolderBusyError(ValueError):
    """Another running granpde process writes into the output folder."""


class FolderLock:
    """An exclusive claim on an output folder: ``folder/.lock`` holds the
    owner's pid. A lock whose process is gone (a killed run) is taken over.

    Args:
        folder: the output folder (it must exist).
        owner: what takes it, for the message (``"sweep"``, ``"fit"``).

    Raises:
        FolderBusyError: (on entering) another running process holds the
            folder (:attr:`error`, which subclasses may change).
        DiskFullError: no room for the lock file.
    """

    error: type[Exception] = FolderBusyError

    def __init__(self, folder: str | os.PathLike, owner: str = "granpde"):
        self.path, self.owner = Path(folder) / ".lock", owner

    def __enter__(self):
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and pid_alive(pid):
                    msg = (
                        f"out={str(self.path.parent)!r} is busy: {self.owner} "
                        f"process {pid} is writing into it; wait for it or use "
                        "another out"
                    )
                    raise self.error(msg) from None
                self.path.unlink(missing_ok=True)  # left by a killed run
                continue
            try:
                with os.fdopen(fd, "w") as fh:
                    fh.write(str(os.getpid()))
            except OSError as err:
                self.path.unlink(missing_ok=True)  # an empty lock locks nothing
                if err.errno in (errno.ENOSPC, errno.EDQUOT):
                    raise DiskFullError(self.path, len(str(os.getpid()))) from err
                raise
            return self
        msg = f"out={str(self.path.parent)!r}: cannot take the lock {self.path}"
        raise self.error(msg)

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


class OutputSet:
    """The outputs of one command in one folder, written all together or not
    at all (``granpde fit``: ``fit.json``, ``fit.nc``, ``fit.png``).

    Entering, before any work: the folder is created, locked
    (:class:`FolderLock`), cleared of dead writers' temporaries, each output
    is refused if it exists (without ``overwrite``), and a staging folder
    ``.<owner>.<pid>.<random>.tmp`` is made in it (which proves the folder
    writable). Outputs are written into the staging folder
    (:meth:`write_bytes` checks the free space first; :meth:`write_with`
    lets a writer such as a plotting function write there) and
    :meth:`commit` renames them all into place. Leaving without a commit (an
    error, Ctrl-C) removes the staging folder, the lock, and the folder and
    its parents as far as this created them, so nothing of a failed run is
    left.

    Args:
        folder: the output folder.
        names: the file names of the outputs.
        overwrite: replace existing outputs.
        owner: what writes the set (for the lock's message and the staging
            folder's name).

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
        names: list[str],
        overwrite: bool = False,
        *,
        owner: str = "granpde",
    ):
        self.folder, self.names = Path(folder), list(names)
        self.overwrite, self.owner = overwrite, owner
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
            for path in self.paths:
                check_output_path(path, self.overwrite)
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
        if name not in self.names:
            msg = f"{name!r} is not one of the outputs {self.names}"
            raise ValueError(msg)
        if self.staging is None:
            msg = "OutputSet: use it in a with statement"
            raise ValueError(msg)
        return self.staging / name

    def write_bytes(self, name: str, data) -> None:
        """Stage output ``name`` with the bytes ``data`` (space checked first).

        Raises:
            DiskFullError: no room for ``data``; names the output.
        """
        staged = self._staged(name)
        try:
            check_free_space(staged, len(data))
            _write_file(staged, data)
        except DiskFullError as err:
            raise DiskFullError(self.folder / name, err.need, err.free) from err

    def write_with(self, name: str, writer) -> None:
        """Stage output ``name`` by calling ``writer(path)`` (e.g. a plotting
        function), whose size is not known before.

        Raises:
            DiskFullError: the device filled up while ``writer`` wrote.
        """
        staged = self._staged(name)
        room = free_space(self.folder)
        try:
            writer(staged)
        except OSError as err:
            if err.errno in (errno.ENOSPC, errno.EDQUOT):
                staged.unlink(missing_ok=True)
                path = self.folder / name
                raise DiskFullError(path, room, more_than=room is not None) from err
            raise

    def commit(self) -> list[Path]:
        """Move every staged output into place (renames: no space needed).

        Raises:
            ValueError: an output was not staged.
        """
        missing = [n for n in self.names if not self._staged(n).exists()]
        if missing:
            msg = f"outputs {missing} were not written"
            raise ValueError(msg)
        for name in self.names:
            os.replace(self._staged(name), self.folder / name)
        self._created = []  # the folder now holds results
        return self.paths

    def __exit__(self, *exc) -> None:
        self._release()

    def _release(self) -> None:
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
    them without each layer passing it on (:func:`granpde.storage.write_netcdf`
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
