"""Tests of granpde.plotting: every figure and animation is written and valid."""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest
import xarray as xr
from PIL import Image

import granpde
from granpde.plotting import figures as plotting

PNG_MAGIC = b"\x89PNG"
GIF_MAGIC = b"GIF8"
BR_VALUES = (-10.0, -5.0)
LABELS = [f"Br = {br:g}" for br in BR_VALUES]


def _params() -> list[granpde.Params]:
    return [dataclasses.replace(granpde.Params(), Br=br) for br in BR_VALUES]


@pytest.fixture(scope="module")
def steady_cases() -> xr.Dataset:
    y = np.linspace(-1, 1, 101)
    runs = [granpde.solve_steady(p, y=y)[["U", "phi"]] for p in _params()]
    return xr.concat(runs, dim="case", combine_attrs="drop_conflicts")


@pytest.fixture(scope="module")
def relaxed_runs() -> list[xr.Dataset]:
    return [granpde.relax(p, n=32) for p in _params()]


@pytest.fixture(scope="module")
def relaxed_cases(relaxed_runs) -> xr.Dataset:
    finals = [r[["U", "phi"]].isel(t=-1, drop=True) for r in relaxed_runs]
    return xr.concat(finals, dim="case", combine_attrs="drop_conflicts")


@pytest.fixture(scope="module")
def traj(relaxed_runs) -> xr.Dataset:
    return relaxed_runs[0]


def _magic(path, n: int = 4) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


def _record_saves(monkeypatch: pytest.MonkeyPatch) -> list:
    """Record the figures saved (through matplotlib's ``Figure.savefig``)
    from now on, in order, into the list returned."""
    from matplotlib.figure import Figure

    figures = []
    savefig = Figure.savefig

    def record(fig, *args, **kwargs):
        figures.append(fig)
        return savefig(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return figures


@pytest.fixture
def saved(monkeypatch) -> list:
    """The figures saved (through matplotlib's ``Figure.savefig``), in order."""
    return _record_saves(monkeypatch)


def _drawn(folder, plot, *args, **kwargs) -> tuple:
    """``plot(*args, path=folder / <name>.png, **kwargs)``: (the path it
    returned, the figure it saved)."""
    with pytest.MonkeyPatch.context() as mp:
        figures = _record_saves(mp)
        path = plot(*args, path=folder / f"{plot.__name__}.png", **kwargs)
    return path, figures[-1]


# Figures several tests look at, each saved once (a save is 0.25-0.5 s): what
# the tests read from them (the file, its text chunks, the figure's artists)
# is the same whichever test drew it; none of the tests changes them.
@pytest.fixture(scope="module")
def traj_figures(traj, tmp_path_factory) -> dict:
    """The space-time and residual figures of ``traj``: name -> (path, figure)."""
    folder = tmp_path_factory.mktemp("traj_figures")
    return {
        plot.__name__: _drawn(folder, plot, traj)
        for plot in (plotting.plot_spacetime, plotting.plot_residual)
    }


@pytest.fixture(scope="module")
def steady_profiles(steady_cases, tmp_path_factory) -> tuple:
    """The profiles of ``steady_cases`` with the phi_c line: (path, figure)."""
    folder = tmp_path_factory.mktemp("steady_profiles")
    return _drawn(
        folder, plotting.plot_profiles, steady_cases, labels=LABELS, phi_c=0.68
    )


def _check_png(path, n_axes: int, saved: list) -> None:
    """``path`` is a PNG that opens, from the last saved figure of ``n_axes`` axes."""
    assert _magic(path) == PNG_MAGIC
    with Image.open(path) as im:
        im.verify()
    assert len(saved[-1].axes) == n_axes


def test_has_display_follows_environment(monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert plotting.has_display() is False
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert plotting.has_display() is True


@pytest.mark.parametrize("which", ["both", "steady", "relaxed"])
def test_plot_profiles_writes_png(tmp_path, steady_cases, relaxed_cases, which, saved):
    steady = steady_cases if which != "relaxed" else None
    relaxed = relaxed_cases if which != "steady" else None
    out = plotting.plot_profiles(
        steady,
        relaxed,
        labels=LABELS,
        title="two cases",
        path=tmp_path / "sub" / "profiles.png",
        phi_c=0.68,
    )
    assert out == tmp_path / "sub" / "profiles.png"
    assert out.stat().st_size > 1000
    _check_png(out, 2, saved)
    with Image.open(out) as im:
        assert im.size[0] > im.size[1]  # two panels side by side


def test_plot_profiles_checks_labels(tmp_path, steady_cases):
    with pytest.raises(ValueError, match="label"):
        plotting.plot_profiles(steady_cases, labels=["only one"], path=tmp_path / "a")
    with pytest.raises(ValueError, match="None"):
        plotting.plot_profiles(None, None, labels=[], path=tmp_path / "b.png")


def test_plot_profiles_accepts_trajectory_datasets(tmp_path, relaxed_runs):
    # relax() results combined as they are: the last frame is plotted
    both = xr.concat(relaxed_runs, dim="case", join="outer", combine_attrs="drop")
    out = plotting.plot_profiles(None, both, labels=LABELS, path=tmp_path / "r.png")
    assert _magic(out) == PNG_MAGIC


def test_plot_spacetime_writes_png(traj, traj_figures):
    out, fig = traj_figures["plot_spacetime"]
    assert out.stat().st_size > 1000
    _check_png(out, 4, [fig])  # two images, two colour bars
    # the t = 0 frame is left out: one row of cells per later frame
    mesh = fig.axes[0].collections[0]
    assert mesh.get_array().shape == (traj.sizes["t"] - 1, traj.sizes["y_face"])


def test_plot_residual_writes_png(traj, traj_figures):
    assert "tol" in traj.attrs
    out, fig = traj_figures["plot_residual"]
    assert out.stat().st_size > 1000
    _check_png(out, 1, [fig])
    (ax,) = fig.axes
    assert len(ax.lines) == 2  # the residual and the dashed tolerance
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), traj.residual.values[1:])


