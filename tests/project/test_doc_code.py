"""Every ```python block of README.md and docs/*.md runs as written.

Each block runs in a temporary folder that holds a link to ``docs/`` (some
blocks read ``docs/calibration/synthetic.csv``), so what a block writes never
lands in the tree. It runs in this process, in a namespace of its own (a name
the block does not import or define is an error, as in a fresh interpreter),
with every warning an error; a block written as a script (``if __name__ ==
"__main__":``, for the worker processes that import it again) runs as one, in
a fresh interpreter. A block that cannot run here is preceded by a line
``<!-- not run: REASON -->``; the reasons are listed below and checked, so a
block is never skipped silently. Blocks that take more than
a few seconds are preceded by ``<!-- slow -->`` and run with ``-m slow``.
The tutorials under docs/tutorials/ are notebooks, executed by the site's
build (myst-nb), not here.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import warnings

import pytest
from helpers import ROOT

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```python[^\n]*\n(.*?)^```", re.M | re.S)
MARK = re.compile(r"<!--\s*(not run|slow)\s*:?\s*(.*?)\s*-->\s*$")
#: the blocks that are not run, by page and reason; keep in step with the pages
NOT_RUN = {("sweeps.md", "needs dask_jobqueue and a SLURM cluster")}
#: a block written as a script
SCRIPT = re.compile(r"^if __name__ == .__main__.:", re.M)


def _blocks():
    """(page, line, mark, reason, code) for every ```python block."""
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for match in FENCE.finditer(text):
            line = text.count("\n", 0, match.start()) + 1
            before = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
            mark = MARK.search(before)
            kind, reason = (mark.group(1), mark.group(2)) if mark else ("", "")
            yield page.name, line, kind, reason, match.group(1)


BLOCKS = list(_blocks())


def _param(page, line, kind, reason, code):
    marks = [pytest.mark.slow] if kind == "slow" else []
    return pytest.param(code, id=f"{page}:{line}", marks=marks)


def test_blocks_found():
    """The scan finds the blocks the pages have (README's example at least)."""
    pages = {page for page, *_ in BLOCKS}
    assert {"README.md", "architecture.md", "numerics.md"} <= pages
    assert len(BLOCKS) >= 7


def test_not_run_blocks_are_the_listed_ones():
    """Only the blocks listed in NOT_RUN are skipped, each with its reason."""
    skipped = {
        (page, reason) for page, _, kind, reason, _ in BLOCKS if kind == "not run"
    }
    assert skipped == NOT_RUN


@pytest.mark.parametrize(
    "code",
    [_param(*b) for b in BLOCKS if b[2] != "not run"],
)
def test_block_runs(code, tmp_path, monkeypatch):
    """The block runs without an error or a warning."""
    (tmp_path / "docs").symlink_to(ROOT / "docs")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    if SCRIPT.search(code):
        # a process: the block's worker processes import its script again
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        proc = subprocess.run(
            [sys.executable, "-W", "error", "-c", code],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        return
    # in this process (a fresh interpreter costs 2-3 s of imports per block)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        exec(compile(code, "<doc block>", "exec"), {"__name__": "__doc_block__"})
