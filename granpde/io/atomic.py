"""Atomic writes of one file: to a temporary in the target's folder that
takes the target's name only once complete (:func:`write_atomic` for bytes,
:func:`write_via` for a writer such as a figure's), after a check of the free
space, so that neither a kill nor a full disk leaves a half-written file. The
last step itself refuses to clobber (:func:`place`: a hard link, which fails
if the name exists), so no check made earlier can be overtaken by another
writer. The temporaries of dead writers are removed
(:func:`remove_stale_temporaries`, :func:`remove_dead_temporaries`).
"""

from __future__ import annotations

import csv
import errno
import io
import os
import shutil
import tempfile
from pathlib import Path

from ..core.errors import DiskFullError
from .disk import _disk_full, check_free_space, free_space

__all__ = [
    "check_output_path",
    "place",
    "pid_alive",
    "remove_stale_temporaries",
    "remove_dead_temporaries",
    "write_atomic",
    "csv_bytes",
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
        if _disk_full(err):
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
