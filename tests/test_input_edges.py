"""The edges of input (issue 18, items 5, 11, 14, 15, 16, 17).

One test per defect, named after it: settings from numpy numbers and scenes,
the py-pde solvers that can run, command-line numbers and one-line argparse
errors, scene files with a byte-order mark, deep nesting or too many points,
and the sensitivities where U is identically 0 (alpha_deg = 0).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import one_line, run_cli, run_process, write_scene

import granpde
from granpde import Params, RelaxSettings, SettingsError, SteadySettings
from granpde.cli import main, make_parser
from granpde.settings.specs import pypde_methods
from granpde.studies.scene import MAX_POINTS, SceneError, load_scene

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


def test_bad_solver_options_in_a_scene_name_file_and_key(tmp_path):
    path = write_scene(
        tmp_path / "opts.toml",
        'solvers = ["relax"]\n[relax]\nmethod = "ptc"\nsolver_options = "abc"\n',
    )
    with pytest.raises(SceneError, match=r"opts\.toml: relax\.solver_options"):
        load_scene(path)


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


def test_pypde_method_refused_by_cli_exit_2(capsys):
    assert main(["relax", "--n", "16", "--method", "py-pde:milstein"]) == 2
    one_line(capsys.readouterr().err, "method='py-pde:milstein'", "euler")


@pytest.mark.filterwarnings("ignore:`ExplicitSolver` is deprecated")
def test_every_allowed_pypde_method_builds_its_solver():
    from granpde.relaxation.pde import GranularFlowPDE
    from granpde.relaxation.solvers import make_solver

    names = pypde_methods()
    assert {"euler", "explicit", "runge-kutta", "scipy", "implicit"} <= set(names)
    pde = GranularFlowPDE(Params())
    for name in names:
        settings = RelaxSettings(n=16, method=f"py-pde:{name}")
        assert make_solver(pde, settings) is not None


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_pypde_implicit_step_failure_is_a_relaxation_error():
    # py-pde's ConvergenceError (implicit, crank-nicolson) used to exit 70;
    # the numpy backend spares the test numba's compilation (10 s)
    with pytest.raises(granpde.RelaxationError, match="implicit step") as info:
        granpde.relax(
            n=16,
            method="py-pde:implicit",
            keep_trajectory=False,
            solver_options={"backend": "numpy"},
        )
    assert info.value.reason == "residual stall"
    assert info.value.partial.attrs["status"] == "residual stall"
    # and what to change: dt, the iterations or another method
    text = str(info.value)
    for hint in ("smaller dt", "dt (here 0.001)", "maxiter", "'ros2' or 'ptc'"):
        assert hint in text, hint


@pytest.mark.slow
def test_pypde_implicit_step_failure_exits_1():
    code, _, err = run_cli("relax", "--n", "16", "--method", "py-pde:crank-nicolson")
    assert code == 1
    one_line(err, "numerical failure", "implicit step")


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


def test_scene_with_unknown_solver_option_refused_at_load(tmp_path, capsys):
    path = write_scene(
        tmp_path / "ptc.toml",
        'solvers = ["relax"]\n[relax]\nmethod = "py-pde:euler"\n'
        "solver_options = {foo = 1}\n",
    )
    with pytest.raises(SceneError, match=r"ptc\.toml: relax\.solver_options.*foo"):
        load_scene(path)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    one_line(capsys.readouterr().err, "ptc.toml", "foo")
    assert not (tmp_path / "out").exists()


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


# -- 17 and 11. scene files: BOM, nesting, points -------------------------------------


def test_scene_with_utf8_bom_loads(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbfname = 'bom'\n[params]\nBr = -5\n")
    scene = load_scene(path)
    assert scene.name == "bom" and scene.base.Br == -5.0


def test_deeply_nested_toml_exits_2_naming_the_file(tmp_path, capsys):
    # used to exit 70 with a RecursionError from tomllib
    path = write_scene(tmp_path / "deep.toml", "x = " + "[" * 2000 + "]" * 2000)
    with pytest.raises(SceneError, match=r"deep\.toml: .*nested too deeply"):
        load_scene(path)
    assert main(["run", str(path), "--quiet"]) == 2
    one_line(capsys.readouterr().err, "deep.toml", "nested")


def test_scene_points_capped_before_any_allocation(tmp_path, capsys):
    # points = 1e8 used to reach 8 GB before anything said no
    path = write_scene(tmp_path / "pts.toml", "[steady]\npoints = 100000000\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    msg = str(info.value)
    assert "steady.points" in msg and "100000000" in msg and str(MAX_POINTS) in msg
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    one_line(capsys.readouterr().err, "pts.toml", "100000000")
    assert not (tmp_path / "out").exists()
    ok = write_scene(tmp_path / "ok.toml", f"[steady]\npoints = {MAX_POINTS}\n")
    assert load_scene(ok).points == MAX_POINTS


# -- 16. sensitivity's n and mobility -------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("mobility", 0.0, "positive"),
        ("mobility", -1.0, "positive"),
        ("mobility", math.nan, "positive"),
        ("n", 3, "[4, 1000000]"),
        ("n", 32.5, "an integer"),
        ("n", "64", "an integer"),
    ],
)
def test_sensitivity_checks_n_and_mobility_like_relax_settings(field, value, allowed):
    # mobility=0 used to raise SuperLU's RuntimeError, mobility=-1 was accepted
    with pytest.raises(SettingsError) as info:
        granpde.sensitivity(Params(), "B31", **{field: value})
    assert info.value.name == field
    assert f"sensitivity: {field}=" in str(info.value) and allowed in str(info.value)


def test_sensitivity_takes_numpy_n():
    ds = granpde.sensitivity(Params(), "B31", n=np.int64(16), mobility=np.float32(2))
    assert ds.attrs["n"] == 16


# -- 5. sensitivity where U is identically 0 ------------------------------------------


def test_sensitivity_at_zero_angle_is_finite_and_says_why(monkeypatch, tmp_path):
    import granpde.plotting.figures as plotting

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's divide-by-zero warnings
        ds = granpde.sensitivity(Params(alpha_deg=0.0), n=64)
    assert float(np.abs(ds["U"]).max()) == 0.0
    for name in ds.data_vars:
        assert np.all(np.isfinite(ds[name].values)), name
    nU = ds["dU_dp_normalised"]
    xr.testing.assert_allclose(nU, (ds["scale"] * ds["dU_dp"]).transpose(*nU.dims))
    assert nU.attrs["max_abs_profile"] == 0.0 and "identically 0" in nU.attrs["comment"]
    # only the angle makes it flow: its curve is the panel's content
    peak = np.abs(nU).max("y_face")
    assert float(peak.sel(param="alpha_deg")) > 0
    assert float(peak.drop_sel(param="alpha_deg").max()) == 0.0
    assert "comment" not in ds["dphi_dp_normalised"].attrs
    assert ds["dphi_dp_normalised"].attrs["max_abs_profile"] > 0
    # the figure says the velocity curves are not divided by max|U|
    from matplotlib.figure import Figure

    figures = []

    def savefig(fig, path, *args, **kwargs) -> None:
        figures.append(fig)
        open(path, "wb").close()  # the figure's file, for the atomic write

    monkeypatch.setattr(Figure, "savefig", savefig)
    plotting.plot_sensitivity(ds, tmp_path / "unused.png")
    ax_U, ax_phi = figures[0].axes[:2]
    assert "max" not in ax_U.get_ylabel() and "max" in ax_phi.get_ylabel()
    assert any(np.ptp(line.get_ydata()) > 0 for line in ax_U.get_lines())


def test_sensitivity_cli_zero_angle_no_warnings_no_nan(tmp_path, capsys):
    # in-process: main() shows every warning on stderr, as the command does
    code = main(
        ["sensitivity", "--alpha_deg", "0", "--n", "64", "--out", str(tmp_path)]
    )
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "warning" not in err and "divide" not in err, err
    table = out.split("max|norm. dphi|")[1].split("note:")[0]
    assert "nan" not in table and "inf" not in table, out
    assert "note:" in out and "identically 0" in out
    with xr.open_dataset(Path(tmp_path) / "sensitivity.nc") as ds:
        for name in ds.data_vars:
            assert np.all(np.isfinite(ds[name].values)), name


#: the same wrong value given to every function that takes the quantity
_SAME_BAD_N = [
    ("RelaxSettings", lambda v: RelaxSettings(n=v), "n"),
    ("sensitivity", lambda v: granpde.sensitivity(n=v), "n"),
    ("stability", lambda v: granpde.stability(n=v), "n"),
    ("branch", lambda v: granpde.branch(None, "G", 3.0, stability_n=v), "stability_n"),
    ("branch", lambda v: granpde.branch(None, "G", 3.0, points=v), "points"),
    ("branch", lambda v: granpde.branch(None, "G", 3.0, max_points=v), "max_points"),
    ("stability", lambda v: granpde.stability(modes=v), "modes"),
]


@pytest.mark.parametrize(("owner", "call", "name"), _SAME_BAD_N)
@pytest.mark.parametrize("bad", [None, True, "30", 2.5])
def test_one_wrong_value_is_one_error_everywhere(owner, call, name, bad):
    if bad is None and name in ("n", "stability_n") and owner != "RelaxSettings":
        pytest.skip("None means the default n here (no growth rates: stability_n)")
    # stability(modes=True) gave 1 mode; branch(stability_n=128.0) raised a
    # raw TypeError after the whole branch; fit(free=None) a raw TypeError
    with pytest.raises(granpde.SettingsTypeError) as info:
        call(bad)
    text = str(info.value)
    assert f"{name}={bad!r} is not allowed: must be an integer" in text
    assert text.startswith(f"{owner}: {name}={bad!r} is not allowed: ")


@pytest.mark.parametrize("bad", [True, "30", None, [30.0]])
def test_branch_stop_must_be_a_number(bad):
    # stop=True branched to 1.0 and stop="30" was accepted
    with pytest.raises(
        granpde.SettingsTypeError, match=r"^branch: stop=.* is not allowed"
    ):
        granpde.branch(None, "alpha_deg", bad)


def test_branch_stop_must_lie_in_the_parameters_range():
    # --name k --stop 1e300 gave 16 overflow warnings and exit 0
    with pytest.raises(
        SettingsError,
        match=r"stop=1e\+300 is not allowed: must be a real number in \[0, 1e\+15\] "
        "for k",
    ):
        granpde.branch(None, "k", 1e300)
    with pytest.raises(SettingsError, match=r"in \[0, 90\] for alpha_deg"):
        granpde.branch(None, "alpha_deg", 91.0)


def test_integral_floats_are_integers_for_branch_too():
    ds = granpde.branch(
        None, "alpha_deg", 21.0, stability_n=16.0, points=11.0, max_points=20.0
    )
    assert ds.sizes["y"] == 11 and np.isfinite(ds["growth_rate"]).all()


@pytest.mark.parametrize("bad", [None, 3, {"B31": 1}])
def test_fit_free_must_be_names(bad):
    with pytest.raises(
        granpde.SettingsTypeError,
        match=r"^free=.* is not allowed: must be parameter names",
    ):
        granpde.fit(xr.Dataset(), bad)
