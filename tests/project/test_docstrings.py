"""Every public name has a docstring: the API reference is made from them.

The site (docs/) gives each name of ``granpde.__all__`` its own page through
autosummary; a name without a docstring would get an empty page. The public
methods and properties of the public classes, the fields of the settings and
of ``Params`` (their meaning, shown as the attribute's text) and the CLI's
sub-commands and options (their help) are checked too.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect

import pytest

import granpde
from granpde.cli import make_parser
from granpde.core.params import PARAM_INFO

PUBLIC = [name for name in granpde.__all__ if name != "__version__"]


def _public_members(cls: type):
    """(name, member) for the methods and properties a class defines itself."""
    for name, member in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(member, (staticmethod, classmethod)):
            member = member.__func__
        if inspect.isfunction(member) or isinstance(member, property):
            yield name, member


@pytest.mark.parametrize("name", PUBLIC)
def test_public_name_has_docstring(name):
    obj = getattr(granpde, name)
    doc = inspect.getdoc(obj)
    assert doc and doc.strip(), f"granpde.{name} has no docstring"
    # a class must have its own docstring, not one inherited from a base
    if inspect.isclass(obj):
        assert obj.__doc__ and obj.__doc__.strip(), f"granpde.{name}: no own docstring"


@pytest.mark.parametrize(
    "name", [n for n in PUBLIC if inspect.isclass(getattr(granpde, n))]
)
def test_public_methods_have_docstrings(name):
    cls = getattr(granpde, name)
    missing = [m for m, member in _public_members(cls) if not inspect.getdoc(member)]
    assert not missing, f"granpde.{name}: no docstring on {missing}"


@pytest.mark.parametrize("name", ["SteadySettings", "RelaxSettings"])
def test_settings_fields_have_help(name):
    cls = getattr(granpde, name)
    missing = [f.name for f in dataclasses.fields(cls) if not cls.spec(f.name).help]
    assert not missing, f"granpde.{name}: fields without help {missing}"


def test_params_fields_have_meaning():
    missing = [name for name in granpde.Params.names() if not PARAM_INFO.get(name)]
    assert not missing


def test_cli_commands_and_options_have_help():
    parser = make_parser()
    missing = []
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    commands = {a.dest: a.help for a in sub._choices_actions}
    missing += [f"granpde {c}" for c, text in commands.items() if not text]
    for command, child in sub.choices.items():
        for action in child._actions:
            if action.help is None and not isinstance(action, argparse._HelpAction):
                option = "/".join(action.option_strings) or action.dest
                missing.append(f"granpde {command} {option}")
    assert not missing, f"no help text: {missing}"
