"""What an argument may be, checked before any work: its kind and range, and
the memory the request it makes needs.

One validation for every public function and the command line:

* :func:`integer`, :func:`real` and :func:`flag` check a value's kind and
  range and return it converted (numpy scalars and 0-d arrays count as
  numbers, integral floats as integers: ``1e3`` -> 1000; bools are not
  numbers, None and text are not numbers). A bad value raises
  :class:`SettingsError` (a ``ValueError``) with the message
  ``"owner: name=value is not allowed: must be ..."``; a value of the wrong
  kind raises :class:`SettingsTypeError`, which is a ``SettingsError`` and a
  ``TypeError`` too. The settings classes, :class:`~granpde.core.params.Params`,
  ``stability``, ``branch``, ``sensitivity`` and ``fit`` all check here.
* :func:`check_request` estimates the bytes a request needs from its sizes
  (:func:`request_bytes`: cells ``n``, eigen-``modes``, profile ``points``,
  branch points, data ``rows``, stored ``frames``) and refuses it, naming
  the values and the estimate, when it is above :data:`MAX_BYTES` or above
  the memory available now (``psutil.virtual_memory().available``), before
  any work: ``stability``, ``relax``, ``sensitivity``, ``fit`` and
  ``branch`` call it first, and the command line before it imports them.
  The bytes per unit are measured as the peak resident memory
  (``ru_maxrss``) over the import baseline at a few sizes (written beside
  each constant).

No numpy at the top and no granpde imports but the light errors module
(:class:`SettingsError` and :class:`SettingsTypeError` live in
:mod:`granpde.core.errors`, imported back here): this module is on the path
of ``granpde --help``.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

from .errors import SettingsError as SettingsError  # raised here, kept importable
from .errors import SettingsTypeError as SettingsTypeError
from .errors import format_bytes

__all__ = [
    "integer",
    "real",
    "flag",
    "plain",
    "check_request",
    "check_stability",
    "check_relax",
    "check_branch",
    "request_bytes",
    "BRANCH_TIME",
    "MAX_BYTES",
    "MAX_CELLS",
    "MAX_POINTS",
    "MAX_BRANCH_POINTS",
]


#: most cells of the relaxation's grid (``RelaxSettings.n``)
MAX_CELLS = 1_000_000
#: most points of a profile (scenes' ``points``, ``branch(points=)``)
MAX_POINTS = 100_000
#: most points on a branch (``branch(max_points=)``)
MAX_BRANCH_POINTS = 100_000
#: the default time budget of a branch in seconds (``branch(max_time=)``,
#: ``granpde branch --max_time``): a command that ends in under a minute
#: with its points so far, imports and files included
BRANCH_TIME = 30.0
#: the largest request granpde starts, whatever the machine has free (a
#: request above it is a typing error or needs a bigger machine on purpose)
MAX_BYTES = 64e9


def fail(name: str, value: Any, allowed: str, owner: str | None = None, *, kind=False):
    """Raise the one error of a bad value (:class:`SettingsTypeError` where
    ``kind``: the value is of the wrong kind)."""
    head = f"{owner}: " if owner else ""
    msg = f"{head}{name}={value!r} is not allowed: must be {allowed}"
    raise (SettingsTypeError if kind else SettingsError)(msg, name, value, allowed)


def plain(value: Any) -> Any:
    """numpy scalars and 0-d arrays (np.int64, np.float32, np.bool_,
    np.array(3.0)) as Python ones; tuples element by element."""
    # by module name, not isinstance(np.generic): no numpy import here
    if type(value).__module__ == "numpy" and getattr(value, "ndim", 0) == 0:
        if hasattr(value, "item"):
            return value.item()
    if isinstance(value, tuple):
        return tuple(plain(v) for v in value)
    return value


def is_real(value: Any) -> bool:
    """A real number that is not a bool (numpy's included, after :func:`plain`)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def integer(
    name: str,
    value: Any,
    lo: int,
    hi: int,
    owner: str | None = None,
    allowed: str | None = None,
) -> int:
    """``value`` as an int in [lo, hi]: integral floats pass (``1e3``), bools,
    None, text and fractions do not.

    Raises:
        SettingsTypeError: not an integer; SettingsError: out of range.
    """
    allowed = allowed or f"an integer in [{_bound(lo)}, {_bound(hi)}]"
    v = plain(value)
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if not isinstance(v, int) or isinstance(v, bool):
        fail(name, value, allowed, owner, kind=True)
    if not lo <= v <= hi:
        fail(name, value, allowed, owner)
    return v


