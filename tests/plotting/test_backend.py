"""granpde.plotting.backend: the one save of every figure (laid out once, a
shared mathtext parser) gives matplotlib's own pixels."""

from __future__ import annotations

import io

import matplotlib
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from granpde.plotting import backend


def _figure(axes: bool = True) -> Figure:
    fig = Figure(figsize=(3, 2), layout="constrained")
    FigureCanvasAgg(fig)
    if axes:
        ax = fig.add_subplot()
        ax.set_xlabel(r"$x\,\phi_c$ and $\mathrm{d}y$")
        ax.plot([0, 1], [0, 1])
    return fig


def _pixels(save, fig) -> np.ndarray:
    buf = io.BytesIO()
    save(fig, buf)
    return np.asarray(Image.open(io.BytesIO(buf.getvalue())))


def _ours(fig, buf):
    backend._print(fig, buf, "png")


def _theirs(fig, buf):
    fig.savefig(buf, dpi=backend.DPI, format="png")


@pytest.mark.parametrize(
    "rc",
    [
        {"mathtext.default": "regular"},
        {"mathtext.fontset": "custom", "mathtext.it": "DejaVu Serif:italic"},
    ],
    ids=["default-regular", "custom-fontset"],
)
def test_mathtext_under_other_rc_settings_is_drawn_as_matplotlib_draws_it(rc):
    """The shared parser caches parses without the mathtext.* rcParams in
    its key: a figure saved under other settings after one under the
    defaults must not reuse that one's parses (it did with one parser for
    all: other pixels)."""
    _pixels(_ours, _figure())  # a first figure under the defaults
    with matplotlib.rc_context(rc):
        ours, theirs = _pixels(_ours, _figure()), _pixels(_theirs, _figure())
    np.testing.assert_array_equal(ours, theirs)


def test_a_figure_without_axes_saves_as_savefig_saves_it():
    """Figure.draw runs the layout engine only with axes (and ignores its
    ValueError); the layout-once save does the same."""
    np.testing.assert_array_equal(
        _pixels(_ours, _figure(axes=False)), _pixels(_theirs, _figure(axes=False))
    )


def test_sharing_the_parser_chooses_no_backend():
    """Reading the mathtext rcParams must not read "backend", which would
    choose one: a command run in-process leaves the backend as it was (the
    state that tests/conftest.py's run_cli compares; a full-disk fit left
    it chosen)."""
    from matplotlib import rcsetup

    rc = matplotlib.rcParams
    renderer = _figure().canvas.get_renderer()
    chosen = dict.__getitem__(rc, "backend")  # as it is, without choosing
    try:
        dict.__setitem__(rc, "backend", rcsetup._auto_backend_sentinel)
        backend._share_mathtext(renderer)
        assert rc._get_backend_or_none() is None
    finally:
        dict.__setitem__(rc, "backend", chosen)  # rc_context would not
