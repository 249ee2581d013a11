"""Scene files (their TOML text) that tests of several units run."""

from __future__ import annotations

#: a 4 x 2 grid of relaxations, long enough to be interrupted during it
SWEEP_SCENE = """
name = "intsweep"
solvers = ["relax"]
[grid]
G = [2.0, 2.5, 3.0, 3.5]
N = [0.35, 0.4]
[relax]
n = 4096
"""

#: the smallest grid: two steady cases
GRID_SCENE = """
name = "grid"
[grid]
N = [0.35, 0.4]
"""
