"""The one output transaction: :class:`OutputSet`, every command's outputs
staged and placed as one set, all together or not at all, in a locked folder
(:class:`~granpde.io.lock.FolderLock`), its renames not cut by a signal
(:func:`~granpde.io.lock.held_signals`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from ..core.errors import DiskFullError
from .atomic import (
    _exists_message,
    _temporary,
    _write_file,
    place,
    remove_dead_temporaries,
)
from .disk import _disk_full, check_free_space, free_space
from .lock import FolderLock, held_signals

__all__ = ["OutputSet"]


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