def test_plots_need_a_frame_after_t0(tmp_path, traj):
    first = traj.isel(t=[0])
    for plot in (plotting.plot_spacetime, plotting.plot_residual):
        with pytest.raises(ValueError, match="t > 0"):
            plot(first, tmp_path / "x.png")


def test_spacetime_cells_bracket_every_frame_and_position(tmp_path, saved):
    t = np.array([0.0, 0.01, 0.02, 0.5, 30.0])
    y = np.linspace(-1, 1, 5)
    traj = xr.Dataset(
        {
            "U": (("t", "y_face"), np.zeros((t.size, 6))),
            "phi": (("t", "y"), np.ones((t.size, y.size))),
        },
        coords={"t": t, "y": y, "y_face": np.linspace(-1, 1, 6)},
    )
    plotting.plot_spacetime(traj, tmp_path / "spacetime.png")
    # the cells of the phi image (its corners: rows along t, columns along y)
    corners = saved[-1].axes[1].collections[0].get_coordinates()
    e, ey = corners[:, 0, 1], corners[0, :, 0]
    shown = t[1:]  # t = 0 has no place on a log axis
    assert e.size == shown.size + 1
    assert np.all(e > 0) and np.all(np.diff(e) > 0)
    assert np.all((e[:-1] < shown) & (shown < e[1:]))
    np.testing.assert_allclose(ey, [-1, -0.75, -0.25, 0.25, 0.75, 1])


def test_write_animation_gif_has_one_frame_per_time(tmp_path, traj):
    short = traj.isel(t=slice(None, None, 4))  # fewer frames: decoding is slow
    out = plotting.write_animation(short, tmp_path / "relax.gif", fps=20)
    assert _magic(out) == GIF_MAGIC
    frames = []
    with Image.open(out) as im:
        assert im.n_frames == short.sizes["t"]
        assert im.info["duration"] == 50  # ms, 20 frames per second
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=int))
    # the frames are blitted on one background: each shows its own curves,
    # not those of the frames before it. The first U curve (U = 0, a flat
    # line along the bottom of its axes) is gone from the last frame
    blue = np.array([31, 119, 180])  # matplotlib's C0

    def is_blue(frame):
        return np.abs(frame - blue).sum(axis=-1) < 60

    first = is_blue(frames[0])
    assert first.sum() > 300
    assert (first & is_blue(frames[-1])).sum() < 0.2 * first.sum()
    assert all((a != b).any() for a, b in zip(frames, frames[1:], strict=False))
    # the U axis' tick labels stay (to 1 of 255: each frame has its own palette)
    left = (slice(None), slice(0, 60))
    assert all(np.abs(f[left] - frames[0][left]).max() <= 1 for f in frames)


