"""A command that fails leaves no folder behind, the parents it made included
(``granpde fit missing.csv`` left an empty ``runs/out/`` in the working folder)."""

from __future__ import annotations

import pytest

from granpde.cli import main
from granpde.io.files import OutputSet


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


def test_a_failed_steady_removes_the_folders_of_its_out(tmp_path, capsys):
    # a failed `steady --out a/b/s.nc` left the empty folders a/b
    out = tmp_path / "a" / "b" / "s.nc"
    args = ["steady", "--S", "3000", "--max_nodes", "41", "--out", str(out)]
    assert main(args) == 1  # the node limit: a numerical failure
    assert "max_nodes=41" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_failed_command_keeps_the_folders_it_found(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    args = ["steady", "--S", "3000", "--max_nodes", "41"]
    assert main([*args, "--out", str(tmp_path / "a" / "b" / "s.nc")]) == 1
    capsys.readouterr()
    assert [p.name for p in tmp_path.iterdir()] == ["a"]
    assert list((tmp_path / "a").iterdir()) == []


@pytest.mark.parametrize(
    "args",
    [
        ["fit", "data.csv", "--free", "B31"],
        ["sensitivity"],
        ["stability"],
        ["branch", "--name", "G", "--stop", "3"],
        ["steady"],
        ["relax"],
        ["sweep", "fig5"],
        ["run", "quickstart"],
    ],
    ids=lambda args: args[0],
)
def test_an_empty_out_is_refused_by_every_command(tmp_path, monkeypatch, capsys, args):
    # fit --out '' wrote into the working folder, steady --out '' was refused
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data.csv").write_text("y,U\n0,0.1\n")
    assert main([*args, "--out", ""]) == 2
    err = capsys.readouterr().err
    assert f"granpde {args[0]}: error: --out '' is empty: give a " in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.csv"]
