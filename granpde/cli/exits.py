"""The exit statuses of the ``granpde`` command, and which error gives which.

The one source of the statuses: the constants below, their meanings
(:data:`EXIT_STATUSES`, whose table :func:`exit_table` is the README's
"Exit statuses" table, checked by ``tests/cli/test_exits.py``), and
:func:`status_of`, the status and the word of the one stderr line for an
error. Every non-zero exit prints one line naming the thing and what is
allowed, and no traceback (``--debug`` shows one); a closed pipe (141) exits
without a line.
"""

from __future__ import annotations

import errno
import re

from ..core.errors import NumericalError
from ..core.interrupt import exit_status, signal_name
from ..studies.executor import ExecutorError

__all__ = [
    "EXIT_OK",
    "EXIT_NUMERICAL",
    "EXIT_USAGE",
    "EXIT_ENVIRONMENT",
    "EXIT_INTERNAL",
    "EXIT_HANGUP",
    "EXIT_INTERRUPTED",
    "EXIT_BROKEN_PIPE",
    "EXIT_TERMINATED",
    "EXIT_STATUSES",
    "exit_table",
    "status_of",
    "message",
    "killed_worker",
]

#: success
EXIT_OK = 0
#: a numerical failure, reported with what failed, where and when
EXIT_NUMERICAL = 1
#: the command or its inputs must change
EXIT_USAGE = 2
#: the environment: scheduler, memory, disk
EXIT_ENVIRONMENT = 3
#: a bug in granpde (sysexits' EX_SOFTWARE): please report it
EXIT_INTERNAL = 70
#: 128 + SIGHUP
EXIT_HANGUP = 129
#: 128 + SIGINT (Ctrl-C)
EXIT_INTERRUPTED = 130
#: 128 + SIGPIPE: the reader of the output went away
EXIT_BROKEN_PIPE = 141
#: 128 + SIGTERM
EXIT_TERMINATED = 143

#: every exit status of the command and its meaning (the README's table)
EXIT_STATUSES: dict[int, str] = {
    EXIT_OK: "success",
    EXIT_NUMERICAL: (
        "numerical failure, reported with what failed, where and when (a scene "
        "or fit with failed cases; a branch that cannot go on or whose time or "
        "memory budget is spent, after writing its points so far)"
    ),
    EXIT_USAGE: (
        "the command or its inputs must change: a bad value (naming the "
        "parameter or setting), a value beyond a limit (e.g. `fit --starts` "
        "above 100, more than 1,000,000 data rows, a request whose memory "
        "estimate exceeds what is available, `branch --stop` beyond 1e15 in "
        "size), a bad or foreign file (naming the file and the column), a path "
        "not writable or empty, an existing output without `--overwrite`, "
        "`sweep --resume` where `--out` holds no sweep"
    ),
    EXIT_ENVIRONMENT: (
        "the environment: the Dask scheduler is unreachable, its workers died "
        "running a task again and again (Dask's `KilledWorker`: out of memory "
        "or killed from outside), out of memory, or no space left on the "
        "device (the line names the file and the room it needs; nothing "
        "half-written is left)"
    ),
    EXIT_INTERNAL: (
        "an internal error, a bug in granpde (please report it; `--debug` shows where)"
    ),
    EXIT_HANGUP: (
        "interrupted by SIGHUP (the terminal closed), like Ctrl-C; an ignored "
        "SIGHUP (`nohup`) stays ignored"
    ),
    EXIT_INTERRUPTED: (
        "interrupted (Ctrl-C), also when Ctrl-C comes after the last line was "
        "printed (the line then says the outputs are complete)"
    ),
    EXIT_BROKEN_PIPE: (
        "the reader of the output went away (a pipe into `head`, which quit): "
        "not an error, no line"
    ),
    EXIT_TERMINATED: (
        "interrupted by SIGTERM (`kill`, `timeout`, a batch scheduler, "
        "systemd), like Ctrl-C"
    ),
}


def exit_table() -> str:
    """:data:`EXIT_STATUSES` as the Markdown table of the README (and of the
    command line's documentation page, which includes it)."""
    rows = ["| status | meaning |", "| --- | --- |"]
    rows += [f"| {status} | {meaning} |" for status, meaning in EXIT_STATUSES.items()]
    return "\n".join(rows) + "\n"


def status_of(err: BaseException) -> tuple[int, str]:
    """The exit status of an error and the word that introduces its line.

    Args:
        err: what ended the command.

    Returns:
        (status, word): :data:`EXIT_NUMERICAL` for a ``NumericalError``,
        128 + the signal for an interruption, :data:`EXIT_ENVIRONMENT` for
        the scheduler, memory and disk, :data:`EXIT_USAGE` for a bad value,
        type or path, else :data:`EXIT_INTERNAL`.
    """
    if isinstance(err, NumericalError):
        return EXIT_NUMERICAL, "numerical failure"
    if isinstance(err, KeyboardInterrupt):
        status = exit_status(err)
        if status == EXIT_INTERRUPTED:
            return status, "interrupted"
        return status, f"interrupted ({signal_name(status - 128)})"
    if isinstance(err, (ExecutorError, MemoryError)) or killed_worker(err):
        return EXIT_ENVIRONMENT, "environment"
    if isinstance(err, OSError) and err.errno in (errno.ENOMEM, errno.ENOSPC):
        return EXIT_ENVIRONMENT, "environment"
    if isinstance(err, (ValueError, TypeError, OverflowError, OSError)):
        return EXIT_USAGE, "error"
    return EXIT_INTERNAL, f"internal error ({type(err).__name__}; --debug shows where)"


def killed_worker(err: BaseException) -> bool:
    """Dask's ``KilledWorker`` (its workers died running a task again and
    again), wherever it was not turned into an ExecutorError: known by its
    class, without importing distributed."""
    kind = type(err)
    return kind.__name__ == "KilledWorker" and kind.__module__.startswith("distributed")


#: the Python keywords in the library's messages, as the command's options
_OPTION_WORDS = re.compile(r"\b(overwrite|resume)=True\b")


def message(err: BaseException) -> str:
    """The error's line, in the command's words (``--overwrite``, not
    ``overwrite=True``)."""
    return _OPTION_WORDS.sub(r"--\1", _error_text(err))


def _error_text(err: BaseException) -> str:
    if killed_worker(err):
        from ..studies.executor import _killed

        return _killed(err)  # one line, not Dask's paragraph
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        if repr(str(err.filename)) in err.strerror:  # granpde's own: it names it
            return err.strerror
        return f"{err.filename}: {err.strerror}"
    text = str(err) or type(err).__name__
    kept = getattr(err, "partial_path", None)
    if kept is not None:
        text += f"; the frames so far are in {kept}"
    return text