def test_write_animation_rejects_bad_suffix(tmp_path, traj):
    bad = tmp_path / "relax.avi"
    with pytest.raises(ValueError, match=r"relax\.avi.*\.gif"):
        plotting.write_animation(traj, bad)
    assert not bad.exists()


def test_write_animation_mp4_needs_ffmpeg(tmp_path, traj):
    from matplotlib import animation

    if animation.writers.is_available("ffmpeg"):
        pytest.skip("ffmpeg is installed: the error path cannot be exercised")
    with pytest.raises(RuntimeError, match="ffmpeg.*gif"):
        plotting.write_animation(traj, tmp_path / "relax.mp4")


def test_live_plot_tracker_writes_frames(tmp_path, saved):
    outdir = tmp_path / "frames"
    # frames at given simulation times: the default (every 0.5 s of wall time)
    # draws a frame at every step once a frame takes longer than that, as on a
    # loaded machine (210 s instead of 1.5 s for this test under pytest -n 2)
    times = [0.01, 0.1, 1.0, 10.0]
    tracker = plotting.ProfilePlotTracker(out_dir=outdir, interrupts=times, show=False)
    result = granpde.relax(n=32, trackers=[tracker])
    files = sorted(outdir.glob("frame_*.png"))
    assert len(files) == len(times) + 1  # and the final one
    assert files == sorted(tracker.frames)
    assert files[0].name == "frame_0000.png"
    assert all(_magic(f) == PNG_MAGIC for f in files)
    # the final frame shows the final state: the lines hold the last U and phi
    ax_U, ax_phi = saved[-1].axes
    np.testing.assert_allclose(ax_phi.lines[0].get_ydata(), result.phi[-1])
    np.testing.assert_allclose(ax_U.lines[0].get_ydata(), result.U[-1])


def test_live_plot_tracker_plots_every_half_second_of_computation_by_default():
    interrupt = plotting.ProfilePlotTracker(show=False).interrupt
    assert isinstance(interrupt, plotting.FrameInterrupts)
    assert (interrupt.duration, interrupt.dt) == (0.5, 1e-2)


def test_live_plot_tracker_default_show_is_false_without_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert plotting.ProfilePlotTracker().show is False


def _sweep_result(shape: dict[str, list[float]], relaxed: bool = False) -> xr.Dataset:
    """A sweep-shaped Dataset: U and phi (or U_relax, phi_relax) over ``shape``."""
    rng = np.random.default_rng(3)
    dims = list(shape)
    sizes = [len(v) for v in shape.values()]
    U_dim, phi_dim = ("y_face", "y_cell") if relaxed else ("y", "y")
    n = 9
    coords = {d: v for d, v in shape.items()}
    coords[U_dim] = np.linspace(-1, 1, n)
    coords[phi_dim] = np.linspace(-1, 1, n)
    suffix = "_relax" if relaxed else ""
    return xr.Dataset(
        {
            f"U{suffix}": ([*dims, U_dim], rng.uniform(0, 1, [*sizes, n])),
            f"phi{suffix}": ([*dims, phi_dim], rng.uniform(0.3, 0.6, [*sizes, n])),
        },
        coords=coords,
    )


@pytest.mark.parametrize("relaxed", [False, True])
def test_plot_sweep_maps_one_dimension(tmp_path, saved, relaxed):
    ds = _sweep_result({"Br": [-10.0, -5.0, -1.0]}, relaxed)
    out = plotting.plot_sweep_maps(ds, tmp_path / "sweep.png")
    _check_png(out, 2, saved)
    ax_U, ax_phi = saved[-1].axes
    U = ds["U_relax" if relaxed else "U"].values
    phi = ds["phi_relax" if relaxed else "phi"].values
    np.testing.assert_array_equal(ax_U.lines[0].get_ydata(), U.max(axis=1))
    np.testing.assert_array_equal(ax_phi.lines[0].get_ydata(), phi[:, 0])
    assert [t.get_text() for t in ax_U.get_xticklabels()] == ["-10.0", "-5.0", "-1.0"]


