"""granpde.analysis.branch.dataset: the branch's Dataset: the growth rate
of every point, and the figure of a branch of one point.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import xarray as xr

import granpde
from granpde.analysis.branch import (
    branch,
)
from granpde.analysis.linear_stability import spectrum, steady_point
from granpde.plotting.figures import plot_branch
from granpde.relaxation import discretization as disc


def test_collocation_branch_growth_rates_are_those_of_independent_spectra():
    # the growth rates come from Newton started at the branch's own profiles
    # (plus the last point's discretisation difference): the same discrete
    # steady states, so the same spectra as from a cold ptc solve

    n = 32
    ds = branch(granpde.Params(), "alpha_deg", 30.0, stability_n=n)
    alpha = ds["alpha_deg"].values
    for i in (0, alpha.size // 2, alpha.size - 1):
        q = granpde.Params(alpha_deg=float(alpha[i]))
        z, _ = steady_point(q, granpde.RelaxSettings(n=n))
        rate = spectrum(z, disc.coefficients(q), 1).leading.real
        assert ds["growth_rate"].values[i] == pytest.approx(rate, rel=1e-9)


def _one_point(rate: float) -> xr.Dataset:
    ds = branch(granpde.Params(), "alpha_deg", 20.5, stability_n=None)
    one = ds.isel(point=[0])
    return one.assign(growth_rate=("point", [rate]))


@pytest.mark.parametrize("rate", [-1.0, np.nan])
def test_figure_of_a_one_point_branch_has_its_legend(tmp_path, rate):
    # a one-point branch (a failure after the start) drew no line, and
    # matplotlib warned "No artists with labels found to put in legend"
    import matplotlib.pyplot as plt

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig_path = plot_branch(_one_point(rate), tmp_path / "b.png")
    assert fig_path.stat().st_size > 0
    plt.close("all")
