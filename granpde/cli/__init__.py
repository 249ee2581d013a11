"""Command line: ``granpde steady | relax | compare | run | watch | sweep |
bench | stress | sensitivity | fit | stability | branch | warmup``.

Every model parameter is an option named exactly like the parameter
(``--B31 1 --alpha_deg 80``), and every solver setting one named like its
field of :class:`~granpde.SteadySettings` / :class:`~granpde.RelaxSettings`
(``--tol``, ``--n``, ``--method``); options left out keep the defaults of those
objects. The exit statuses are :mod:`granpde.cli.exits` (the README's table):
0 success, 1 a numerical failure, 2 the command or its inputs must change, 3
the environment, 70 a bug, 128 + the signal when interrupted. Every non-zero
exit prints one line naming the thing and what is allowed, and no traceback
(``--debug`` shows one).

The parts: :mod:`~granpde.cli.parser` (:func:`make_parser`),
:mod:`~granpde.cli.options` (the shared options), one module per group of
commands (:mod:`~granpde.cli.solve`, :mod:`~granpde.cli.run`,
:mod:`~granpde.cli.analysis`, :mod:`~granpde.cli.tools`),
:mod:`~granpde.cli.program` (the process around a command) and :func:`main`
here.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from collections.abc import Sequence

# Only light modules here and in the parts (these import no numpy, numba,
# py-pde, xarray, scipy, dask or matplotlib), so that ``granpde --help`` and a
# bad option answer at once: measured 0.05-0.1 s over ``python -c pass``
# (best of 5), against 1.5-3.7 s when every module was imported first (and
# 0.15-0.3 s with numpy). Each command imports its modules (and numpy) in its
# function: that is the reason for the imports found there.
from ..core.interrupt import terminate_as_interrupt
from ..io.command import recording_command
from .exits import (
    EXIT_BROKEN_PIPE,
    message,
    status_of,
)

# re-exported (`X as X`): what other code imports from ``granpde.cli``, which
# was one module (the EXIT_ constants, OUT_DIR_RULE, make_parser)
from .exits import EXIT_ENVIRONMENT as EXIT_ENVIRONMENT
from .exits import EXIT_INTERNAL as EXIT_INTERNAL
from .exits import EXIT_INTERRUPTED as EXIT_INTERRUPTED
from .exits import EXIT_NUMERICAL as EXIT_NUMERICAL
from .exits import EXIT_OK as EXIT_OK
from .exits import EXIT_USAGE as EXIT_USAGE
from .parser import make_parser
from .program import (
    QuietEnd,
    check_out_given,
    folders_to_create,
    remove_empty,
    warning_line,
)
from .run import OUT_DIR_RULE as OUT_DIR_RULE
from .tools import announce_compiling

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``granpde`` command; returns the exit status."""
    program = argv is None  # the granpde command, not a call from Python
    argv = sys.argv[1:] if argv is None else list(argv)
    args = make_parser().parse_args(argv)
    start = time.perf_counter()
    created = folders_to_create(args)
    stops = terminate_as_interrupt() if program else contextlib.nullcontext()
    # the program ends in ``end`` (``os._exit`` once its last line is out)
    end = QuietEnd(args.command, program=program)
    try:
        check_out_given(args)
        with stops, warnings.catch_warnings(), recording_command(argv):
            warnings.simplefilter("default")  # show each warning once
            # as Python's own filters do: a developer's diagnostic (an
            # iterator a signal left unclosed), not the user's
            warnings.simplefilter("ignore", ResourceWarning)
            warnings.showwarning = warning_line(args.command)
            announce_compiling(args)
            try:
                code = args.func(args)
            except BaseException:
                remove_empty(created)
                raise
            finally:
                end.arm()
        with end(code):
            print(f"total {time.perf_counter() - start:.2f} s")
            sys.stdout.flush()
    except BrokenPipeError:
        # the reader went away (``granpde ... | head``): not an error of ours
        if program:  # the program's own stdout; a caller's streams stay its own
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        with end(EXIT_BROKEN_PIPE):
            return EXIT_BROKEN_PIPE
    except (Exception, KeyboardInterrupt) as err:
        if getattr(args, "debug", False):
            raise
        status, kind = status_of(err)
        with end(status):
            print(f"granpde {args.command}: {kind}: {message(err)}", file=sys.stderr)
        return status
    return code


if __name__ == "__main__":
    sys.exit(main())
