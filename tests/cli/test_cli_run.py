"""granpde.cli.run: ``granpde run``, ``granpde watch`` and ``granpde sweep``.

A scene's ``t_first`` and ``frames_per_decade`` set the frames of a watch,
also in a scene that keeps no trajectory (they were dropped with a warning,
and ``granpde watch`` drew at the defaults 0.01 and 10 per decade); Ctrl-C
between the cases of a scene; a sweep's unreachable or bogus scheduler."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings

import pytest
from conftest import (
    cli_env,
    interrupt_when,
    one_line,
    run_cli,
    write_scene,
)
from helpers import ROOT
from helpers.scenes import GRID_SCENE
from pde.trackers.interrupts import GeometricInterrupts

from granpde.cli import main
from granpde.core.errors import IgnoredOptionWarning
from granpde.plotting import figures as plotting
from granpde.studies.scene import SceneError, load_scene

DOCS = ROOT / "docs"

#: no output needs a trajectory: the run keeps none, a watch draws one
PLAIN = 'solvers = ["relax"]\n[relax]\nn = 16\n'
NO_TRAJECTORY = PLAIN + "t_first = 0.02\nframes_per_decade = 2\n"


@pytest.fixture
def interrupts(monkeypatch) -> list:
    """The interrupts of every ``ProfilePlotTracker`` made."""
    seen = []
    init = plotting.ProfilePlotTracker.__init__

    def record(self, *args, **kwargs):
        init(self, *args, **kwargs)
        seen.append(self.interrupt)

    monkeypatch.setattr(plotting.ProfilePlotTracker, "__init__", record)
    return seen


def _scene(tmp_path, text: str):
    path = tmp_path / "small.toml"
    path.write_text(text)
    return path


def _assert_scene_frames(interrupt) -> None:
    assert isinstance(interrupt, GeometricInterrupts)
    assert interrupt.scale == 0.02  # t_first, not the default 0.01
    assert abs(interrupt.factor - 10**0.5) < 1e-12  # 2 per decade, not 10


def test_watch_without_a_trajectory_output_uses_the_scene_frames(tmp_path, interrupts):
    path = _scene(tmp_path, NO_TRAJECTORY)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IgnoredOptionWarning)  # nothing is ignored
        scene = load_scene(path)
        assert main(["watch", str(path), "--out", str(tmp_path / "w"), "--quiet"]) == 0
    (interrupt,) = interrupts
    _assert_scene_frames(interrupt)
    assert sorted((tmp_path / "w" / "watch").glob("frame_*.png"))
    # the run's own relaxation keeps no trajectory: its settings (and cache
    # key) are those of a scene without the two keys
    assert scene.relax.t_first is None and scene.relax.frames_per_decade is None
    assert scene.relax == load_scene(_scene(tmp_path, PLAIN)).relax
    watched = scene.watch_settings()
    assert (watched.t_first, watched.frames_per_decade) == (0.02, 2.0)
    assert watched.keep_trajectory and watched.n == 16


def test_run_with_watch_uses_the_scene_frames(tmp_path, interrupts):
    path = _scene(tmp_path, NO_TRAJECTORY)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--watch", "--quiet"]) == 0
    (interrupt,) = interrupts
    _assert_scene_frames(interrupt)


def test_with_a_trajectory_output_the_frames_are_the_runs_and_the_watchs(tmp_path):
    text = NO_TRAJECTORY + "[outputs]\nspacetime = true\n"
    scene = load_scene(_scene(tmp_path, text))
    assert (scene.relax.t_first, scene.relax.frames_per_decade) == (0.02, 2.0)
    watched = scene.watch_settings()
    assert (watched.t_first, watched.frames_per_decade) == (0.02, 2.0)


def test_max_frames_without_a_trajectory_is_still_ignored_with_a_warning(tmp_path):
    # a watch draws every frame: max_frames does not apply to it
    path = _scene(tmp_path, NO_TRAJECTORY + "max_frames = 5\n")
    with pytest.warns(IgnoredOptionWarning) as caught:
        scene = load_scene(path)
    (message,) = [str(w.message) for w in caught]
    assert "max_frames" in message
    assert "t_first" not in message and "frames_per_decade" not in message
    assert scene.relax.max_frames is None and scene.watch_settings().max_frames == 200


@pytest.mark.parametrize(
    ("key", "value"), [("t_first", "-1.0"), ("frames_per_decade", "5000.0")]
)
def test_a_bad_watch_frame_value_is_refused_at_load(tmp_path, key, value):
    path = _scene(tmp_path, f'solvers = ["relax"]\n[relax]\n{key} = {value}\n')
    with pytest.raises(SceneError, match=rf"relax\.{key}.*{value}.*out of range"):
        load_scene(path)


def test_watching_in_the_docs_names_the_geometric_frames():
    """docs/scenes.md's "Watching" says when ``granpde watch`` draws a frame:
    at the geometric times of [relax] t_first and frames_per_decade (the two
    tests above run the command and check its tracker's interrupts)."""
    text = (DOCS / "scenes.md").read_text()
    watching = re.search(r"^## Watching\n(.*?)^## ", text, re.S | re.M).group(1)
    words = " ".join(watching.split())
    assert "`t_first`" in words and "`frames_per_decade`" in words
    assert "redrawn every 0.5 s" not in words


SLOW_SCENE = """
name = "slow"
solvers = ["relax"]
[sweep]
G = [2.0, 2.5, 3.0]
[relax]
n = 8192
"""


#: ``granpde ARGS`` whose relaxations announce that they are stepping: a
#: tracker (the test's hook) creates the file named by the first argument at
#: its first call, so a signal sent after that comes while a relaxation runs
ANNOUNCING_CLI = """
import sys
from pathlib import Path
from pde.trackers.base import TrackerBase
import granpde.cli, granpde.studies.runner

sentinel = Path(sys.argv.pop(1))
module = sys.modules["granpde.relaxation.run"]
real = module.relax

class Announce(TrackerBase):
    def handle(self, state, t):
        sentinel.touch()

def relax(*args, trackers=None, **kwargs):
    return real(*args, trackers=[*(trackers or []), Announce(0.01)], **kwargs)

# every module that bound the function (relax's own, case's, ...) gets the hook
for loaded in list(sys.modules.values()):
    if getattr(loaded, "__name__", "").startswith("granpde."):
        for key, value in list(vars(loaded).items()):
            if value is real:
                setattr(loaded, key, relax)
sys.exit(granpde.cli.main(sys.argv[1:]))
"""


def test_ctrl_c_run_exits_130_without_further_cases(tmp_path):
    scene = write_scene(tmp_path / "slow.toml", SLOW_SCENE)
    out, sentinel = tmp_path / "out", tmp_path / "stepping"
    # a process: a real SIGINT between the cases of a scene
    proc = subprocess.Popen(
        [sys.executable, "-c", ANNOUNCING_CLI, str(sentinel)]
        + ["run", str(scene), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(),
    )
    code, stdout, err = interrupt_when(
        proc, sentinel.exists, "the first case's relaxation"
    )
    assert code == 130
    one_line(err, "interrupted")
    cached = list((out / "cache").glob("*.nc")) if (out / "cache").exists() else []
    assert len(cached) < 3  # it stopped: no further cases
    assert (
        not (out / "summary.json").exists()
        or "failed" not in (out / "summary.json").read_text()
    )


@pytest.mark.slow
def test_unreachable_scheduler_exits_3_leaves_no_folder(tmp_path):
    scene = write_scene(tmp_path / "g.toml", GRID_SCENE)
    out = tmp_path / "out"
    # a process: the exit status of a command that cannot reach its scheduler
    code, _, err = run_cli(
        "sweep", str(scene), "--scheduler", "tcp://127.0.0.1:1", "--out", str(out)
    )
    assert code == 3
    one_line(err, "tcp://127.0.0.1:1")
    assert not out.exists()


def test_bogus_scheduler_leaves_no_out_folder(tmp_path, capsys):
    scene = write_scene(tmp_path / "g.toml", GRID_SCENE)
    out = tmp_path / "out"
    assert main(["sweep", str(scene), "--scheduler", "bogus", "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, "bogus")
    assert not out.exists()
