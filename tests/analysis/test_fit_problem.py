"""granpde.analysis.fit.problem: the bounds of the free parameters (in
Python and on the command line), closeness to a bound, and the
interpolation of the model to the data's positions.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from conftest import one_line, warns_each
from helpers.fit_data import N_CELLS, UNDET
from scipy import sparse

import granpde
from granpde import FitWarning, Params
from granpde.analysis.fit import (
    interpolation_matrix,
)
from granpde.cli import main


def test_bad_bounds_and_start_are_refused(clean):
    with pytest.raises(ValueError, match="not a free parameter"):
        granpde.fit(clean, ["B31"], bounds={"Br": (-5, 0)})
    with pytest.raises(ValueError, match=r"start B31=1 is outside"):
        granpde.fit(clean, ["B31"], bounds={"B31": (2, 3)})


@pytest.mark.parametrize(
    ("bounds", "error", "match"),
    [
        ({"B31": (2,)}, ValueError, r"B31=\(2,\) has 1 value"),
        ({"B31": (math.nan, 3)}, ValueError, "B31 low is NaN"),
        ({"B31": (5, 1)}, ValueError, "B31 low 5 is not below high 1"),
        ({"B31": "0:3"}, TypeError, "must be a pair"),
        ([("B31", (0, 3))], TypeError, "bounds must be a mapping"),
    ],
)
def test_python_bounds_are_checked(noisy, bounds, error, match):
    with pytest.raises(error, match=match):
        granpde.fit(noisy, ["B31"], n=N_CELLS, bounds=bounds)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("B31:nan:3", "NaN is not a bound"),
        ("B31:5:1", "LOW 5 must be below HIGH 1"),
        ("B31:0:3,B31:1:2", "'B31' is given twice"),
    ],
)
def test_cli_bounds_are_checked(tmp_path, capsys, monkeypatch, text, match):
    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", _never_fit)
    argv = ["fit", "d.csv", "--free", "B31", "--bounds", text]
    assert main([*argv, "--out", str(tmp_path / "fit")]) == 2
    one_line(capsys.readouterr().err, match)


def _never_fit(*args, **kwargs):
    pytest.fail("fit ran although its --bounds were bad")


def test_cli_bounds_still_work(tmp_path, capsys, monkeypatch):
    """Open ends and inf reach fit as they were given."""
    seen = {}

    def record(data, free, start, *, bounds, **kwargs):
        seen.update(bounds)
        msg = "recorded"
        raise ValueError(msg)  # stop here: the bounds are the point

    monkeypatch.setattr(sys.modules["granpde.analysis.fit"], "fit", record)
    argv = ["fit", "d.csv", "--free", "Br,B31", "--bounds", "Br:-50:,B31::inf"]
    assert main([*argv, "--out", str(tmp_path / "fit")]) == 2
    one_line(capsys.readouterr().err, "recorded")
    assert seen == {"Br": (-50.0, None), "B31": (None, math.inf)}


def test_closeness_to_a_bound_is_relative_to_the_scale(noisy):
    """k from 10000 ends at k = 1e-9, strictly inside [0, inf): at its bound."""
    start = Params(k=10_000.0)  # B31 and Br held at wrong values: k -> 0 is best
    with warns_each(
        FitWarning,
        r"k stopped at a bound .*also after \d retries",
        f"^k = .* {UNDET}",
        r"chi2 of U .*too large",
    ):
        r = granpde.fit(noisy, ["k"], start, n=N_CELLS)
    assert 0 < r.params.k < 1e-3
    assert r.at_bound == ("k",)
    assert "converged at a bound" in str(r)
    assert len(r.starts) > 1


def test_interpolation_matrix_is_sparse():
    y = np.linspace(-1, 1, 1001)
    nodes = np.linspace(-1, 1, 65)
    W = interpolation_matrix(y, nodes)
    assert sparse.issparse(W) and W.nnz <= 2 * y.size
    f = np.sin(3 * nodes)
    np.testing.assert_allclose(W @ f, np.interp(y, nodes, f), atol=1e-14)
