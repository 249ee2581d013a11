"""The ``granpde`` argument parser (:func:`make_parser`), made of the
sub-commands of :mod:`~granpde.cli.solve`, :mod:`~granpde.cli.run`,
:mod:`~granpde.cli.tools` and :mod:`~granpde.cli.analysis`; the docs build
the command line's page from it (``docs/_ext/granpde_docs.py``)."""

from __future__ import annotations

import argparse

from .._version import __version__
from . import analysis, run, solve, tools
from .options import Parser

__all__ = ["make_parser"]


def make_parser() -> argparse.ArgumentParser:
    """The ``granpde`` argument parser."""
    parser = Parser(
        prog="granpde",
        description="Gravity-driven granular flow between inclined plates "
        "(model of Wu, Aubry, Antaki & Massoudi).",
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of an error"
    )
    parser.add_argument("--version", action="version", version=f"granpde {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    solve.add_solver_parsers(sub)  # steady, relax
    run.add_scene_parsers(sub)  # run, watch
    tools.add_study_parsers(sub)  # bench, stress
    run.add_sweep_parser(sub)
    solve.add_compare_parser(sub)
    analysis.add_calibration_parsers(sub)  # sensitivity, fit
    analysis.add_stability_parsers(sub)  # stability, branch
    tools.add_warmup_parser(sub)
    return parser