def test_plot_sweep_maps_two_dimensions(tmp_path, saved):
    ds = _sweep_result({"Br": [-10.0, -5.0], "N": [0.3, 0.4, 0.5], "G": [1.0, 2.0]})
    out = plotting.plot_sweep_maps(ds, tmp_path / "sweep.png")
    _check_png(out, 4, saved)  # two maps, two colour bars
    image = saved[-1].axes[0].images[0].get_array()
    # N along y, Br along x, G at its first value
    np.testing.assert_array_equal(image, ds.U.isel(G=0).max("y").values.T)


def test_plot_sweep_maps_say_which_slice_they_show(tmp_path, saved):
    """An alpha x G x N sweep maps alpha x G at the first N, and says so (it
    did not); a zipped group's text labels are named as they are."""
    ds = _sweep_result({"alpha_deg": [20.0, 40.0], "G": [1.0, 2.0], "N": [0.2, 0.6]})
    plotting.plot_sweep_maps(ds, tmp_path / "sweep.png")
    title = saved[-1]._suptitle.get_text()
    assert "slice shown: $N = 0.2$ (the first of 0.2, 0.6)" in title, title
    ax = saved[-1].axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == (
        r"$\alpha$ (degrees)",
        "$G$ (dimensionless)",
    )
    ds = _sweep_result(
        {"Br": [-10.0, -5.0], "N": [0.3, 0.4], "B31,B32": ["1,5", "2,6"]}
    )
    plotting.plot_sweep_maps(ds, tmp_path / "zipped.png")
    title = saved[-1]._suptitle.get_text()
    assert "($B_{31}$, $B_{32}$) = (1,5) (the first of (1,5), (2,6))" in title, title


def test_plot_sweep_maps_needs_a_swept_dimension(tmp_path):
    ds = _sweep_result({"Br": [-10.0]}).isel(Br=0)
    with pytest.raises(ValueError, match="swept dimension"):
        plotting.plot_sweep_maps(ds, tmp_path / "sweep.png")


STRESS_LEVELS = {"S": [100.0, 1000.0], "G": [0.5, 2.5, 10.0]}
STRESS_OUTCOMES = ("converged", "node limit", "blow-up")


def test_plot_stress_map_stacks_outcome_shares(tmp_path, saved):
    rows = [
        {"S": 100.0, "G": 0.5, "steady": "converged", "relax": "converged"},
        {"S": 100.0, "G": 2.5, "steady": "node limit", "relax": "converged"},
        {"S": 1000.0, "G": 2.5, "steady": "converged", "relax": "blow-up"},
        {"S": 100.0, "G": 2.5, "steady": "converged", "relax": "converged"},
    ]
    out = plotting.plot_stress_map(
        rows, tmp_path / "stress.png", levels=STRESS_LEVELS, outcomes=STRESS_OUTCOMES
    )
    _check_png(out, 2 * len(STRESS_LEVELS), saved)
    axes = saved[-1].axes  # row by row: steady S, steady G, relax S, relax G
    # steady at S = 100: 2 of 3 converged, 1 node limit; S = 1000: all converged
    heights = [[b.get_height() for b in c] for c in axes[0].containers]
    np.testing.assert_allclose(heights, [[2 / 3, 1.0], [1 / 3, 0.0], [0.0, 0.0]])
    # relax over G: no case at G = 10, so no bar there
    totals = np.sum([[b.get_height() for b in c] for c in axes[3].containers], 0)
    np.testing.assert_allclose(totals, [1.0, 1.0, 0.0])
    legend = saved[-1].legends[0]
    assert [t.get_text() for t in legend.get_texts()] == list(STRESS_OUTCOMES)


def test_plot_stress_map_checks_outcomes(tmp_path):
    outcomes = [f"outcome {i}" for i in range(len(plotting.OUTCOME_COLOURS) + 1)]
    with pytest.raises(ValueError, match="outcomes"):
        plotting.plot_stress_map(
            [], tmp_path / "s.png", levels=STRESS_LEVELS, outcomes=outcomes
        )


def _wp_row(solver, n, time_s, error, series="relax grid", status="converged"):
    return {
        "case": "fig2",
        "series": series,
        "solver": solver,
        "n": n,
        "time_s": time_s,
        "error": error,
        "status": status,
    }


