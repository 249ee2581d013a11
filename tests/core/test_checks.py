"""granpde.core.checks: the one check of an argument's kind and range, and of a
request's memory, before any work (issue 24, items 6 and 12)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import one_line

import granpde
from granpde import RelaxSettings
from granpde.cli import main
from granpde.core import checks as limits
from granpde.core.checks import SettingsError, SettingsTypeError


@pytest.mark.parametrize(
    ("value", "expected"),
    [(3, 3), (3.0, 3), (1e3, 1000), (np.int64(7), 7), (np.array(5.0), 5)],
)
def test_integer_takes_integral_numbers(value, expected):
    got = limits.integer("n", value, 1, 10_000)
    assert got == expected and type(got) is int


@pytest.mark.parametrize("value", [None, True, "3", 2.5, math.nan, np.array([3])])
def test_integer_refuses_other_kinds_as_a_type_error(value):
    with pytest.raises(SettingsTypeError, match=r"^f: n=.* is not allowed: must be"):
        limits.integer("n", value, 1, 10, "f")


def test_out_of_range_is_a_settings_error_but_no_type_error():
    with pytest.raises(SettingsError) as info:
        limits.integer("n", 11, 1, 10, "f")
    assert not isinstance(info.value, TypeError)
    assert str(info.value) == "f: n=11 is not allowed: must be an integer in [1, 10]"


@pytest.mark.parametrize("value", [None, True, "1", [1.0]])
def test_real_refuses_what_is_not_a_number(value):
    with pytest.raises(SettingsTypeError, match="must be a real number"):
        limits.real("x", value, 0.0, 1.0)


@pytest.mark.parametrize("value", [math.nan, math.inf, -0.1, 1.0])
def test_real_refuses_values_outside_the_range(value):
    with pytest.raises(SettingsError, match=r"must be a real number in \[0, 1\)"):
        limits.real("x", value, 0.0, 1.0, "[)")


def test_flag_takes_bools_only():
    assert limits.flag("f", np.bool_(True)) is True
    for bad in (None, 0, 1, "yes"):
        with pytest.raises(SettingsTypeError, match="must be True or False"):
            limits.flag("f", bad)


def test_estimates_grow_with_every_size():
    base = limits.request_bytes("stability", n=1000, modes=6, check_2n=True)
    assert limits.request_bytes("stability", n=2000, modes=6, check_2n=True) > base
    assert limits.request_bytes("stability", n=1000, modes=60, check_2n=True) > base
    assert limits.request_bytes("stability", n=1000, modes=6, check_2n=False) < base
    relax = limits.request_bytes("relax", n=1000, frames=1)
    assert limits.request_bytes("relax", n=1000, frames=200) > relax
    branch = limits.request_bytes("branch", points=201, max_points=200, cells=0)
    assert limits.request_bytes("branch", points=2001, max_points=200) > branch


def test_the_estimates_hold_the_measured_peaks():
    # peak resident memory over the import baseline, measured on this
    # machine (limits.py, a fresh process per size, numba's cache warm):
    # the estimate must not fall below any of them; the first solve of a
    # fresh install compiles the numba functions: 116 MB at n = 2000
    measured_stability = {2000: 42.5e6, 4000: 45.5e6, 8000: 51.3e6, 16000: 63.8e6}
    measured_stability.update({64000: 117.8e6, 128000: 215.6e6, 256000: 368.0e6})
    for cells, peak in measured_stability.items():
        need = limits.request_bytes("stability", n=cells, modes=6, check_2n=False)
        assert need >= peak, (cells, need, peak)
    assert limits.request_bytes("stability", n=2000, modes=6, check_2n=False) >= 116e6
    with_2n = {2000: 44.4e6, 8000: 57.0e6, 64000: 172.9e6, 250000: 504.9e6}
    for n, peak in with_2n.items():
        assert limits.request_bytes("stability", n=n, modes=6) >= peak
    assert limits.request_bytes("stability", n=4000, modes=200, check_2n=False) >= (
        111.6e6
    )
    assert limits.request_bytes("stability", n=64000, modes=60, check_2n=False) >= (
        395.8e6
    )
    # the modes' own part: 66.1 MB for 194 more modes at n = 4000
    more = limits.request_bytes("stability", n=4000, modes=200, check_2n=False)
    assert more - limits.request_bytes(
        "stability", n=4000, check_2n=False, modes=6
    ) >= (66.1e6)
    assert limits.request_bytes("branch", points=100_000, max_points=30) >= 73e6
    for cells, peak in {2000: 39.2e6, 8000: 49.0e6, 16000: 62.2e6}.items():
        need = limits.request_bytes("branch", points=201, max_points=10, cells=cells)
        assert need >= peak, (cells, need, peak)
    measured_relax = {(20_000, 331): 222e6, (20_000, 38): 43e6, (200_000, 1): 102e6}
    for (n, frames), peak in measured_relax.items():
        assert limits.request_bytes("relax", n=n, frames=frames) >= peak
    measured_sensitivity = {2000: 37.9e6, 8000: 45.0e6, 16000: 55.0e6}
    measured_sensitivity.update({64000: 103.8e6, 128000: 171.3e6})
    for cells, peak in measured_sensitivity.items():
        assert limits.request_bytes("sensitivity", n=cells, names=12) >= peak


def test_the_estimates_are_linear_in_the_cells():
    # the banded bordered LU is O(n): the sparse SuperLU path's estimate
    # grew as cells^1.8 (20 GB for stability at n = 20000, measured 3.4 GB
    # at 16000 cells); no request may cost more than 5 kB a cell past the
    # first solve (measured 1.05-1.6 kB a cell)
    for kind in ("stability", "sensitivity"):
        small = limits.request_bytes(kind, n=10_000, modes=6, check_2n=False)
        large = limits.request_bytes(kind, n=1_000_000, modes=6, check_2n=False)
        assert (large - small) / 990_000 <= 5e3, kind


def test_a_request_over_the_memory_available_is_refused(monkeypatch):
    monkeypatch.setattr(limits, "available_bytes", lambda: 1e9)
    limits.check_request("relax", "n=1000", n=1000, frames=1)  # 2 MB: fine
    with pytest.raises(SettingsError) as info:
        limits.check_request("relax", "n=400000", n=400_000, frames=200)
    msg = str(info.value)
    assert msg.startswith("relax: n=400000 would need about ")
    assert "of the 1 GB of memory available now" in msg


def test_stability_at_the_largest_n_is_refused_before_any_work():
    # n = 1e6 is allowed, but its 2n check is not: was found only after the
    # whole solve at n (and stability(n=500001) was killed by the OOM killer)
    start = time.perf_counter()
    with pytest.raises(SettingsError, match=r"n=1000000 is too large for the 2n"):
        granpde.stability(n=1_000_000)
    # the banded LU's memory is linear in n (about 1 GB at n = 500000), but
    # 50000 modes need 100001 ARPACK vectors of 1e6 entries: 0.8 TB
    with pytest.raises(SettingsError, match=r"would need about .* TB of memory"):
        granpde.stability(n=500_000, modes=50_000, check_convergence=False)
    assert time.perf_counter() - start < 5  # no solve (measured 0.01 s)


def test_stability_on_a_machine_without_the_memory_is_refused(monkeypatch):
    # n = 20000 was refused everywhere with the sparse LU's estimate (20 GB,
    # issue 24); with the banded LU it is about 0.2 GB: refused only where
    # that is not free, naming the 2n check's grid
    assert limits.request_bytes("stability", n=20_000, modes=6) < 0.5e9
    monkeypatch.setattr(limits, "available_bytes", lambda: 100e6)
    with pytest.raises(SettingsError, match=r"2n=40000 for the 2n check.*100 MB"):
        granpde.stability(n=20_000)


def test_stability_modes_must_be_an_integer_not_a_bool():
    # modes=True gave 1 mode
    with pytest.raises(SettingsTypeError, match=r"^stability: modes=True"):
        granpde.stability(modes=True)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["stability", "--n", "1e6"], ["n=1000000 is too large for the 2n check"]),
        (["stability", "--n", "5e5", "--modes", "5e4"], ["would need about"]),
        (["branch", "--name", "G", "--stop", "3", "--points", "5e7"], ["points="]),
        (
            ["branch", "--name", "G", "--stop", "3", "--points", "1e5"]
            + ["--max_points", "1e5"],
            ["points=100000 x max_points=100000 with grids of 128 cells would need"],
        ),
        (["relax", "--n", "1e6", "--max_frames", "1e5"], ["would need about"]),
    ],
)
def test_the_largest_sizes_are_refused_at_once_with_exit_2(
    tmp_path, capsys, args, words
):
    # was 8 GB and more, the OOM killer, or SuperLU's "Can't expand MemType"
    start = time.perf_counter()
    assert main([*args, "--out", str(tmp_path / "out")]) == 2
    assert time.perf_counter() - start < 1.0  # before the solver's imports
    one_line(capsys.readouterr().err, *words)
    assert not (tmp_path / "out").exists()


# --- moved from test_input_edges.py ---
#: the same wrong value given to every function that takes the quantity
_SAME_BAD_N = [
    ("RelaxSettings", lambda v: RelaxSettings(n=v), "n"),
    ("sensitivity", lambda v: granpde.sensitivity(n=v), "n"),
    ("stability", lambda v: granpde.stability(n=v), "n"),
    ("branch", lambda v: granpde.branch(None, "G", 3.0, stability_n=v), "stability_n"),
    ("branch", lambda v: granpde.branch(None, "G", 3.0, points=v), "points"),
    ("branch", lambda v: granpde.branch(None, "G", 3.0, max_points=v), "max_points"),
    ("stability", lambda v: granpde.stability(modes=v), "modes"),
]


@pytest.mark.parametrize(("owner", "call", "name"), _SAME_BAD_N)
@pytest.mark.parametrize("bad", [None, True, "30", 2.5])
def test_one_wrong_value_is_one_error_everywhere(owner, call, name, bad):
    if bad is None and name in ("n", "stability_n") and owner != "RelaxSettings":
        pytest.skip("None means the default n here (no growth rates: stability_n)")
    # stability(modes=True) gave 1 mode; branch(stability_n=128.0) raised a
    # raw TypeError after the whole branch; fit(free=None) a raw TypeError
    with pytest.raises(granpde.SettingsTypeError) as info:
        call(bad)
    text = str(info.value)
    assert f"{name}={bad!r} is not allowed: must be an integer" in text
    assert text.startswith(f"{owner}: {name}={bad!r} is not allowed: ")
