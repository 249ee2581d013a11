"""Every flag of every script in ``benchmarks/`` has a help text.

The scripts pin their process to one core when imported (``benchmarks/_common``),
so they are looked at in one child process, never in the test process: it
records each script's parser (its flags and the text ``--help`` prints) where
the script would parse its arguments.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import GUARD, cli_env
from helpers import ROOT

BENCHMARKS = ROOT / "benchmarks"

#: run in the child: each script's parser, stopped where it would parse
_PROBE = r"""
import argparse, json, runpy, sys
benchmarks, scripts = sys.argv[1], sys.argv[2:]
sys.path.insert(0, benchmarks)
found, texts, current = {}, {}, [None]

class Parsed(Exception):
    pass

def capture(self, args=None, namespace=None):
    found[current[0]] = [
        [a.option_strings, a.help] for a in self._actions if a.option_strings
    ]
    texts[current[0]] = self.format_help()  # what --help prints
    raise Parsed

argparse.ArgumentParser.parse_args = capture
for script in scripts:
    current[0] = script
    sys.argv = [script]
    try:
        runpy.run_path(f"{benchmarks}/{script}", run_name="__main__")
    except Parsed:
        pass
import _common
try:
    _common.arguments("doc", 1, 2, flag={"action": "store_true"})
    refused = ""
except ValueError as err:
    refused = str(err)
except Parsed:  # taken without a help text
    refused = ""
print(json.dumps({"found": found, "help": texts, "refused": refused}))
"""


@pytest.fixture(scope="module")
def probed() -> dict:
    """Every script's flags and help text, from one child process."""
    scripts = sorted(p.name for p in BENCHMARKS.glob("*.py") if p.name != "_common.py")
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, str(BENCHMARKS), *scripts],
        capture_output=True,
        text=True,
        timeout=GUARD,
        env=cli_env(),
    )
    assert proc.returncode == 0, proc.stderr
    return {"scripts": scripts, **json.loads(proc.stdout.splitlines()[-1])}


def test_every_benchmark_flag_has_a_help_text(probed):
    scripts, result = probed["scripts"], probed
    assert {"branch.py", "stability.py", "scenes.py", "sweep.py"} <= set(scripts)
    assert sorted(result["found"]) == scripts  # every script has a parser
    silent = {
        script: [flags for flags, help_text in actions if not help_text]
        for script, actions in result["found"].items()
    }
    assert silent == {script: [] for script in scripts}
    flags = {s: {f for fl, _ in a for f in fl} for s, a in result["found"].items()}
    assert {"--quick", "--method"} <= flags["branch.py"]
    assert {"--quick", "--relax-dt"} <= flags["stability.py"]
    # a benchmark cannot add a flag without one
    assert "flag need a help text" in result["refused"]


def test_benchmark_help_explains_its_flags(probed):
    text = " ".join(probed["help"]["stability.py"].split())
    assert "--quick fewer repetitions: 3 warm run(s) per timing instead of 9" in text
    assert "--relax-dt also part 3" in text
