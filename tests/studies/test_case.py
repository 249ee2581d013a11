"""The one per-case pipeline: run_case, its outcomes and its vocabulary."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import write_scene

import granpde
from granpde import (
    Params,
    PhysicalRangeWarning,
    RelaxSettings,
    SteadySettings,
    run_case,
)
from granpde.cli import main
from granpde.core import errors as granpde_errors
from granpde.core.errors import OUTCOMES, RELAX_FAILURES, RelaxationError
from granpde.io.rows import NUMBERS, row_attrs
from granpde.steady.solve import STATUS_NODE_LIMIT, STATUS_OUTCOMES, SteadyStateError
from granpde.studies.case import classify_relax, classify_steady
from granpde.studies.stress import LEVELS, RELAX, STEADY, run_batch

SMALL = RelaxSettings(n=32, keep_trajectory=False)


def test_both_solvers_agree_and_the_row_uses_the_case_vocabulary():
    case = run_case(Params(), SteadySettings(), SMALL)
    row = case.row
    assert row["steady_status"] == row["relax_status"] == "converged"
    for key in NUMBERS:
        assert key in row, key
    # n = 32 is second order: about 1e-3 off the steady solution, not more
    assert 1e-5 < row["diff_max_phi"] < 3e-3
    assert row["relax_residual"] < SMALL.tol
    assert case.failed == 0


def test_steady_failure_classified_by_status_code_not_by_message():
    node_limit = SteadyStateError(Params(), "any text", status=STATUS_NODE_LIMIT)
    singular = SteadyStateError(Params(), "maximum number of mesh nodes", status=2)
    assert classify_steady(node_limit) == "node limit"
    assert classify_steady(singular) == "no steady solution"
    assert classify_steady(ZeroDivisionError("bug")) == "error"


def test_real_node_limit_carries_its_status():
    case = run_case(Params(S=3000.0), SteadySettings(max_nodes=200, continuation=False))
    assert case.row["steady_status"] == "node limit"
    assert case.errors["steady"].status == STATUS_NODE_LIMIT
    assert case.steady is None


def test_phi_outside_unit_interval_is_flagged_for_both_solvers():
    weak = Params(Br=-0.1)  # phi > 1 at the bottom plate
    with pytest.warns(PhysicalRangeWarning, match=r"phi leaves \[0, 1\]") as caught:
        case = run_case(weak, SteadySettings(), SMALL)
    assert sorted(str(w.message).split(":")[0] for w in caught) == [
        "relax",
        "solve_steady",
    ]
    assert case.row["steady_status"] == "phi leaves [0, 1]"
    assert case.row["relax_status"] == "phi leaves [0, 1]"
    assert case.row["phi_max"] > 1


def test_relaxation_failures_are_classified():
    blow = RelaxationError("blow-up", 1.0, 0.0, "phi", "")
    stall = RelaxationError("residual stall", 1.0, None, "residual", "")
    assert [classify_relax(e) for e in (blow, stall)] == ["blow-up", "residual stall"]
    case = run_case(Params(), None, SMALL.replace(t_max=1e-3))
    assert case.row["relax_status"] == "residual stall"
    assert "t_max" in case.row["relax_reason"]
    assert set(OUTCOMES) >= {case.row["relax_status"]}


def test_cached_results_are_used_instead_of_solving():
    first = run_case(Params(), SteadySettings(), SMALL)
    again = run_case(
        Params(),
        SteadySettings(),
        SMALL,
        known={"steady": first.steady, "relax": first.relaxed},
    )
    assert again.steady is first.steady and again.relaxed is first.relaxed
    assert again.row["diff_max_phi"] == first.row["diff_max_phi"]


def test_alpha_zero_has_a_zero_peak_not_nan():
    case = run_case(Params(alpha_deg=0.0), SteadySettings(), None)
    assert case.row["peak_U"] == 0.0 and np.isfinite(case.row["y_peak_U"])


def test_no_solver_is_an_error():
    with pytest.raises(ValueError, match="both are None"):
        run_case(Params())


def test_stress_batch_classifies_every_case():
    base = [100.0, 3.0, 20.0, 2.5, 0.4, -10.0, 10.0]
    rows = run_batch([dict(zip(LEVELS, base, strict=True))], STEADY, RELAX)
    assert rows[0]["steady_status"] == rows[0]["relax_status"] == "converged"
    assert rows[0]["diff_max_phi"] < 1e-4


# --- moved from test_faults.py ---
@pytest.mark.parametrize("change", [{"G": 20.0}, {"Br": -0.1}])
def test_phi_above_one_flagged_everywhere(tmp_path, capsys, change):
    p = Params(**change)
    with pytest.warns(PhysicalRangeWarning):
        st = granpde.solve_steady(p)
    assert st.attrs["status"] == "phi leaves [0, 1]"
    assert float(st["phi"].max()) > 1
    with pytest.warns(PhysicalRangeWarning):
        rx = granpde.relax(p, n=64, keep_trajectory=False, progress=False)
    assert rx.attrs["status"] == "phi leaves [0, 1]"
    # run_case's row: through the scene's summary below (run_case itself:
    # studies/test_case.py::test_phi_outside_unit_interval_is_flagged_for_both_solvers)
    name, value = next(iter(change.items()))
    scene = write_scene(
        tmp_path / "hi.toml",
        f'name = "hi"\nsolvers = ["steady", "relax"]\n[params]\n{name} = {value}\n'
        "[relax]\nn = 64\n",
    )
    main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"])
    # the CLI prints each warning as one line, like its errors
    assert "warning: solve_steady: converged, but phi leaves [0, 1]" in (
        capsys.readouterr().err
    )
    row = json.loads((tmp_path / "out" / "summary.json").read_text())["cases"][0]
    assert row["steady_status"] == row["relax_status"] == "phi leaves [0, 1]"


# --- moved from test_vocabulary.py ---


def test_relaxation_error_reasons_are_outcomes():
    assert set(RELAX_FAILURES) <= set(OUTCOMES)
    for reason in RELAX_FAILURES:
        err = RelaxationError(reason, 1.0, None, "residual")
        assert err.reason == reason and f"({reason})" in str(err)
    for bad in ("NaN", "no convergence"):  # the words of before
        with pytest.raises(ValueError, match=f"reason '{bad}'.*'blow-up'"):
            RelaxationError(bad, 1.0, None, "residual")


def test_steady_status_maps_to_outcomes():
    assert set(STATUS_OUTCOMES.values()) <= set(OUTCOMES)
    assert SteadyStateError(Params(), "x", status=1).outcome == "node limit"
    for status in (2, 3, 4):
        err = SteadyStateError(Params(), "x", status=status)
        assert err.outcome == "no steady solution"
    with pytest.raises(ValueError, match="status 7 unknown"):
        SteadyStateError(Params(), "x", status=7)


def test_outcome_words_are_written_in_the_status_long_names():
    for name in ("steady_status", "relax_status"):
        text = row_attrs(name)["long_name"]
        assert all(outcome in text for outcome in OUTCOMES)
    assert granpde_errors.__all__.count("OUTCOMES") == 1


def test_a_stall_and_a_blow_up_have_their_outcome_as_reason():
    with pytest.raises(RelaxationError) as info:
        granpde.relax(n=32, keep_trajectory=False, t_max=1e-3)
    assert info.value.reason == "residual stall"
    # the frames of the failed run carry the same word as their status
    partial = info.value.partial.attrs
    assert partial["status"] == "residual stall" and partial["converged"] == 0
    case = run_case(Params(), None, SMALL.replace(t_max=1e-3))
    assert case.row["relax_status"] == info.value.reason


def test_initial_is_the_warm_start_of_run_case():
    first = run_case(Params(), SteadySettings(), SMALL)
    p = Params(G=2.6)
    warm = run_case(p, None, SMALL, initial={"relax": first.relaxed})
    direct = granpde.relax(p, SMALL, initial=first.relaxed)
    assert warm.relaxed.attrs["steps"] == direct.attrs["steps"]
    np.testing.assert_array_equal(warm.relaxed.phi.values, direct.phi.values)
    with pytest.warns(DeprecationWarning, match="relax_initial=.*initial="):
        old = run_case(p, None, SMALL, relax_initial=first.relaxed)
    np.testing.assert_array_equal(old.relaxed.phi.values, direct.phi.values)
    with pytest.raises(TypeError, match="keys \\['relaxed'\\]"):
        run_case(p, None, SMALL, initial={"relaxed": first.relaxed})
    with pytest.raises(TypeError, match="unexpected keyword argument 'z0'"):
        run_case(p, None, SMALL, z0=first.relaxed)
