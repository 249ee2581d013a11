"""The session guard of ``tests/conftest.py``: a test run fails when the tests
left something new under ``runs/out`` of the repository."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from conftest import GUARD, cli_env, tree_outputs

TESTS = Path(__file__).resolve().parent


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


def _inner_run(root: Path, body: str) -> subprocess.CompletedProcess:
    """pytest with this conftest as a plugin, rooted at ``root``, on one test."""
    (root / "pytest.ini").write_text("[pytest]\n")
    (root / "test_inner.py").write_text(
        f"from pathlib import Path\n\n\ndef test_inner():\n    {body}\n"
    )
    env = cli_env()
    env["PYTHONPATH"] = f"{TESTS}:{env['PYTHONPATH']}"
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-p",
            "conftest",
            "-p",
            "no:cacheprovider",
            "-q",
            str(root / "test_inner.py"),
        ],
        capture_output=True,
        text=True,
        cwd=root,
        timeout=GUARD,
        env=env,
    )


def test_a_run_that_writes_into_runs_out_fails(tmp_path):
    (tmp_path / "runs" / "out" / "mine").mkdir(parents=True)  # there before: kept
    body = 'Path("runs/out/x").mkdir(); Path("runs/out/x/a.txt").write_text("")'
    proc = _inner_run(tmp_path, body)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "1 passed" in proc.stdout
    assert "wrote into" in proc.stdout and "runs/out/x, runs/out/x/a.txt" in proc.stdout
    assert "runs/out/mine" not in proc.stdout


def test_a_run_that_writes_elsewhere_passes(tmp_path):
    proc = _inner_run(tmp_path, 'Path("runs").mkdir(); Path("elsewhere").mkdir()')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "wrote into" not in proc.stdout