def test_plot_work_precision_draws_each_series(tmp_path, saved):
    rows = [
        _wp_row("solve_bvp", "", 0.01, 1e-9, series="steady"),
        _wp_row("solve_bvp", "", 0.02, 1e-11, series="steady"),
        _wp_row("granpde ros2", 32, 0.003, 1e-3),
        _wp_row("granpde ros2", 64, 0.005, 2.5e-4),
        _wp_row("granpde ros2", 256, 0.02, 1.8e-5, series="relax tolerance"),
        _wp_row("py-pde runge-kutta", 32, 25.0, np.nan, "py-pde", "timeout"),
        {**_wp_row("granpde ros2", 32, 0.004, 1e-3), "case": "fig5"},
    ]
    out = plotting.plot_work_precision(rows, "fig2", tmp_path / "wp.png")
    _check_png(out, 1, saved)
    (ax,) = saved[-1].axes
    curves = {line.get_label(): line for line in ax.lines if line.get_marker() == "o"}
    assert set(curves) == {"solve_bvp", "granpde ros2", "ros2 n=256, tol"}
    np.testing.assert_array_equal(curves["granpde ros2"].get_xdata(), [1e-3, 2.5e-4])
    timeouts = [line for line in ax.lines if line.get_linestyle() == ":"]
    assert [line.get_ydata()[0] for line in timeouts] == [25.0]
    labels = {t.get_text() for t in ax.texts}
    assert {"32", "64"} <= labels  # relaxation points labelled with n
    # the legend beside the axes, not over the "> cap" notes at their left
    assert ax.get_legend() is None and len(saved[-1].legends) == 1
    fig = saved[-1]
    renderer = fig.canvas.get_renderer()
    legend_box = fig.legends[0].get_window_extent(renderer)
    assert legend_box.x0 >= ax.get_window_extent(renderer).x1


def _frames_drawn(interrupt, frame_seconds: float, t_end: float) -> tuple[int, float]:
    """(frames, share of the wall time spent drawing) on a fake clock.

    The computation costs 1 s of wall time per unit of simulation time; a
    frame costs ``frame_seconds``, reported as a tracker does.
    """
    clock = {"now": 0.0}
    import time as time_module

    real = time_module.monotonic
    time_module.monotonic = lambda: clock["now"]
    try:
        t, frames, drawing = 0.0, 0, 0.0
        t_next = interrupt.initialize(0.0)
        while True:
            clock["now"] += t_next - t  # compute up to the interrupt
            t = t_next
            if t > t_end:
                break
            clock["now"] += frame_seconds
            frames, drawing = frames + 1, drawing + frame_seconds
            if isinstance(interrupt, plotting.FrameInterrupts):
                interrupt.handled(frame_seconds)
            t_next = interrupt.next(t)
    finally:
        time_module.monotonic = real
    return frames, drawing / clock["now"]


def test_frame_interrupts_keep_slow_frames_from_taking_over_the_run():
    from pde.trackers.interrupts import RealtimeInterrupts

    # py-pde's spacing counts the frame's own time: slow frames come ever closer
    frames, share = _frames_drawn(RealtimeInterrupts(0.5, dt_initial=1e-2), 2.0, 100.0)
    assert share > 0.95 and frames > 1000
    frames, share = _frames_drawn(
        plotting.FrameInterrupts(0.5, dt_initial=1e-2), 2.0, 100.0
    )
    assert share < 0.55 and frames < 70
    # fast frames: about one per 0.5 s of computation, as before
    frames, share = _frames_drawn(
        plotting.FrameInterrupts(0.5, dt_initial=1e-2), 0.01, 100.0
    )
    assert 150 < frames < 260 and share < 0.05


@pytest.mark.parametrize(
    "bad", [{"duration": 0.0}, {"duration": float("nan")}, {"dt_initial": -1.0}]
)
def test_frame_interrupts_refuse_bad_spacing(bad):
    with pytest.raises(ValueError, match="FrameInterrupts: (duration|dt_initial)="):
        plotting.FrameInterrupts(**bad)


# -- figures say what they show ------------------------------------------------
def test_symbols_of_the_paper():
    assert plotting.symbols("2M1+M2 = 3, alpha_deg = 20") == (
        r"$2M_1 + M_2 = 3$, $\alpha = 20^\circ$"
    )
    assert plotting.symbols("base case and 2M1+M2 = 100 at alpha = 80 deg") == (
        r"base case and $2M_1 + M_2 = 100$ at $\alpha = 80^\circ$"
    )
    assert plotting.symbols("Br = -10, phi_c = 0.68") == r"$B_r = -10$, $\phi_c = 0.68$"
    assert (
        plotting.symbols("the dashed line is phi_c") == r"the dashed line is $\phi_c$"
    )


