"""Files written safely: the front of the modules that do it, kept for the
imports of ``granpde.io.files``.

Every file granpde writes goes through them (NetCDF files through
:func:`granpde.io.netcdf.write_netcdf`, figures through :func:`write_via`):
atomic writes of one file and their last step that refuses to clobber
(:mod:`granpde.io.atomic`: :func:`write_atomic`, :func:`write_via`,
:func:`place`, the temporaries of dead writers), the free-space check and a
full disk (:mod:`granpde.io.disk`: :func:`check_free_space`,
:class:`DiskFullError`), the claim on an output folder and the signals held
over steps that must not stop half-way (:mod:`granpde.io.lock`:
:class:`FolderLock`, :func:`held_signals`), the one output transaction
(:mod:`granpde.io.transaction`: :class:`OutputSet`) and the command line the
files record (:mod:`granpde.io.command`). The exceptions live in
:mod:`granpde.core.errors` (docs/netcdf.md, "How files are written").

A test that replaces a function (``place``, ``fcntl.flock``) patches it in
the module that calls it, not here. It has no ``__all__``: its names are
the other modules' (each listed there).
"""

from __future__ import annotations

from ..core.errors import DiskFullError as DiskFullError
from ..core.errors import FolderBusyError as FolderBusyError
from .atomic import _temporary as _temporary
from .atomic import check_output_path as check_output_path
from .atomic import csv_bytes as csv_bytes
from .atomic import pid_alive as pid_alive
from .atomic import place as place
from .atomic import remove_dead_temporaries as remove_dead_temporaries
from .atomic import remove_stale_temporaries as remove_stale_temporaries
from .atomic import write_atomic as write_atomic
from .atomic import write_via as write_via
from .command import recording_command as recording_command
from .command import running_command as running_command
from .disk import check_free_space as check_free_space
from .disk import free_space as free_space
from .lock import FolderLock as FolderLock
from .lock import held_signals as held_signals
from .transaction import OutputSet as OutputSet
