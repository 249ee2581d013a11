"""The options the ``granpde`` sub-commands share, and what they become.

:class:`Parser` (errors in one line, exact option names, ``-1.2e1`` read as a
value); one option per model parameter (:func:`add_param_options`) and per
settings field (:func:`add_settings_options`), named like it; ``--out``,
``--overwrite`` and ``--quiet`` (:func:`add_io_options`); and the parsed
options turned into a :class:`~granpde.Params` (:func:`params_of`) or a
settings object (:func:`settings_of`): options left out keep the defaults of
those objects.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from collections.abc import Sequence
from typing import Any

from ..core.params import PARAM_INFO, Params
from ..settings.relax import RelaxSettings
from .exits import EXIT_USAGE

__all__ = [
    "Parser",
    "integer",
    "add_param_options",
    "add_settings_options",
    "add_io_options",
    "add_n_option",
    "add_count_option",
    "finish_command",
    "params_of",
    "settings_of",
]


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, like every other error
    of the command, and which reads ``-1.2e1`` and ``-inf`` as values."""

    #: argparse (3.11) takes "-1.2e1" or "-1e-3" for an option, as it matches
    #: only plain negative decimals; none of granpde's options looks like this
    _NEGATIVE = re.compile(
        r"^-(\d+(_\d+)*(\.(\d+(_\d+)*)?)?|\.\d+(_\d+)*)([eE][+-]?\d+)?$"
        r"|^-(inf|infinity|nan)$",
        re.IGNORECASE,
    )

    def __init__(self, *args, **kwargs):
        # exact option names only: a prefix (--alpha for --alpha_deg) is refused,
        # as Python refuses alpha= (sub-commands' parsers are of this class too)
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self._NEGATIVE

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but an unknown option names its sub-command."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = getattr(parsed, "command", None)
            prog = f"{self.prog} {command}" if command else self.prog
            self._one_line(prog, f"unrecognized arguments: {' '.join(extras)}")
        return parsed

    def error(self, message: str):
        """One line on stderr, exit status 2 (argparse prints the usage too)."""
        self._one_line(self.prog, message)

    def _one_line(self, prog: str, message: str):
        self.exit(
            EXIT_USAGE,
            f"{prog}: error: {message} ('{prog} --help' lists the options)\n",
        )


def integer(text: str) -> int:
    """An integer option: ``128``, ``1e3`` or ``128.0``, not ``1.5``."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value.is_integer():
        msg = f"{text!r} is not an integer"
        raise argparse.ArgumentTypeError(msg)
    return int(value)


def add_param_options(parser: argparse.ArgumentParser) -> None:
    """One option per model parameter, named like it, its default in the help."""
    group = parser.add_argument_group("model parameters (dimensionless)")
    defaults = Params().as_dict()
    for name, meaning in PARAM_INFO.items():
        group.add_argument(
            f"--{name}",
            type=float,
            default=None,
            metavar="X",
            help=f"{meaning}; default {defaults[name]:g}",
        )


def add_settings_options(parser, cls, skip: Sequence[str] = ()) -> None:
    """One option per field of a settings class, named like the field, with
    the field's help text; the default (None) keeps the class's default.

    Dict-valued fields (``solver_options``) take ``KEY=VALUE`` pairs, pair
    fields (``check_every``) ``X`` or ``X,Y``.
    """
    group = parser.add_argument_group(f"{cls.__name__} (solver settings)")
    for name in cls.names():
        if name in skip:
            continue
        kind, help_text = cls.spec(name).kind, cls.help(name)
        option = f"--{name}"
        if kind is bool:
            group.add_argument(
                option, action=argparse.BooleanOptionalAction, help=help_text
            )
        elif kind is tuple:
            group.add_argument(
                option,
                type=_key_value,
                nargs="+",
                action="extend",
                metavar="KEY=VALUE",
                help=help_text,
            )
        elif kind is object:
            group.add_argument(option, type=_numbers, metavar="X[,Y]", help=help_text)
        else:
            kind = integer if kind is int else kind
            group.add_argument(option, type=kind, metavar="X", help=help_text)


def _key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE``, VALUE read as JSON (numbers, true/false, lists) or else
    as a string: ``adaptive=false``, ``method=BDF``."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        msg = f"{text!r} is not KEY=VALUE"
        raise argparse.ArgumentTypeError(msg)
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


def _numbers(text: str) -> float | tuple[float, ...]:
    """``X`` or ``X,Y``: a number or a pair of numbers."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        msg = f"{text!r} is not a number or a pair X,Y of numbers"
        raise argparse.ArgumentTypeError(msg) from None
    return values[0] if len(values) == 1 else values


def add_io_options(
    parser,
    out_help: str,
    *,
    overwrite=True,
    quiet="no progress bar",
    out_default: str | None = None,
):
    """The --out (default ``out_default``), --overwrite and --quiet options
    most commands share."""
    parser.add_argument("--out", default=out_default, help=out_help)
    if overwrite:
        parser.add_argument(
            "--overwrite", action="store_true", help="replace --out if it exists"
        )
    if quiet:
        parser.add_argument("--quiet", action="store_true", help=quiet)


def add_n_option(parser, help: str | None = None) -> None:
    """``--n`` of the discrete model, with RelaxSettings' help and default
    (or ``help``)."""
    parser.add_argument(
        "--n",
        type=integer,
        default=None,
        metavar="X",
        help=RelaxSettings.help("n") if help is None else help,
    )


def add_count_option(parser, flag: str, default: int, help: str) -> None:
    """An integer option of a command (``--starts``, ``--modes``), read by
    :func:`integer` (``1e3`` is 1000)."""
    parser.add_argument(flag, type=integer, default=default, help=help)


def finish_command(parser, folder: str, func) -> None:
    """The last options of the analysis and study commands (bench, stress,
    sensitivity, fit, stability, branch), ``--out`` with its default folder
    and ``--overwrite``, and the function that runs the command."""
    add_io_options(parser, "output folder", quiet=None, out_default=folder)
    parser.set_defaults(func=func)


def params_of(args: argparse.Namespace) -> Params:
    """The :class:`~granpde.Params` of the parameter options given (the
    others keep their defaults)."""
    changes = {k: getattr(args, k) for k in PARAM_INFO if getattr(args, k) is not None}
    return Params().replace(**changes)


def settings_of(args: argparse.Namespace, cls, **forced):
    """A ``cls`` (a settings class) of the field options given and ``forced``
    (the others keep their defaults)."""
    given = {k: getattr(args, k, None) for k in cls.names()}
    return cls(**{k: v for k, v in given.items() if v is not None}, **forced)