def real(
    name: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    ends: str = "[]",
    owner: str | None = None,
    allowed: str | None = None,
) -> float:
    """``value`` as a finite float from ``lo`` to ``hi`` (``ends`` says which
    bounds are included); bools, None and text are not numbers.

    Raises:
        SettingsTypeError: not a real number; SettingsError: NaN, infinite
        or out of range.
    """
    if allowed is None:
        if math.isinf(lo) and math.isinf(hi):
            allowed = "a finite real number"
        else:
            allowed = f"a real number in {ends[0]}{_bound(lo)}, {_bound(hi)}{ends[1]}"
    v = plain(value)
    if not is_real(v):
        fail(name, value, allowed, owner, kind=True)
    v = float(v)
    low = lo <= v if ends[0] == "[" else lo < v
    high = v <= hi if ends[1] == "]" else v < hi
    if not (math.isfinite(v) and low and high):
        fail(name, value, allowed, owner)
    return v


def flag(name: str, value: Any, owner: str | None = None) -> bool:
    """``value`` if it is True or False (numpy's bool too).

    Raises:
        SettingsTypeError: anything else (None, 0, 1, "yes").
    """
    v = plain(value)
    if not isinstance(v, bool):
        fail(name, value, "True or False", owner, kind=True)
    return v


def _bound(x: float) -> str:
    """A bound as the messages write it: 4, 1000000, 0.5, 1e-06."""
    if isinstance(x, int) or (isinstance(x, float) and x.is_integer()):
        return str(int(x))
    return f"{x:g}"


# -- memory ------------------------------------------------------------------
# The bytes per unit below are the peak resident memory
# (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) of a fresh process per
# size, over the import baseline (266 MB with granpde's solver modules
# loaded: not counted, the estimates are of what a request adds), on the
# base case, at the sizes named, rounded up.
#
#: what the first solve in a process adds whatever its size: the numba
#: functions of fv_steady and banded loaded from numba's disk cache (or
#: compiled, on a fresh install or a changed source), ARPACK and the modules
#: the solvers import on first use: measured 37-43 MB at 2000 cells (the
#: ptc solve and its LU, stability, sensitivity, a finite-volume branch)
#: with the cache warm, 116 MB for stability at 2000 cells with an empty
#: ``NUMBA_CACHE_DIR`` (compiling; numba's cache is per source path, so a
#: new install compiles once); 150 MB is the margin
SOLVE_BYTES = 150e6
#: one cell of a stability request's grid (the 2n check's grid: 2n cells):
#: the ptc relaxation to the steady state, Newton's method, the banded
#: bordered LU of the steady Jacobian (fv_steady.SteadyJacobian, O(n)
#: since the banded path replaced the sparse SuperLU one, whose fill-in grew
#: as cells^1.8: 1029 MB at 8000 cells, 3419 MB at 16000) and ARPACK's
#: Krylov basis (20 vectors of 2n - 1, 8 for the 2n check's leading mode),
#: the left eigenvectors of the pseudo-time shares and the Dataset's 6
#: modes: measured 42.5, 45.5, 51.3, 63.8, 117.8, 215.6 and 368.0 MB over
#: the baseline at 2000, 4000, 8000, 16000, 64000, 128000 and 256000 cells
#: (1.2-1.5 kB a cell over the first solve's 40 MB; from 64000 cells with
#: tol=1e-6, as the default 1e-8 stalls there); the steady state and its LU
#: alone: 37.1, 41.8, 54.0 and 136.7 MB at 2000, 8000, 24000 and 128000
#: cells (0.8 kB a cell: at 128000 cells 137 of the 216 MB, the eigen-solve
#: and the 6 modes the other 79); with the 2n check 44.4, 57.0, 172.9 and
#: 504.9 MB at n = 2000, 8000, 64000 and 250000 (1.0-1.35 kB a cell of the
#: 2n grid); 3 kB is the margin
STABILITY_CELL_BYTES = 3_000
#: one eigenvector entry of a stability request (modes x (2n - 1)), beyond
#: the 6 modes of ``STABILITY_CELL_BYTES``: ARPACK's 2 modes + 1 Krylov
#: vectors (float64), the complex eigenvectors, their normalised copies and
#: the Dataset's four mode arrays (real and imaginary U_mode and phi_mode):
#: measured 45.5 and 111.6 MB over the baseline at n = 4000 with 6 and 200
#: modes (43 bytes an entry of the 194 more: at 200 modes these are 17 kB
#: a cell, ten times the rest of the request), 117.8 and 395.8 MB at n =
#: 64000 with 6 and 60 (40 bytes an entry); 64 is the margin
MODE_ENTRY_BYTES = 64
#: one cell of a relaxation (its state, banded Jacobian and work arrays):
#: measured 0.5 kB a cell at n = 200000 (ptc); 1 kB is the margin
RELAX_CELL_BYTES = 1_000
#: one stored value of a frame (U or phi at a cell, float64, in the
#: trajectory and its Dataset and NetCDF copies): measured 222 MB for 331
#: frames at n = 20000 (17 bytes a value); 32 is the margin
FRAME_CELL_BYTES = 32
#: one value of a branch's stored profiles (U and phi at ``points`` y for
#: each of ``max_points`` points, in the rows, the Dataset, its NetCDF bytes
#: and the figure): measured 73 MB for 6e6 values (points = 100000, 30
#: points: 12 bytes a value); 32 is the margin
POINT_VALUE_BYTES = 32
#: one cell of a sensitivity request by all twelve parameters (the steady
#: state and its banded bordered LU as for stability, one solve per
#: parameter, the Dataset's dU_dp, dphi_dp and their normalised forms:
#: 4 x 12 values a cell): measured 37.9, 45.0, 55.0, 103.8 and 171.3 MB
#: over the baseline at 2000, 8000, 16000, 64000 and 128000 cells (1.05-1.2
#: kB a cell over the first solve's; the sparse SuperLU path took 110, 293
#: and 1126 MB at 2000, 4000 and 8000 cells); 2.5 kB is the margin; fewer
#: parameters are counted
#: as twelve (the LU and the steady state do not shrink with them)
SENSITIVITY_CELL_BYTES = 2_500
#: one cell of a finite-volume branch (the steady state and the banded
#: bordered LU of each point's Newton corrector and tangent, the stored
#: states; the growth rates' grid costs a stability request's cell): measured
#: 39.2, 49.0 and 62.2 MB over the baseline at 2000, 8000 and 16000 cells
#: (G to 3, 10 points: 1.6 kB a cell over the first solve's); 3 kB is the
#: margin
BRANCH_CELL_BYTES = 3_000
#: one data row of a fit (interpolation matrix, residuals, Jacobian row of
#: each free parameter): 200 bytes
ROW_BYTES = 200
#: fraction of the available memory a request may take (the rest: the
#: interpreter's baseline, other processes, the estimate's error)
AVAILABLE_FRACTION = 0.8
#: the fraction for the results of a study (``kind="study"``), which are held
#: in the client while the workers compute beside it
STUDY_FRACTION = 0.5


