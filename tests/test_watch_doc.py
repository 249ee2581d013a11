"""docs/scenes.md's "Watching" says when ``granpde watch`` draws a frame."""

from __future__ import annotations

import re
from pathlib import Path

from pde.trackers.interrupts import GeometricInterrupts

from granpde import plotting
from granpde.cli import main

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _watching() -> str:
    text = (DOCS / "scenes.md").read_text()
    return re.search(r"^## Watching\n(.*?)^## ", text, re.S | re.M).group(1)


def test_watch_draws_at_the_geometric_times_the_docs_name(tmp_path, monkeypatch):
    seen = []
    init = plotting.ProfilePlotTracker.__init__

    def record(self, *args, **kwargs):
        init(self, *args, **kwargs)
        seen.append(self.interrupt)

    monkeypatch.setattr(plotting.ProfilePlotTracker, "__init__", record)
    scene = tmp_path / "small.toml"
    # (with a trajectory output; tests/test_watch_frames.py has the scene
    # without one)
    scene.write_text(
        'solvers = ["relax"]\n[relax]\nn = 16\nt_first = 0.02\nframes_per_decade = 2\n'
        "[outputs]\ntrajectories = true\n"
    )
    assert main(["watch", str(scene), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    (interrupt,) = seen
    # the command draws at geometric simulation times from the scene's
    # [relax] t_first and frames_per_decade, not by wall or computation time
    assert isinstance(interrupt, GeometricInterrupts)
    assert interrupt.scale == 0.02
    assert abs(interrupt.factor - 10**0.5) < 1e-12
    words = " ".join(_watching().split())
    assert "`t_first`" in words and "`frames_per_decade`" in words
    assert "redrawn every 0.5 s" not in words
