"""granpde.io.rows: the one row spec of a case (its numbers, texts and attributes)."""

from __future__ import annotations

import pytest

import granpde
from granpde import Params, RelaxSettings, SteadySettings, run_case
from granpde.io.rows import DIFFERENCES, NUMBERS, ROW, TEXTS, row_attrs

# --- moved from test_vocabulary.py ---


SMALL = RelaxSettings(n=32, keep_trajectory=False)


@pytest.fixture(scope="module")
def both():
    """One case with both solvers (the row has every entry)."""
    return run_case(Params(), SteadySettings(), SMALL)


def test_numbers_and_texts_derive_from_the_row_spec(both):
    names = [c.name for c in ROW]
    assert len(set(names)) == len(names)
    assert NUMBERS + TEXTS == tuple(sorted(names, key=lambda n: n in TEXTS))
    assert set(TEXTS) == {
        "steady_status",
        "steady_reason",
        "relax_status",
        "relax_reason",
    }
    # the four numbers the summary had and sweep.nc did not
    assert {"relax_peak_U", "relax_y_peak_U", "sediment_thickness", "phi_rms"} <= set(
        NUMBERS
    )
    # a converged case with both solvers fills every entry but the failures'
    # reasons, and only entries of ROW
    assert set(both.row) == set(names) - {"steady_reason", "relax_reason"}
    for name, value in both.row.items():
        assert isinstance(value, next(c.kind for c in ROW if c.name == name)), name


def test_compare_keys_are_the_row_keys(both):
    c = granpde.compare(both.relaxed, both.steady)
    assert set(c.data_vars) == set(DIFFERENCES)
    for name in DIFFERENCES:
        assert both.row[name] == float(c[name])
        assert c[name].attrs["long_name"] == row_attrs(name)["long_name"]


def test_row_attrs_and_unknown_entries():
    assert row_attrs("steady_wall_time") == {
        "long_name": "wall time of the steady solver",
        "units": "s",
    }
    assert "units" not in row_attrs("relax_steps")  # a count
    assert row_attrs("phi_rms")["units"] == "1"
    with pytest.raises(KeyError, match="'bogus' unknown; known: steady_status"):
        row_attrs("bogus")