def request_bytes(kind: str, **sizes: Any) -> float:
    """The bytes a request of ``kind`` adds to the interpreter, from its sizes.

    Args:
        kind: ``"stability"`` (``n``, ``modes``, ``check_2n``), ``"relax"``
            (``n``, ``frames``), ``"sensitivity"`` (``n``, ``names``),
            ``"fit"`` (``n``, ``rows``, ``free``), ``"branch"``
            (``points``, ``max_points``, ``cells``: the growth rates' or the
            finite-volume grid, 0 if none) or ``"study"`` (``cases``,
            ``case_bytes``: a sweep's results, by the study's own estimate
            per case).
        sizes: the sizes of the request.
    """
    g = sizes.get
    if kind == "stability":
        cells = 2 * g("n") if g("check_2n", True) else g("n")
        modes = MODE_ENTRY_BYTES * max(0, g("modes") - 6) * 2 * g("n")
        return SOLVE_BYTES + STABILITY_CELL_BYTES * cells + modes
    if kind == "relax":
        n = g("n")
        return RELAX_CELL_BYTES * n + FRAME_CELL_BYTES * g("frames", 1) * 2 * n
    if kind == "sensitivity":
        return SOLVE_BYTES + SENSITIVITY_CELL_BYTES * g("n")
    if kind == "fit":
        n, rows, free = g("n"), g("rows", 0), g("free", 1)
        solves = SOLVE_BYTES + SENSITIVITY_CELL_BYTES * n
        return solves + ROW_BYTES * rows * (1 + free)
    if kind == "study":  # a sweep's or stress run's results, held at once
        return float(g("cases")) * float(g("case_bytes"))
    if kind == "branch":
        profiles = POINT_VALUE_BYTES * 2 * g("points") * g("max_points")
        cells = g("cells", 0)
        return profiles + (SOLVE_BYTES + BRANCH_CELL_BYTES * cells if cells else 0.0)
    msg = f"request_bytes: unknown kind {kind!r}"
    raise TypeError(msg)


