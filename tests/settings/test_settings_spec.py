"""Settings as the one home of every knob: field specs, no hidden state, the
solvers' and studies' defaults taken from the settings, every field on the
command line (issue 17, item 1)."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re
import warnings

import pytest
from conftest import error_lines
from helpers import ROOT

import granpde
from granpde import IgnoredOptionWarning, Params, RelaxSettings, SteadySettings
from granpde.cli import main
from granpde.relaxation.pde import GranularFlowPDE
from granpde.relaxation.solver_base import CompiledSolverBase
from granpde.relaxation.solvers import BandedRosenbrockSolver, PseudoTransientSolver
from granpde.relaxation.trackers import TrajectoryTracker
from granpde.settings.specs import FieldSpec, SettingsError

#: settings built in different ways, some of them equal
VARIANTS = [
    RelaxSettings(n=64),
    RelaxSettings(n=64, method="ros2"),
    RelaxSettings(n=64, method="ptc"),
    RelaxSettings(n=64, rtol=1e-3),
    RelaxSettings(n=64, method="ros2", keep_trajectory=True),
    RelaxSettings(n=64).replace(method="ptc").replace(method="ros2"),
    RelaxSettings(n=64, keep_trajectory=False).replace(keep_trajectory=True),
]
CHANGES = [
    {"keep_trajectory": False},
    {"method": "ptc"},
    {"method": "py-pde:euler"},
    {"n": 32},
]


@pytest.mark.parametrize("changes", CHANGES)
def test_equal_settings_replace_alike(changes):
    # RelaxSettings(n=64) == RelaxSettings(n=64, method="ros2") used to be
    # True, yet replace(keep_trajectory=False) gave ptc for one, ros2 for the other
    with warnings.catch_warnings():
        warnings.simplefilter("error", IgnoredOptionWarning)
        for a in VARIANTS:
            for b in VARIANTS:
                if a == b:
                    assert a.replace(**changes) == b.replace(**changes), (a, b)
    assert RelaxSettings(n=64) != RelaxSettings(n=64, method="ros2")
    assert "_explicit" not in vars(RelaxSettings(n=64))


def test_automatic_method_is_stored_and_resolved():
    auto = RelaxSettings(n=64)
    assert auto.method is None and auto.resolved_method == "ros2"
    final = auto.replace(keep_trajectory=False)
    assert final.method is None and final.resolved_method == "ptc"
    pinned = RelaxSettings(n=64, method="ros2").replace(keep_trajectory=False)
    assert pinned.resolved_method == "ros2"
    # the file records the method that ran; as_dict round-trips the choice
    assert final.attrs()["method"] == "ptc"
    assert RelaxSettings(**final.as_dict()) == final


def test_carried_values_that_stop_applying_are_dropped_without_warning():
    framed = RelaxSettings(max_frames=50)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IgnoredOptionWarning)
        final = framed.replace(keep_trajectory=False)
    assert final.max_frames is None
    assert final.replace(keep_trajectory=True).max_frames == 200  # re-derived
    with pytest.warns(IgnoredOptionWarning, match="max_frames"):
        framed.replace(keep_trajectory=False, max_frames=5)  # given: named


@pytest.mark.parametrize("cls", [RelaxSettings, SteadySettings])
def test_every_field_is_declared_once_and_documented(cls):
    doc = " ".join(cls.__doc__.split())
    for f in dataclasses.fields(cls):
        assert isinstance(f.metadata["spec"], FieldSpec)
        # the docstring's field list is generated: help, default, where it applies
        assert f"{f.name}: {cls.help(f.name)}." in doc, f.name
    assert "default 0.001 (ros2 and ptc only)" in RelaxSettings.help("rtol")
    assert "(ptc only)" in RelaxSettings.help("ptc_budget")


def test_method_dependent_defaults_come_from_the_specs():
    for method in ("ros2", "ptc", "py-pde:euler"):
        for keep in (True, False):
            s = RelaxSettings(method=method, keep_trajectory=keep)
            for name in s.names():
                spec = RelaxSettings.spec(name)
                if spec.conditional:
                    expected = spec.default if s.applies(name) else None
                    assert getattr(s, name) == expected, (method, keep, name)


@pytest.mark.parametrize("cls", [RelaxSettings, SteadySettings])
def test_one_error_class_for_unknown_fields(cls):
    # SteadySettings(tolx=1) used to raise TypeError
    for make in (lambda: cls(tolx=1), lambda: cls().replace(tolx=1)):
        with pytest.raises(SettingsError, match="tolx"):
            make()
    with pytest.raises(SettingsError, match="tolx"):
        cls.spec("tolx")


def test_pypde_name_means_pypdes_own_solver():
    # granpde's ros2 is registered with py-pde by name, but "py-pde:ros2" used
    # to run it through py-pde's registry
    for name in ("ros2", "ptc"):
        with pytest.raises(SettingsError, match="granpde's own") as info:
            RelaxSettings(method=f"py-pde:{name}")
        assert info.value.name == "method"


def test_solvers_and_trackers_have_no_defaults_of_their_own():
    for cls in (CompiledSolverBase, BandedRosenbrockSolver, PseudoTransientSolver):
        params = list(inspect.signature(cls.__init__).parameters)
        assert params == ["self", "pde", "settings"], cls
    tracker = inspect.signature(TrajectoryTracker.__init__).parameters
    for name in ("max_frames", "flush_interval"):
        assert tracker[name].default is inspect.Parameter.empty
    for fn in (granpde.sensitivity, granpde.fit):
        sig = inspect.signature(fn).parameters
        assert sig["n"].default is None and sig["mobility"].default is None
        assert sig["settings"].default is None


def test_solver_takes_every_number_from_its_settings():
    eq = GranularFlowPDE(Params())
    s = RelaxSettings(method="ptc", tol=1e-7, dt_min=1e-12, dt_max=1e6, secant=0.25)
    solver = PseudoTransientSolver(eq, s)
    assert (solver.steady_tol, solver.dt_min, solver.dt_max) == (1e-7, 1e-12, 1e6)
    assert solver.secant == 0.25 and solver.max_steps == s.max_steps
    with pytest.raises(ValueError, match="'ros2'"):
        BandedRosenbrockSolver(eq, s)
    with pytest.raises(TypeError, match="RelaxSettings"):
        BandedRosenbrockSolver(eq, {"rtol": 1e-3})


def test_ptc_fallback_uses_the_settings_tolerances():
    # the fallback to ROS2 used to run with rtol 1e-3, atol 1e-8 and dt 1e-3
    # whatever the settings said
    p = Params()
    common = {"n": 32, "keep_trajectory": False, "rtol": 1e-5, "dt": 1e-4}
    ros2 = granpde.relax(p, method="ros2", progress=False, **common)
    ptc = granpde.relax(p, method="ptc", ptc_budget=3, progress=False, **common)
    assert ptc.attrs["ptc_fallback"] == 1
    used = ptc.attrs["steps"] + ptc.attrs["rejected_steps"]
    assert used == 3 + ros2.attrs["steps"] + ros2.attrs["rejected_steps"]
    assert ptc.attrs["rtol"] == 1e-5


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


def test_sensitivity_takes_relax_settings():
    p = Params()
    by_settings = granpde.sensitivity(p, ["B31"], RelaxSettings(n=32))
    by_keyword = granpde.sensitivity(p, ["B31"], n=32)
    assert by_settings.sizes["y"] == 32
    assert (by_settings["dU_dp"] == by_keyword["dU_dp"]).all()
    override = granpde.sensitivity(p, ["B31"], RelaxSettings(n=64), n=32)
    assert override.sizes["y"] == 32
    with pytest.raises(SettingsError, match="sensitivity: n=2"):
        granpde.sensitivity(p, ["B31"], RelaxSettings(n=32), n=2)
    with pytest.raises(TypeError, match="RelaxSettings"):
        granpde.sensitivity(p, ["B31"], {"n": 32})


def test_fit_checks_its_settings_before_reading_data(tmp_path):
    missing = tmp_path / "none.nc"
    with pytest.raises(TypeError, match="RelaxSettings"):
        granpde.fit(missing, "B31", settings={"n": 32})
    with pytest.raises(SettingsError, match="fit: mobility"):
        granpde.fit(missing, "B31", settings=RelaxSettings(n=32), mobility=-1.0)


def test_the_scene_docs_name_every_field():
    # docs/scenes.md's tables are the one hand-written list of the fields: they
    # may not fall behind the specs
    text = (ROOT / "docs" / "scenes.md").read_text()
    for cls, heading in ((SteadySettings, "[steady]"), (RelaxSettings, "[relax]")):
        section = text.split(f"### `{heading}`")[1].split("\n### ")[0]
        missing = [
            name
            for name in cls.names()
            if name != "keep_trajectory" and f"`{name}`" not in section
        ]
        assert not missing, (heading, missing)