def test_case_caption_names_what_differs_from_the_base_case():
    p = granpde.Params(alpha_deg=80, M2=94)
    assert (
        plotting.case_caption(p.as_dict()) == r"$2M_1 + M_2 = 100$, $\alpha = 80^\circ$"
    )
    assert plotting.case_caption(granpde.Params().as_dict()) == "base case"
    line = plotting.all_params_line(p.as_dict())
    for name in ("B_{31}", "B_r", r"\phi_c", r"\alpha = 80^\circ", "N = 0.4"):
        assert name in line, name
    assert line.count("$") % 2 == 0 and "$$" not in line  # valid mathtext


def _texts(fig) -> list[str]:
    out = [t.get_text() for t in fig.texts]
    out += [fig._suptitle.get_text()] if fig._suptitle else []
    out += [fig._supxlabel.get_text()] if fig._supxlabel else []
    for ax in fig.axes:
        out += [ax.get_xlabel(), ax.get_ylabel(), ax.get_title()]
        legend = ax.get_legend()
        if legend is not None:
            out += [t.get_text() for t in legend.get_texts()]
    return out


def test_relaxation_figures_name_their_case_axes_and_clocks(traj, traj_figures):
    """Space-time and residual: the case in the title, every parameter in the
    footer, dimensionless axes, time (U) told from pseudo-time (phi), and the
    relaxation's stopping tolerance named as such (it said "steady tol")."""
    case = plotting.case_caption(traj.attrs)
    assert case == "base case"  # Br = -10 is the base case's
    texts = _texts(traj_figures["plot_spacetime"][1])
    assert f"relaxation: {case}" in texts
    assert (
        "time t (dimensionless)" in texts and "pseudo-time t (dimensionless)" in texts
    )
    assert any("N = 0.4" in t for t in texts)
    texts = _texts(traj_figures["plot_residual"][1])
    assert f"residual: {case}" in texts
    assert any(t.startswith("its stopping tolerance tol = ") for t in texts)
    assert not any("steady tol" in t for t in texts)
    assert any("pseudo-time" in t for t in texts)


def test_animation_frames_name_the_clock_and_the_case(tmp_path, traj, monkeypatch):
    """Every frame's title: the case, the clock (time of U, pseudo-time of phi)."""
    from matplotlib.axis import Axis
    from matplotlib.text import Text

    titles, ticks = [], []
    set_text = Text.set_text

    def record(self, s):
        titles.append(str(s))
        return set_text(self, s)

    monkeypatch.setattr(Text, "set_text", record)
    get_ticks = Axis.get_majorticklocs

    def record_ticks(self):
        out = get_ticks(self)
        if self.axis_name == "x":
            ticks.append(len([t for t in out if -1 <= t <= 1]))
        return out

    monkeypatch.setattr(Axis, "get_majorticklocs", record_ticks)
    plotting.write_animation(traj, tmp_path / "a.gif")
    frames = [t for t in titles if t.startswith("relaxation of base case: t = ")]
    assert len(frames) >= traj.sizes["t"], titles[:5]
    assert all("pseudo-time" in t for t in frames)
    assert ticks and max(ticks) <= 6  # 9 labels crowded the frame at 120 dpi


def test_phi_c_label_inside_the_frame(steady_profiles):
    """The phi_c label sits below its line, inside the axes (it was clipped
    at the top edge where phi_c runs along the top of the frame)."""
    _, fig = steady_profiles
    renderer = fig.canvas.get_renderer()
    ax_phi = fig.axes[1]
    (label,) = [t for t in ax_phi.texts if t.get_text() == r"$\phi_c$"]
    box, frame = label.get_window_extent(renderer), ax_phi.get_window_extent(renderer)
    assert frame.y0 <= box.y0 and box.y1 <= frame.y1, (box, frame)
    assert ax_phi.get_xlabel() == "y (dimensionless)"
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == ["$B_r = -10$", "$B_r = -5$"]


