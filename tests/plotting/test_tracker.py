"""plotting.FrameInterrupts and the live tracker's interrupts given by the user."""

from __future__ import annotations

from pathlib import Path

import pytest
from pde.trackers.interrupts import (
    ConstantInterrupts,
    FixedInterrupts,
    GeometricInterrupts,
)

import granpde
from granpde.plotting import figures as plotting


@pytest.mark.parametrize(
    ("duration", "seconds"), [("2", 2.0), ("0:00:03", 3.0), ("1:30", 90.0), (1, 1.0)]
)
def test_frame_interrupts_take_a_duration_as_py_pde_does(duration, seconds):
    # py-pde's RealtimeInterrupts, which FrameInterrupts extends, takes a
    # string duration; FrameInterrupts failed on it with math.isfinite's
    # "must be real number, not str"
    assert plotting.FrameInterrupts(duration).duration == seconds


@pytest.mark.parametrize("duration", ["abc", "", "-1", "0:00:00"])
def test_frame_interrupts_refuse_a_bad_duration_string_naming_it(duration):
    with pytest.raises(ValueError, match=rf"FrameInterrupts: duration={duration!r}"):
        plotting.FrameInterrupts(duration)


def test_live_tracker_spaces_a_wall_time_string_by_computation():
    # a string is py-pde's spelling of "every so many seconds of wall time":
    # it gets the spacing that leaves a frame's own cost out, like the default
    # (py-pde's RealtimeInterrupts drew at nearly every step with slow frames)
    interrupt = plotting.ProfilePlotTracker(interrupts="2", show=False).interrupt
    assert isinstance(interrupt, plotting.FrameInterrupts)
    assert interrupt.duration == 2.0


@pytest.mark.parametrize(
    ("spec", "kind"),
    [
        (0.5, ConstantInterrupts),
        ([0.1, 1.0], FixedInterrupts),
        ("geometric(0.01, 10)", GeometricInterrupts),
    ],
)
def test_live_tracker_keeps_the_other_interrupt_specifications(spec, kind):
    interrupt = plotting.ProfilePlotTracker(interrupts=spec, show=False).interrupt
    assert type(interrupt) is kind


def test_live_tracker_draws_the_initial_state_first():

    times = []

    class Recording(plotting.ProfilePlotTracker):
        def handle(self, state, t):
            times.append(t)
            super().handle(state, t)

    granpde.relax(n=16, trackers=[Recording(show=False)])
    # the docstring said "first at t = 0.01": py-pde's interrupts start at
    # the start time, and the spacing after it is already adapted
    assert times[0] == 0.0 and len(times) >= 2


# --- moved from test_vocabulary.py ---


def test_profile_plot_tracker_is_not_py_pdes_name():
    from granpde.plotting import tracker as plotting

    assert "LivePlotTracker" not in plotting.__all__
    with pytest.warns(DeprecationWarning, match="use ProfilePlotTracker"):
        old = plotting.LivePlotTracker
    assert old is plotting.ProfilePlotTracker
    with pytest.warns(DeprecationWarning, match="outdir=...\\) is deprecated"):
        tracker = plotting.ProfilePlotTracker(outdir="x", show=False)
    assert tracker.out_dir == Path("x")
