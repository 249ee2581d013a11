"""granpde.cli.options: every parameter and settings field an option of the
commands, exact option names, numbers as the parser reads them (negative
exponents, integral floats), and its errors in one line."""

from __future__ import annotations

import importlib
import re

import pytest
from conftest import (
    error_lines,
    one_line,
    run_process,
)

from granpde import Params, RelaxSettings, SteadySettings
from granpde.cli import main, make_parser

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


def test_help_lists_every_parameter_with_default(capsys):
    with pytest.raises(SystemExit) as info:
        main(["steady", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    defaults = Params().as_dict()
    for name in defaults:
        assert f"--{name}" in text
    assert "default 0.68" in text  # phi_c


@pytest.mark.parametrize(
    ("args", "name", "value"),
    [
        (["branch", "--name", "G", "--stop", "3", "--points", "1e3"], "points", 1000),
        (
            ["branch", "--name", "G", "--stop", "3", "--max_points", "1e3"],
            "max_points",
            1000,
        ),
        (["branch", "--name", "G", "--stop", "3", "--n", "1e3"], "n", 1000),
        (
            ["branch", "--name", "G", "--stop", "3", "--stability_n", "1e3"],
            "stability_n",
            1000,
        ),
        (["stability", "--modes", "1e1"], "modes", 10),
        (["stability", "--modes", "12.0"], "modes", 12),
    ],
)
def test_every_integer_option_takes_integral_floats(args, name, value):
    # branch's and stability's options used type=int: "invalid int value:
    # '1e3'", where relax, steady and fit took it (one parser now)
    got = getattr(make_parser().parse_args(args), name)
    assert got == value and type(got) is int


@pytest.mark.parametrize("text", ["1.5", "1e400", "nan", "x"])
def test_integer_options_refuse_what_is_not_an_integer(capsys, text):
    with pytest.raises(SystemExit) as info:
        make_parser().parse_args(["stability", "--modes", text])
    assert info.value.code == 2
    assert "is not an integer" in capsys.readouterr().err


def test_option_prefixes_are_refused(capsys):
    """--alpha is not --alpha_deg (Python refuses alpha= too)."""
    with pytest.raises(SystemExit) as exit_:
        main(["steady", "--alpha", "80"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments: --alpha 80" in err
    for command in ("run", "sweep", "relax", "fit", "branch"):
        parser = make_parser()._subparsers._group_actions[0].choices[command]
        assert parser.allow_abbrev is False, command


# -- 15. command-line numbers ---------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "name", "value"),
    [
        (["steady", "--Br", "-1.2e1"], "Br", -12.0),
        (["relax", "--dt", "-1e-3"], "dt", -1e-3),
        (["fit", "data.csv", "--free", "Br", "--Br", "-5E+0"], "Br", -5.0),
        (["sensitivity", "--M2", "-.5"], "M2", -0.5),
        (["relax", "--n", "1e3"], "n", 1000),
        (["relax", "--max_steps", "2.0e4"], "max_steps", 20000),
        (["steady", "--max_nodes", "1e5"], "max_nodes", 100000),
        (["sensitivity", "--n", "1e2"], "n", 100),
        (
            ["sweep", "s.toml", "--workers", "2.0", "--max_cases", "1e4"],
            "max_cases",
            10000,
        ),
        (["stress", "--workers", "1e0"], "workers", 1),
    ],
)
def test_cli_numbers_negative_exponents_and_integral_floats(argv, name, value):
    got = getattr(make_parser().parse_args(argv), name)
    assert got == value and type(got) is type(value)


def test_cli_negative_value_reaches_the_check(capsys):
    # --dt -1e-3 used to be "expected one argument"; now the settings refuse it
    assert main(["relax", "--dt", "-1e-3", "--n", "16"]) == 2
    one_line(capsys.readouterr().err, "dt=-0.001", "positive")
    assert main(["steady", "--Br", "-inf"]) == 2
    one_line(capsys.readouterr().err, "Br=-inf", "finite")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["relax", "--n", "1.5"], ["--n", "'1.5' is not an integer"]),
        (["steady", "--max_nodes", "1e400"], ["--max_nodes", "not an integer"]),
        (["sweep", "s.toml", "--workers", "x"], ["--workers"]),
        (["steady", "--Br"], ["--Br", "expected one argument"]),
        (["steady", "--bogus"], ["granpde steady: error:", "--bogus"]),
        (["bogus"], ["invalid choice"]),
        ([], ["required"]),
    ],
)
def test_argparse_errors_are_one_line_exit_2(capsys, argv, words):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    captured = capsys.readouterr()
    assert "usage:" not in captured.err
    one_line(captured.err, "granpde", "error:", *words)


def test_argparse_error_one_line_from_the_command():
    # a process: the program name comes from the interpreter's argv[0]
    # (``python -m granpde``), and argparse exits the interpreter itself
    code, out, err = run_process("relax", "--n", "1.5")
    assert code == 2 and not out
    one_line(err, "granpde relax: error: argument --n", "--help")
