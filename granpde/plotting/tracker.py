"""The live figure of a running relaxation: :class:`ProfilePlotTracker`, a
py-pde tracker that draws (and saves) the profiles as they relax, and
:class:`FrameInterrupts`, its frames spaced by computation time.

Only :class:`ProfilePlotTracker` with ``show=True`` uses pyplot.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pde.tools.parse_duration import parse_duration
from pde.trackers.base import TrackerBase
from pde.trackers.interrupts import RealtimeInterrupts

from ..core.deprecation import renamed_keyword
from .backend import _interactive_backend, _new_figure, _save, has_display
from .labels import U_LABEL, Y_LABEL, case_description, footer

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FrameInterrupts", "ProfilePlotTracker"]


def _seconds(duration: float | str) -> float:
    """``duration`` in seconds, read as py-pde's RealtimeInterrupts reads it
    (NaN where it is not a duration, for the caller's message)."""
    try:
        return float(duration)
    except (TypeError, ValueError):
        pass
    try:
        return parse_duration(str(duration)).total_seconds()
    except ValueError:
        return math.nan


class FrameInterrupts(RealtimeInterrupts):
    """Interrupts about ``duration`` seconds of computation apart.

    py-pde's :class:`~pde.trackers.interrupts.RealtimeInterrupts` spaces
    interrupts by wall time including the time the tracker itself spends; once
    a frame takes longer than ``duration`` (a slow disk, a loaded machine) it
    shrinks its step to the floor and draws a frame at nearly every step: a
    32-cell relaxation took 210 s instead of 1.5 s that way. Here the time the
    tracker reports through :meth:`handled` is left out of the spacing, and
    the spacing grows to at least the last frame's cost, so drawing takes at
    most about half of a run.

    Attributes:
        duration: the computation time between frames [s].
    """

    def __init__(self, duration: float | str = 0.5, dt_initial: float = 0.01):
        """Set the spacing.

        Args:
            duration: seconds of computation between frames (positive), or a
                duration as py-pde parses it (``"2"``, ``"0:00:30"``).
            dt_initial: the spacing in simulation time the adaptation
                starts from (positive); the first interrupt is at the
                start time, and each spacing after it is adapted.
        """
        seconds = _seconds(duration)
        if not (math.isfinite(seconds) and seconds > 0):
            msg = (
                f"FrameInterrupts: duration={duration!r} must be a positive "
                "number of seconds or a duration such as '0:00:30'"
            )
            raise ValueError(msg)
        if not (math.isfinite(dt_initial) and dt_initial > 0):
            msg = (
                f"FrameInterrupts: dt_initial={dt_initial!r} must be a positive number"
            )
            raise ValueError(msg)
        super().__init__(seconds, dt_initial=dt_initial)
        self._target = self.duration
        self._spent = 0.0

    def handled(self, seconds: float) -> None:
        """Report that the tracker spent ``seconds`` on the last frame."""
        self._spent += max(0.0, seconds)
        self._target = max(self.duration, seconds)

    def next(self, t: float) -> float:
        """The next simulation time to interrupt at."""
        if self._last_time is not None:
            # the frame's own cost does not count as computation time
            self._last_time += self._spent
        self._spent = 0.0
        duration, self.duration = self.duration, self._target
        try:
            return super().next(t)
        finally:
            self.duration = duration


class ProfilePlotTracker(TrackerBase):
    """A py-pde tracker that plots U(y) and phi(y) while a relaxation runs.

    Pass it to :func:`granpde.relax` as ``trackers=[ProfilePlotTracker(...)]``.
    With ``show`` it draws into a pyplot window; with ``out_dir`` it writes
    numbered PNG frames ``frame_0000.png``, ... (and a final one when the run
    ends). Their paths are collected in :attr:`frames`.

    It was called ``LivePlotTracker``, which is py-pde's name for a tracker with
    another signature (``pde.trackers.LivePlotTracker`` plots a field); that
    name is a deprecated alias.

    Attributes:
        out_dir: folder of the PNG frames, or None.
        show: whether a pyplot window is updated.
        frames: the frame files written so far.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike | None = None,
        interrupts: Any = None,
        show: bool | None = None,
        *,
        outdir: str | os.PathLike | None = None,
        case: str = "",
        params: Any = None,
    ):
        """Set up the tracker (the figure is made in :meth:`initialize`).

        Args:
            out_dir: folder for PNG frames (created when the first is written).
            interrupts: when to plot, any py-pde interrupt specification
                (default: :class:`FrameInterrupts`, the initial state, then
                every 0.5 s of computation); a duration string such as
                ``"2"`` is :class:`FrameInterrupts` of that duration too.
            show: update a window on screen (default: when a display is
                available and matplotlib's backend is interactive).
            outdir: deprecated name of ``out_dir``.
            case: the case in words, for the frames' title (e.g.
                :func:`case_caption` of the parameters).
            params: the case's :class:`~granpde.core.params.Params`, for the
                frames' metadata (every parameter; else ``case`` is given).
        """
        out_dir = renamed_keyword(
            "ProfilePlotTracker", "outdir", outdir, "out_dir", out_dir
        )
        self.case = case
        self.description = case_description(params) if params is not None else case
        if interrupts is None:
            interrupts = FrameInterrupts(0.5, dt_initial=1e-2)
        elif isinstance(interrupts, str) and not interrupts.startswith("geometric"):
            # py-pde reads such a string as wall time between frames, frames
            # included (RealtimeInterrupts): spaced by computation instead
            interrupts = FrameInterrupts(interrupts, dt_initial=1e-2)
        super().__init__(interrupts=interrupts)
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.show = (
            (has_display() and _interactive_backend()) if show is None else bool(show)
        )
        self.frames: list[Path] = []
        self._fig: Figure | None = None
        self._state = None
        self._t = math.nan

    def _heading(self, t: float) -> str:
        what = f"relaxation of {self.case}: " if self.case else ""
        return f"{what}t = {t:.4g} (time of U, pseudo-time of $\\phi$)"

    @staticmethod
    def _profiles(state) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(y_face, U at all faces, y at cell centres, phi) from a py-pde state."""
        phi = np.array(state.data[0], dtype=float)
        n = phi.size
        y_c = -1.0 + (np.arange(n) + 0.5) * 2.0 / n
        y_f = -1.0 + np.arange(n + 1) * 2.0 / n
        U = np.append(np.asarray(state.data[1], dtype=float), 0.0)  # top plate
        return y_f, U, y_c, phi

    def initialize(self, state, info: dict | None = None) -> float:
        """Make the figure for ``state``.

        Args:
            state: the py-pde FieldCollection (phi at cell centres, U at the
                lower cell faces).
            info: extra information from the simulation.

        Returns:
            The first time the tracker wants to handle the state.
        """
        if self.show:
            import matplotlib

            if not has_display():
                matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            plt.ion()
            fig, _ = plt.subplots(1, 2, figsize=(9.0, 4.0), layout="constrained")
        else:
            fig = _new_figure(2, width=9.0, height=4.0)
        ax_U, ax_phi = fig.axes
        y_f, U, y_c, phi = self._profiles(state)
        (self._line_U,) = ax_U.plot(y_f, U, "C0-")
        (self._line_phi,) = ax_phi.plot(y_c, phi, "C1-")
        for ax, name in ((ax_U, U_LABEL), (ax_phi, r"$\phi$ (dimensionless)")):
            ax.set_xlim(-1, 1)
            ax.set_xlabel(Y_LABEL)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
        footer(fig, self.case)
        self._title = fig.suptitle(self._heading(0.0))
        self._fig, self._state, self._t = fig, state, 0.0
        if self.show:
            import matplotlib.pyplot as plt

            plt.show(block=False)
        return super().initialize(state, info)

    def _update(self, state, t: float) -> None:
        y_f, U, y_c, phi = self._profiles(state)
        self._line_U.set_data(y_f, U)
        self._line_phi.set_data(y_c, phi)
        for ax in self._fig.axes:
            ax.relim()
            ax.autoscale_view(scalex=False)
        self._title.set_text(self._heading(t))

    def _write_frame(self) -> None:
        if self.out_dir is None:
            return
        path = self.out_dir / f"frame_{len(self.frames):04d}.png"
        # atomic as every figure: a full disk or a kill leaves no half frame
        _save(
            self._fig,
            path,
            source="granpde.ProfilePlotTracker",
            description=self.description or "case not given",
        )
        self.frames.append(path)

    def handle(self, state, t: float) -> None:
        """Redraw with ``state`` at time ``t`` and show or save it.

        Args:
            state: the current py-pde state.
            t: its time.
        """
        start = time.monotonic()
        self._state, self._t = state, t
        self._update(state, t)
        if self.show:
            import matplotlib.pyplot as plt

            plt.pause(0.001)
        self._write_frame()
        if isinstance(self.interrupt, FrameInterrupts):
            self.interrupt.handled(time.monotonic() - start)

    def finalize(self, info: dict | None = None) -> None:
        """Draw the last state and save it as the final frame.

        Args:
            info: the controller's diagnostics (its ``t_final`` labels the frame).
        """
        if self._fig is None:
            return
        t = (info or {}).get("controller", {}).get("t_final", self._t)
        if self._state is not None:
            # py-pde evolves the state in place: this is the final state
            self._update(self._state, float(t))
        if self.show:
            import matplotlib.pyplot as plt

            plt.pause(0.001)
        self._write_frame()


def __getattr__(name: str):
    # PEP 562: the old name of ProfilePlotTracker still works, with a warning
    if name == "LivePlotTracker":
        warnings.warn(
            "granpde.plotting.LivePlotTracker is deprecated (py-pde has a "
            "tracker of that name with another signature); use ProfilePlotTracker",
            DeprecationWarning,
            stacklevel=2,
        )
        return ProfilePlotTracker
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)