# -- the case in the file: PNG text chunks ---------------------------------------------
@pytest.fixture(scope="module")
def analyses() -> dict:
    """Small real results of the analyses whose figures are checked below."""
    p = granpde.Params().replace(alpha_deg=30.0)
    y = np.linspace(-1, 1, 21)
    made = granpde.solve_steady(p.replace(B31=1.3), y=y)
    # 10 % noise: above the model's discretisation error at n = 32 (30/n^2 =
    # 2.9 % of the largest value), which the fit would warn about (at 5 % the
    # estimated noise of U came out at 2.9 %)
    noise = np.random.default_rng(1).normal(0.0, 0.1, (2, y.size))
    U, phi = made.U.values, made.phi.values
    data = xr.Dataset(
        {
            "U": ("y", U + noise[0] * U.max()),
            "phi": ("y", phi * (1.0 + noise[1])),  # relative: stays in [0, 1]
        },
        coords={"y": y},
    )
    return {
        "sensitivity": granpde.sensitivity(p, n=32),
        "fit": granpde.fit(data, "B31", p, n=32),
        "stability": granpde.stability(p, n=32),
        "branch": granpde.branch(p, "alpha_deg", 35.0, stability_n=32),
    }


def _text_chunks(path) -> dict[str, str]:
    with Image.open(path) as im:
        return dict(im.text)


def _assert_names_its_case(path, *, values: dict[str, str], source: str) -> None:
    """The PNG's text chunks: Title, Description with every parameter (and
    ``values``: name -> the value text the case has), Software, Source."""
    chunks = _text_chunks(path)
    assert chunks["Software"] == f"granpde {granpde.__version__}"
    assert chunks["Source"] == source
    assert chunks["Title"] and "$" not in chunks["Title"]  # plain text
    described = chunks["Description"]
    for name in granpde.Params.names():
        assert f"{name} = " in described, (name, described)
    for name, value in values.items():
        assert f"{name} = {value}" in described, (name, described)


def test_every_figure_names_its_case_in_the_file(
    tmp_path, steady_cases, traj_figures, analyses
):
    """Each kind of figure function writes Title, Description (every
    parameter with its value; a sweep's slice), Software and Source."""
    cases = steady_cases.assign_coords(Br=("case", list(BR_VALUES)))  # as run_scene
    plotting.plot_profiles(cases, labels=LABELS, path=tmp_path / "p.png")
    _assert_names_its_case(
        tmp_path / "p.png",
        values={"Br": "-10, -5 (varied)", "N": "0.4"},
        source="granpde.plot_profiles",
    )
    assert "cases: Br = -10; Br = -5" in _text_chunks(tmp_path / "p.png")["Description"]
    for func in ("plot_spacetime", "plot_residual"):
        _assert_names_its_case(
            traj_figures[func][0], values={"N": "0.4"}, source=f"granpde.{func}"
        )
    ds = _sweep_result({"alpha_deg": [20.0, 40.0], "G": [1.0, 2.0], "N": [0.2, 0.6]})
    ds.attrs.update(
        {k: v for k, v in granpde.Params().as_dict().items() if k not in ds.dims}
    )
    plotting.plot_sweep_maps(ds, tmp_path / "sweep.png")
    _assert_names_its_case(
        tmp_path / "sweep.png",
        values={"alpha_deg": "20, 40 (varied)", "N": "0.2, 0.6 (varied)"},
        source="granpde.plot_sweep_maps",
    )
    described = _text_chunks(tmp_path / "sweep.png")["Description"]
    assert "at N = 0.2 (the first of N = 0.2, 0.6)" in described
    plotting.plot_stress_map(
        [{"S": 100.0, "G": 0.5, "steady": "converged", "relax": "converged"}],
        tmp_path / "stress.png",
        levels=STRESS_LEVELS,
        outcomes=STRESS_OUTCOMES,
    )
    _assert_names_its_case(
        tmp_path / "stress.png",
        values={"S": "100", "G": "2.5"},
        source="granpde.plot_stress_map",
    )
    assert (
        "levels: S = 100, 1000; G = 0.5, 2.5, 10"
        in (_text_chunks(tmp_path / "stress.png")["Description"])
    )
    rows = [_wp_row("granpde ros2", 32, 0.003, 1e-3)]
    fig2 = granpde.Params().replace(Br=-5.0)
    plotting.plot_work_precision(rows, "fig2", tmp_path / "wp.png", params=fig2)
    _assert_names_its_case(
        tmp_path / "wp.png", values={"Br": "-5"}, source="granpde.plot_work_precision"
    )
    for func, name, values in [
        ("plot_sensitivity", "sensitivity", {"alpha_deg": "30"}),
        ("plot_fit", "fit", {"alpha_deg": "30"}),
        ("plot_stability", "stability", {"alpha_deg": "30"}),
        ("plot_branch", "branch", {"G": "2.5"}),
    ]:
        getattr(plotting, func)(analyses[name], tmp_path / f"{name}.png")
        _assert_names_its_case(
            tmp_path / f"{name}.png", values=values, source=f"granpde.{func}"
        )
    assert "fitted: B31" in _text_chunks(tmp_path / "fit.png")["Description"]
    assert (
        "branch in alpha_deg from 30 to 35"
        in (_text_chunks(tmp_path / "branch.png")["Description"])
    )


