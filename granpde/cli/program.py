"""The process around a command: the folders of its ``--out`` that it
created (removed again, if empty, when it fails), its warnings as one line
each, and its end (:class:`QuietEnd`: the last line out whole, a signal after
it ending the program at once)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from ..core.interrupt import signal_name
from .exits import EXIT_INTERRUPTED, EXIT_OK

__all__ = [
    "check_out_given",
    "folders_to_create",
    "remove_empty",
    "warning_line",
    "QuietEnd",
]


#: the commands whose --out is one file (the others write a folder)
_FILE_OUT = ("steady", "relax")


def check_out_given(args: argparse.Namespace) -> None:
    """An empty ``--out`` is refused by every command alike (``fit --out ''``
    wrote into the working folder, ``steady --out ''`` was refused)."""
    out = getattr(args, "out", None)
    if out is not None and not str(out).strip():
        what = "file" if args.command in _FILE_OUT else "folder"
        msg = f"--out {out!r} is empty: give a {what} name"
        raise ValueError(msg)


def folders_to_create(args: argparse.Namespace) -> list[Path]:
    """The folders of ``--out`` that do not exist yet, deepest first: a
    command that fails removes those it created and left empty (a failed
    ``steady --out a/b/s.nc`` left ``a/b``)."""
    out = getattr(args, "out", None)
    if not out or not str(out).strip():
        return []
    folder = Path(out)
    if args.command in _FILE_OUT:
        folder = folder.parent
    missing = []
    for path in (folder, *folder.parents):
        if path.exists() or path.is_symlink():
            break
        missing.append(path)
    return missing


def remove_empty(folders: Sequence[Path]) -> None:
    """Remove the ``folders`` (deepest first) that exist and are empty."""
    import os

    for path in folders:
        try:
            os.rmdir(path)  # only an empty folder: what a failure wrote stays
        except OSError:
            pass


def warning_line(command: str):
    """A ``warnings.showwarning`` that prints one line, like the errors."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"granpde {command}: warning: {message}", file=sys.stderr)

    return show


class QuietEnd:
    """The command's last line goes out whole, and a Ctrl-C (or SIGTERM,
    SIGHUP) after it ends the process at once and quietly.

    Once the last line is out, a Ctrl-C would otherwise land in whatever runs
    at interpreter exit (atexit, thread shutdown) as "Exception ignored ...
    KeyboardInterrupt" and be lost (exit 0); during the line it would cut it
    short. Now a Ctrl-C while the line is printed waits for it; after a
    success the process exits 130 (143 for SIGTERM, 129 for SIGHUP) with one
    line saying the outputs are complete; after a failure (whose line is
    printed) it keeps its status. The handlers are set as the command
    returns (:meth:`arm`), so no signal finds the default action on the way
    to the last line, and the program then ends here (:func:`os._exit`, after
    the exit handlers) rather than in the interpreter's shut-down, where it
    would find it again.
    Only for the program itself (``argv`` None, in the main thread): a Python
    caller keeps its own SIGINT handler.

    Args:
        command: the sub-command, for the line.
        program: whether ``main`` runs as the ``granpde`` program.
    """

    def __init__(self, command: str, *, program: bool):
        import threading

        self.active = program and threading.current_thread() is threading.main_thread()
        self.command, self.status = command, EXIT_OK
        self.printing, self.pending, self.armed = True, None, False

    @property
    def ok(self) -> bool:
        return self.status == EXIT_OK

    def arm(self) -> None:
        """From now on a signal waits for the last line (called as the
        command returns, still inside :func:`terminate_as_interrupt`, which
        then leaves these handlers in place: no moment with the default
        action, which would kill the process without a word)."""
        if self.active and not self.armed:
            import signal

            from ..core.interrupt import TERMINATING

            signal.signal(signal.SIGINT, self._handler)
            for signum in TERMINATING:
                if signal.getsignal(signum) is not signal.SIG_IGN:  # nohup
                    signal.signal(signum, self._handler)
            self.armed = True

    def __call__(self, status: int) -> QuietEnd:
        """The exit status decided; then ``with`` around the last line."""
        self.status, self.printing = status, True
        return self

    def __enter__(self) -> QuietEnd:
        self.arm()
        return self

    def __exit__(self, *exc) -> None:
        self.printing = False
        if self.pending is not None:
            self._exit(self.pending)
        if self.active and exc[0] is None:
            # the process ends here, not in the interpreter's shut-down: that
            # restores the default action of every signal before it tears
            # down the modules (numba, xarray, Dask: a second or more), and a
            # SIGTERM then killed a finished command without a word, its
            # exit status lost; the exit handlers (atexit) still run, with
            # the handlers above in place
            import atexit

            atexit._run_exitfuncs()
            self._exit(None)

    def _handler(self, signum, frame) -> None:
        if self.printing:
            self.pending = signum  # the line first
        else:
            self._exit(signum)

    def _exit(self, signum: int | None) -> None:
        """End the process: with ``status``, or stopped by ``signum``."""
        import os

        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except (OSError, ValueError, RuntimeError):
            pass
        status = self.status
        if signum is not None and self.ok:  # a success, stopped at its end
            status = 128 + int(signum)  # 128 + signal, one line
            what = "Ctrl-C" if status == EXIT_INTERRUPTED else signal_name(signum)
            word = "interrupted" + ("" if status == EXIT_INTERRUPTED else f" ({what})")
            line = (
                f"granpde {self.command}: {word}: {what} after the command had "
                "finished; its outputs are complete\n"
            )
            os.write(2, line.encode())  # not sys.stderr: it may be mid-write
        os._exit(status)