def available_bytes() -> float:
    """The memory available now (``psutil.virtual_memory().available``)."""
    import psutil  # light, but only where a size is checked

    return float(psutil.virtual_memory().available)


def check_request(kind: str, what: str, **sizes: Any) -> float:
    """The one check of a request's size: refuse it when its estimate
    (:func:`request_bytes`) exceeds :data:`MAX_BYTES` or
    :data:`AVAILABLE_FRACTION` of the memory available now. Light (no
    numpy), so the command line calls it before it imports the solvers.

    Args:
        kind: the request, as :func:`request_bytes` takes it; also the name
            in the message (``"stability"``).
        what: the values that set the size, as the message shows them
            (``"n=1000000 (2n=2000000 for the 2n check), modes=6"``).
        sizes: the sizes, as :func:`request_bytes` takes them.

    Returns:
        the estimate in bytes.

    Raises:
        SettingsError: over a limit; the message names the values, the
            estimate and the limit.
    """
    need = request_bytes(kind, **sizes)
    if need > MAX_BYTES:
        limit = f"granpde's limit of {format_bytes(MAX_BYTES)} (limits.MAX_BYTES)"
    else:
        free = available_bytes()
        share = STUDY_FRACTION if kind == "study" else AVAILABLE_FRACTION
        if need <= share * free:
            return need
        limit = f"{share:.0%} of the {format_bytes(free)} of memory available now"
    msg = (
        f"{kind}: {what} would need about {format_bytes(need)} of memory, more than "
        f"{limit}; choose smaller sizes"
    )
    raise SettingsError(msg, what, None, f"at most {format_bytes(MAX_BYTES)}")


def check_stability(n: int, modes: Any, check_2n: bool) -> int:
    """A stability request's sizes, before any work: ``modes`` (returned as
    an int), the 2n check's grid against :data:`MAX_CELLS`, and the memory
    of the whole request (the 2n grid included).

    Args:
        n: the cells (already checked, as ``RelaxSettings.n``).
        modes: the eigenvalues asked for.
        check_2n: whether the 2n check runs.

    Raises:
        SettingsError: a bad ``modes``, a 2n beyond :data:`MAX_CELLS`, or a
            request over the memory limit.
    """
    modes = integer(
        "modes",
        modes,
        1,
        2 * n - 4,
        "stability",
        f"an integer in [1, {2 * n - 4}] at n={n}",
    )
    what = f"n={n}, modes={modes}"
    if check_2n:
        if 2 * n > MAX_CELLS:  # was found only after the whole solve at n
            msg = (
                f"stability: n={n} is too large for the 2n check (2n={2 * n} > "
                f"{MAX_CELLS}, the largest n): n <= {MAX_CELLS // 2}, or "
                "check_convergence=False"
            )
            raise SettingsError(msg, "n", n, f"<= {MAX_CELLS // 2}")
        what = f"n={n} (2n={2 * n} for the 2n check), modes={modes}"
    check_request("stability", what, n=n, modes=modes, check_2n=check_2n)
    return modes


def check_relax(n: int, frames: int) -> float:
    """A relaxation's memory (``n`` cells, at most ``frames`` stored frames),
    before any work.

    Raises:
        SettingsError: over the memory limit.
    """
    what = f"n={n} with up to {frames} frames" if frames > 1 else f"n={n}"
    return check_request("relax", what, n=n, frames=frames)


def check_branch(points: Any, max_points: Any, cells: int) -> tuple[int, int]:
    """A branch's sizes, before any work: ``points`` and ``max_points``
    (returned as ints) and the memory of its stored profiles and grids
    (``cells``: the growth rates' or finite-volume grid, 0 if none).

    Raises:
        SettingsError: a bad value, or a request over the memory limit.
    """
    points = integer("points", points, 3, MAX_POINTS, "branch")
    max_points = integer("max_points", max_points, 2, MAX_BRANCH_POINTS, "branch")
    what = f"points={points} x max_points={max_points}"
    if cells:
        what += f" with grids of {cells} cells"
    check_request("branch", what, points=points, max_points=max_points, cells=cells)
    return points, max_points
