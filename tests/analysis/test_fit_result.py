"""granpde.analysis.fit.result: the FitResult's Dataset and JSON."""

from __future__ import annotations

import dataclasses
import inspect
import json

import numpy as np
import pytest
from helpers.fit_data import N_CELLS

import granpde


def test_result_dataset_and_json(clean):
    r = granpde.fit(clean, ["B31", "Br"], n=N_CELLS)
    ds = r.to_dataset()
    for name in ("U", "U_fit", "U_residual", "phi_fit", "U_model", "phi_model"):
        assert name in ds
    assert ds["covariance"].dims == ("param", "param2")
    for name in ds.variables:
        if name in ("param", "param2"):
            continue
        assert "units" in ds[name].attrs, name
    np.testing.assert_allclose(ds["U_fit"], clean["U"], atol=1e-12)
    d = json.loads(r.to_json(), parse_constant=lambda c: pytest.fail(c))
    assert set(d["estimates"]) == {"B31", "Br"}


# --- moved from test_vocabulary.py ---


def test_fit_result_is_a_frozen_dataclass():
    from granpde.analysis.fit import FitResult

    assert dataclasses.is_dataclass(FitResult)
    names = {f.name for f in dataclasses.fields(FitResult)}
    assert {"params", "stderr", "chi2", "fitted", "full_covariance"} <= names
    assert not any(name.startswith("_") for name in names)
    assert "__init__" in FitResult.__dict__  # the dataclass's, not **kw
    assert "kw" not in inspect.signature(FitResult).parameters
    params = inspect.signature(FitResult).parameters
    assert list(params) == [f.name for f in dataclasses.fields(FitResult)]
