"""Settings objects: the one home of solver defaults, validated, frozen."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

import granpde
from granpde import (
    IgnoredOptionWarning,
    RelaxSettings,
    SettingsError,
    SteadySettings,
)
from granpde.settings.fields import FieldSpec


def test_defaults_are_the_documented_ones():
    s = RelaxSettings()
    assert (s.n, s.resolved_method, s.tol, s.rtol, s.atol, s.t_max) == (
        256,
        "ros2",
        1e-8,
        1e-3,
        1e-8,
        1e12,
    )
    assert (s.frames_per_decade, s.t_first, s.max_frames) == (10.0, 1e-2, 200)
    assert s.method is None  # automatic
    assert s.check_every is None and s.solver_options is None  # py-pde only
    assert SteadySettings() == SteadySettings(
        method="collocation", tol=1e-10, max_nodes=200_000
    )
    assert SteadySettings(method="bvp").tol == 1e-7


def test_settings_are_frozen_and_hashable():
    s = RelaxSettings(n=64)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.n = 32
    assert hash(s) == hash(RelaxSettings(n=64))


@pytest.mark.parametrize(
    ("cls", "field", "value", "allowed"),
    [
        (RelaxSettings, "n", 2, "[4, 1000000]"),
        (RelaxSettings, "n", 10**8, "[4, 1000000]"),
        (RelaxSettings, "frames_per_decade", 1e17, "[0.1, 1000]"),
        (RelaxSettings, "frames_per_decade", 0.001, "[0.1, 1000]"),
        (RelaxSettings, "flush_interval", math.nan, ">= 0"),
        (RelaxSettings, "flush_interval", -1.0, ">= 0"),
        (RelaxSettings, "method", "rk4", "'ros2', 'ptc'"),
        (RelaxSettings, "t_max", math.inf, "finite"),
        (SteadySettings, "tol", 2.0, "(0, 1)"),
        (SteadySettings, "max_nodes", 10, "[41"),
        (SteadySettings, "continuation", "yes", "true or false"),
    ],
)
def test_bad_values_name_the_field_the_value_and_what_is_allowed(
    cls, field, value, allowed
):
    with pytest.raises(SettingsError) as info:
        cls(**{field: value})
    msg = str(info.value)
    assert field in msg and repr(value) in msg and allowed in msg
    assert info.value.name == field


def test_unknown_option_is_an_error():
    with pytest.raises(SettingsError, match="speed"):
        RelaxSettings(speed=2)
    with pytest.raises(SettingsError, match="speed"):
        SteadySettings().replace(speed=2)


@pytest.mark.parametrize(
    ("changes", "ignored"),
    [
        ({"method": "py-pde:explicit", "rtol": 1e-4}, "rtol"),
        ({"method": "ros2", "secant": 0.2}, "secant"),
        ({"check_every": 0.5}, "check_every"),
        ({"method": "py-pde:explicit", "max_steps": 10}, "max_steps"),
        ({"keep_trajectory": False, "max_frames": 5}, "max_frames"),
    ],
)
def test_options_that_do_not_apply_warn_and_are_dropped(changes, ignored):
    with pytest.warns(IgnoredOptionWarning, match=ignored) as caught:
        s = RelaxSettings(**changes)
    assert getattr(s, ignored) is None
    assert caught[0].filename == __file__  # points at the caller's line


def test_replace_rederives_method_defaults():
    # no warning: rtol was carried, not given
    euler = RelaxSettings().replace(method="py-pde:explicit")
    assert euler.rtol is None and euler.atol is None
    assert euler.replace(method="ros2").rtol == 1e-3
    tight = RelaxSettings(rtol=1e-5)
    assert tight.replace(n=64).rtol == 1e-5  # explicit values are kept


def test_solver_options_may_not_smuggle_settings_fields():
    # an rtol given in solver_options used to be overwritten silently; now
    # granpde's solvers take no solver_options at all (every knob is a field)
    with pytest.warns(IgnoredOptionWarning, match="solver_options"):
        s = RelaxSettings(solver_options={"rtol": 1e-6})
    assert s.rtol == 1e-3 and s.solver_options is None
    with pytest.raises(ValueError, match="bogus"):
        granpde.relax(n=16, method="py-pde:euler", solver_options={"bogus": 1})


def test_relax_rejects_ignored_solver_options_instead_of_overwriting():
    # an option given to a method that does not use it used to vanish
    # silently; now it is named
    with pytest.warns(IgnoredOptionWarning, match="check_every"):
        ds = granpde.relax(n=16, method="ptc", check_every=0.5, keep_trajectory=False)
    assert "check_every" not in ds.attrs and ds.attrs["method"] == "ptc"


def test_settings_as_attrs_and_dict_round_trip():
    s = RelaxSettings(n=64, method="py-pde:explicit", solver_options={"adaptive": True})
    assert s.solver_kwargs == {"adaptive": True}
    again = RelaxSettings(**{k: v for k, v in s.as_dict().items() if v is not None})
    assert again == s
    attrs = s.attrs()
    assert all(v is not None and not isinstance(v, bool) for v in attrs.values())


@pytest.mark.parametrize(
    ("cls", "name", "allowed"),
    [
        (RelaxSettings, "n", "an integer in [4, 1000000]"),
        (RelaxSettings, "tol", "a real number, in (0, 1)"),
        (RelaxSettings, "mobility", "a real number, positive and finite"),
        (RelaxSettings, "keep_trajectory", "true or false"),
        (SteadySettings, "continuation", "true or false"),
        (SteadySettings, "max_nodes", "an integer, in [41, 1e7]"),
    ],
)
def test_none_is_refused_where_it_does_not_mean_the_default(cls, name, allowed):
    # RelaxSettings(n=None), tol=None and mobility=None were accepted and
    # failed later in numba; SteadySettings(continuation=None) turned
    # continuation off in silence
    with pytest.raises(granpde.SettingsTypeError) as info:
        cls(**{name: None})
    assert isinstance(info.value, TypeError) and isinstance(info.value, SettingsError)
    assert str(info.value) == (
        f"{cls.__name__}: {name}=None is not allowed: must be {allowed}"
    )


def test_none_still_means_the_default_where_the_default_depends_on_the_method():
    assert SteadySettings(tol=None).tol == SteadySettings.TOL["collocation"]
    assert SteadySettings(method="bvp", tol=None).tol == SteadySettings.TOL["bvp"]
    assert RelaxSettings(method=None).resolved_method == "ros2"
    assert RelaxSettings(method="ptc", secant=None).secant == 0.5


# --- moved from test_input_edges.py ---
# -- 14. settings from numpy numbers -------------------------------------------------


@pytest.mark.parametrize(
    ("cls", "field", "value", "expected"),
    [
        (RelaxSettings, "n", np.int64(128), 128),
        (RelaxSettings, "n", np.float64(128.0), 128),
        (RelaxSettings, "tol", np.float32(1e-8), float(np.float32(1e-8))),
        (RelaxSettings, "max_frames", np.int32(50), 50),
        (RelaxSettings, "keep_trajectory", np.bool_(False), False),
        (SteadySettings, "max_nodes", np.int64(1000), 1000),
        (SteadySettings, "continuation", np.bool_(True), True),
        (SteadySettings, "tol", np.float64(1e-6), 1e-6),
    ],
)
def test_settings_accept_numpy_numbers_as_params_does(cls, field, value, expected):
    s = cls(**{field: value})
    got = getattr(s, field)
    assert got == expected
    assert type(got) is type(expected)  # plain Python: JSON cache keys, attrs


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("n", np.float64(128.5), "an integer"),
        ("n", np.bool_(True), "an integer"),
        ("max_steps", 1e20, "1e9"),
        ("max_steps", 10**10, "1e9"),
        ("keep_trajectory", np.int64(1), "true or false"),
    ],
)
def test_settings_integral_only_where_an_int_is_required(field, value, allowed):
    with pytest.raises(SettingsError) as info:
        RelaxSettings(**{field: value})
    assert info.value.name == field and allowed in str(info.value)


@pytest.mark.parametrize("options", ["abc", [1, 2], 5, [("a", 1, 2)], {1: 2}])
def test_bad_solver_options_name_the_field(options):
    # used to be "not enough values to unpack" or a bare TypeError
    with pytest.raises(SettingsError) as info:
        RelaxSettings(method="ptc", solver_options=options)
    assert info.value.name == "solver_options"
    assert "solver_options" in str(info.value) and "pairs" in str(info.value)


def test_steady_settings_unknown_field_is_a_settings_error():
    with pytest.raises(SettingsError, match="foo") as info:
        SteadySettings(foo=1)
    assert "tol, max_nodes, continuation" in str(info.value)


@pytest.mark.parametrize(
    "name",
    ["milstein", "_CompiledSolverBase", "AdaptiveSolverBase", "explicit_mpi", "ros2"],
)
def test_pypde_methods_that_cannot_run_refused_at_validation(name):
    with pytest.raises(SettingsError) as info:
        RelaxSettings(method=f"py-pde:{name}")
    assert info.value.name == "method"
    assert "runge-kutta" in str(info.value)  # the list of those that run
    if name in ("milstein", "explicit_mpi"):
        assert f"({name} is for " in str(info.value)  # and why not this one


def test_solver_options_unknown_to_the_solver_refused_at_construction():
    with pytest.raises(SettingsError, match="foo") as info:
        RelaxSettings(method="py-pde:euler", solver_options={"foo": 1})
    assert "adaptive" in str(info.value)  # names the options that exist
    # the solver's own options pass
    assert RelaxSettings(method="py-pde:euler", solver_options={"adaptive": True})
    # granpde's solvers take settings fields only (the ptc knobs are fields)
    with pytest.warns(granpde.IgnoredOptionWarning, match="solver_options"):
        s = RelaxSettings(method="ptc", solver_options={"secant": 0.0})
    assert s.solver_options is None
    assert RelaxSettings(method="ptc", secant=0.0).secant == 0.0


def test_documented_scipy_method_option_is_accepted():
    # docs/scenes.md's example {method = "BDF"} for "py-pde:scipy" was refused
    # as a clash with the settings field "method", which py-pde never receives
    s = RelaxSettings(method="py-pde:scipy", solver_options={"method": "BDF"})
    assert s.solver_kwargs == {"method": "BDF"}


# --- moved from test_settings_spec.py ---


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


def test_the_old_specs_module_still_gives_every_name_from_its_home():
    """``granpde.settings.specs``, the old single module (the tests import
    from the defining modules), gives the same objects as they do."""
    import granpde.settings.specs as old
    from granpde.core import errors
    from granpde.settings import fields, pypde, relax, steady

    homes = (errors, fields, pypde, relax, steady)
    names = [n for n in vars(old) if not n.startswith("__") and n != "annotations"]
    assert {"RelaxSettings", "SteadySettings", "FieldSpec", "MAX_STEPS"} <= set(names)
    for name in names:
        assert [h for h in homes if getattr(h, name, None) is getattr(old, name)], name


@pytest.mark.parametrize("field", ["fallback_solves", "continuation_steps"])
@pytest.mark.parametrize(
    ("value", "allowed"),
    [(0, "in [1, 100000]"), (-3, "in [1, 100000]"), (2.5, "an integer")],
)
def test_steady_budgets_are_validated(field, value, allowed):
    """The steady solver's budgets in solves: positive integers (issue 28)."""
    with pytest.raises(SettingsError) as info:
        SteadySettings(**{field: value})
    assert info.value.name == field and allowed in str(info.value)


def test_steady_budgets_have_their_documented_defaults_and_are_collocation_only():
    s = SteadySettings()
    assert (s.fallback_solves, s.continuation_steps, s.fallback_time) == (
        40,
        120,
        120.0,
    )
    assert SteadySettings(fallback_solves=7).fallback_solves == 7
    for field in ("fallback_solves", "continuation_steps"):
        with pytest.warns(IgnoredOptionWarning, match=field):
            SteadySettings(method="bvp", **{field: 7})
