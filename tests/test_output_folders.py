"""A command that fails leaves no folder behind, the parents it made included
(``granpde fit missing.csv`` left an empty ``runs/out/`` in the working folder)."""

from __future__ import annotations

import pytest

from granpde.cli import main
from granpde.files import OutputSet


def test_a_failed_output_set_removes_the_parents_it_made(tmp_path):
    out = tmp_path / "a" / "b" / "set"
    with pytest.raises(RuntimeError, match="boom"):
        with OutputSet(out, ["a.json"]):
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []  # a/, a/b/ and set/ are gone


def test_a_failed_output_set_keeps_the_parents_it_found(tmp_path):
    kept = tmp_path / "a"
    (kept / "other").mkdir(parents=True)
    with pytest.raises(RuntimeError, match="boom"):
        with OutputSet(kept / "b" / "set", ["a.json"]):
            raise RuntimeError("boom")
    assert sorted(p.name for p in kept.iterdir()) == ["other"]
    (kept / "other").rmdir()
    with pytest.raises(RuntimeError, match="boom"):
        with OutputSet(kept / "set", ["a.json"]):
            raise RuntimeError("boom")
    assert kept.is_dir()  # it existed before, empty or not


def test_a_committed_output_set_keeps_its_parents(tmp_path):
    out = tmp_path / "a" / "set"
    with OutputSet(out, ["a.json"]) as outputs:
        outputs.write_bytes("a.json", b"{}")
        outputs.commit()
    assert [p.name for p in out.iterdir()] == ["a.json"]


@pytest.mark.parametrize("command", ["fit", "sensitivity"])
def test_a_refused_command_leaves_no_default_folder(tmp_path, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    argv = {
        "fit": ["fit", "missing.csv", "--free", "B31"],
        "sensitivity": ["sensitivity", "--names", "nope"],
    }[command]
    assert main(argv) == 2  # bad input, after the default runs/out/... was made
    assert list(tmp_path.iterdir()) == []
