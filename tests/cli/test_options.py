"""granpde.cli.options: every settings field an option of the commands, and its
errors."""

from __future__ import annotations

import importlib
import re

import pytest
from conftest import error_lines

from granpde import RelaxSettings, SteadySettings
from granpde.cli import main

# --- moved from test_settings_spec.py ---


@pytest.mark.parametrize(
    ("command", "cls"), [("relax", RelaxSettings), ("steady", SteadySettings)]
)
def test_every_field_has_a_cli_option(command, cls, capsys):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    options = set(re.findall(r"--[a-z_0-9]+", capsys.readouterr().out))
    missing = [n for n in cls.names() if f"--{n}" not in options]
    assert not missing, (command, missing)


@pytest.fixture
def relax_settings(monkeypatch) -> list:
    """The settings ``granpde relax`` hands to :func:`granpde.relax`, recorded;
    the relaxation that runs is a cheap one (8 cells, ptc, final state only)."""
    module = importlib.import_module("granpde.relaxation.run")
    run, given = module.relax, []

    def record(params, settings, **kwargs):
        given.append(settings)
        cheap = RelaxSettings(n=8, method="ptc", keep_trajectory=False)
        return run(params, cheap, **kwargs)

    monkeypatch.setattr(module, "relax", record)
    return given


def test_cli_sets_pairs_key_values_and_ptc_knobs(relax_settings, capsys):
    argv = ["relax", "--method", "py-pde:explicit", "--check_every", "0.01,2"]
    argv += ["--solver_options", "adaptive=true", "tolerance=1e-5", "--quiet"]
    assert main(argv) == 0
    s = relax_settings[-1]
    assert s.method == "py-pde:explicit"
    assert s.check_every == (0.01, 2.0)
    assert s.solver_kwargs == {"adaptive": True, "tolerance": 1e-5}
    argv = ["relax", "--method", "ptc", "--secant", "0", "--no-log_phi", "--quiet"]
    assert main(argv) == 0
    s = relax_settings[-1]
    assert (s.method, s.secant, s.log_phi) == ("ptc", 0.0, False)
    assert "relax (n=256, ptc)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [
        ["relax", "--solver_options", "adaptive"],
        ["relax", "--check_every", "soon"],
        ["relax", "--method", "py-pde:ros2"],
        ["relax", "--stage_tol", "2"],
    ],
)
def test_cli_bad_settings_exit_2_with_one_line(argv, capsys):
    with pytest.raises(SystemExit) as info:
        code = main(argv)
        raise SystemExit(code)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(error_lines(err)) == 1 and argv[1][2:] in err