def test_tracker_frames_name_their_case(tmp_path, traj):
    # the frames' text chunks are the point, not their number: a frame at
    # t = 0 and the final one (the default interrupts, a frame every 0.5 s of
    # computation, drew 5 here; they are tested above)
    tracker = plotting.ProfilePlotTracker(
        out_dir=tmp_path,
        show=False,
        params=granpde.Params().replace(N=0.3),
        interrupts=[0.0],
    )
    granpde.relax(granpde.Params().replace(N=0.3), n=16, trackers=[tracker])
    assert tracker.frames
    _assert_names_its_case(
        tracker.frames[0], values={"N": "0.3"}, source="granpde.ProfilePlotTracker"
    )


def test_the_metadata_leave_the_pixels_alone(steady_profiles):
    """The text chunks are all that differs: the pixels are those of a save
    without metadata (matplotlib's own savefig, which lays the figure out
    in a draw of its own: the same pixels as granpde's save, which runs the
    layout engine once)."""
    import io

    path, fig = steady_profiles
    bare = io.BytesIO()
    fig.savefig(bare, dpi=plotting.DPI, format="png")
    with Image.open(path) as im, Image.open(bare) as ref:
        assert ref.text.keys() <= {"Software"}  # matplotlib's own only
        np.testing.assert_array_equal(np.asarray(im), np.asarray(ref))


def test_the_command_line_is_the_source(tmp_path, steady_cases):
    from granpde.io.command import recording_command

    with recording_command(["run", "quickstart"]):
        plotting.plot_profiles(steady_cases, labels=LABELS, path=tmp_path / "p.png")
    assert _text_chunks(tmp_path / "p.png")["Source"] == (
        "granpde run quickstart (granpde.plot_profiles)"
    )


@pytest.fixture
def titles(monkeypatch) -> list:
    """The texts of every Figure.suptitle call, in order."""
    from matplotlib.figure import Figure

    seen: list = []
    real = Figure.suptitle

    def recorded(self, text, **kwargs):
        seen.append(text)
        return real(self, text, **kwargs)

    monkeypatch.setattr(Figure, "suptitle", recorded)
    return seen


@pytest.mark.parametrize(
    ("method", "said"),
    [
        ("collocation", "spectral-element collocation, tol = 1e-10"),
        ("finite-volume", "finite volumes of n = 32 cells"),
    ],
)
def test_sensitivity_figure_names_the_discretisation_differentiated(
    tmp_path, titles, method, said
):
    """The title said "finite volumes of n cells" for the collocation default
    too (n is only its output grid there)."""
    sens = granpde.sensitivity(names=["B31"], n=32, method=method)
    plotting.plot_sensitivity(sens, tmp_path / "s.png")
    assert said in titles[-1]


@pytest.mark.parametrize(
    ("method", "said"),
    [("collocation", "(spectral-element collocation)"), ("finite-volume", "n = 32")],
)
def test_fit_figure_names_its_model(tmp_path, titles, method, said):
    """The fit's title said "(n = 128 cells)" for the collocation model too."""
    from helpers.fit_data import TRUTH, synthetic

    data = synthetic(TRUTH, noise=(3e-4, 0.005), seed=1)
    result = granpde.fit(data, ["B31"], TRUTH, n=32, method=method)
    plotting.plot_fit(result, tmp_path / "f.png")
    assert said in titles[-1]
