"""The session guard of ``tests/conftest.py``: a test run fails when the tests
left something new under ``runs/out`` of the repository."""

from __future__ import annotations

from conftest import tree_outputs


def test_tree_outputs_lists_the_folder_and_everything_in_it(tmp_path):
    assert tree_outputs(tmp_path) == set()
    (tmp_path / "runs" / "out").mkdir(parents=True)
    assert tree_outputs(tmp_path) == {"runs/out"}  # an empty folder counts
    (tmp_path / "runs" / "out" / "fit").mkdir()
    (tmp_path / "runs" / "out" / "fit" / "fit.json").write_text("{}")
    (tmp_path / "runs" / "other.txt").write_text("")  # not an output
    assert tree_outputs(tmp_path) == {
        "runs/out",
        "runs/out/fit",
        "runs/out/fit/fit.json",
    }


def _inner_run(pytester, body: str):
    """pytest (in this process) with this conftest as a plugin, rooted at
    pytester's folder, on one test."""
    pytester.makeini("[pytest]\n")
    pytester.makepyfile(
        test_inner=f"from pathlib import Path\n\n\ndef test_inner():\n    {body}\n"
    )
    result = pytester.runpytest_inprocess("-p", "conftest", "-p", "no:cacheprovider")
    return result.ret, result.stdout.str()


def test_a_run_that_writes_into_runs_out_fails(pytester):
    (pytester.path / "runs" / "out" / "mine").mkdir(parents=True)  # there before
    body = 'Path("runs/out/x").mkdir(); Path("runs/out/x/a.txt").write_text("")'
    code, out = _inner_run(pytester, body)
    assert code == 1, out
    assert "1 passed" in out
    assert "wrote into" in out and "runs/out/x, runs/out/x/a.txt" in out
    assert "runs/out/mine" not in out


def test_a_run_that_writes_elsewhere_passes(pytester):
    code, out = _inner_run(pytester, 'Path("runs").mkdir(); Path("elsewhere").mkdir()')
    assert code == 0, out
    assert "wrote into" not in out
