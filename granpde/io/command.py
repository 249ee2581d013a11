"""The command line of the running ``granpde`` command, which the files it
writes record in their history (:func:`recording_command`,
:func:`running_command`).
"""

from __future__ import annotations

import contextlib
import shlex
from collections.abc import Iterator, Sequence
from contextvars import ContextVar

__all__ = ["recording_command", "running_command"]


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
