"""The result of a branch: its Dataset, the rows of its points (profiles,
the measures that sweeps record), its attributes and the leading growth
rate of every point.
"""

from __future__ import annotations

import warnings

import numpy as np
import xarray as xr

from ...core.errors import NumericalError
from ...core.params import (
    PhysicalRangeWarning,
)
from ...io.netcdf import dimensionless, param_attrs, var_attrs
from ...io.rows import row_attrs
from ...relaxation import discretization as disc
from ...relaxation import fv_steady as fv
from ...relaxation.grid import cell_centres, faces, interleave
from ...settings.relax import RelaxSettings
from ..linear_stability import spectrum
from .base import _name
from .fast import _peak
from .finite_volume import FiniteVolumeSteady, _grid_cells

__all__ = []


def _dataset(p, name, start, stop, y, fast, segments, problem, stability_n, at, budget):
    """The branch Dataset from the fast points and the traced segments."""
    # the profiles on the growth rates' grid too, where they are asked for
    # (a cell-centred grid that is not the branch's own)
    same = isinstance(problem, FiniteVolumeSteady) and problem.n == stability_n
    rows = _Rows(problem, y, None if same else stability_n)
    # the last fast point is the first of the traced segments, if any
    for pt in fast[:-1] if segments else fast:
        problem.problem = pt.mesh
        rows.add(pt.z, pt.value, pt.arclength, pt.error)
    offset = fast[-1].arclength if fast else 0.0
    for k, (mesh_problem, res) in enumerate(segments):
        if mesh_problem is not None:
            problem.problem = mesh_problem  # the segment's mesh
        # a segment that ends in a re-mesh hands its last point over to the
        # next one, which starts there, re-solved on its new mesh
        end = res.p.size - 1 if k < len(segments) - 1 else res.p.size
        start_pos = len(rows.values)
        for i in range(end):
            z, value = res.z[i], float(res.p[i])
            error = problem.error_estimate(z, at(value))
            rows.add(z, value, offset + float(res.arclength[i]), error)
        for idx, fold in zip(res.fold_index, res.folds, strict=True):
            rows.folds[start_pos + int(idx)] = True
            rows.fold_values.append(float(fold))
        if res.p.size:
            offset += float(res.arclength[-1])  # to the hand-over point
    rates = _growth_rates(rows, at, stability_n, same, budget)
    coords = {
        "point": (
            "point",
            np.arange(len(rows.values)),
            {"long_name": "point number along the branch"},
        ),
        "y": ("y", y, var_attrs("y")),
    }
    data = rows.variables(name)
    if rates is not None:
        data["growth_rate"] = (
            "point",
            rates,
            dimensionless(
                f"leading growth rate of the relaxation (n = {stability_n}); "
                "< 0: stable"
            ),
        )
    if np.any(np.isfinite(rows.errors)):
        data["error_estimate"] = (
            "point",
            np.array(rows.errors),
            dimensionless("error estimate of the steady profiles"),
        )
    attrs = _attrs(p, name, start, stop, problem, rows.fold_values)
    return xr.Dataset(data, coords=coords, attrs=attrs)


class _Rows:
    """The columns of a branch Dataset, one row per point (internal)."""

    def __init__(self, problem, y: np.ndarray, grid_n: int | None = None):
        self.problem, self.y = problem, y
        self.values, self.arcs, self.Us, self.phis = [], [], [], []
        self.folds, self.fold_values, self.errors = [], [], []
        self.peaks, self.states = [], []
        # the profiles as interleaved unknowns on grid_n cells (or None)
        self.grid = None if grid_n is None else (cell_centres(grid_n), faces(grid_n))
        self.sampled: list[np.ndarray] = []
        peak = getattr(problem, "peak", None)
        if not callable(peak):
            peak = lambda z, y, U: _peak(problem, z, y, U)  # noqa: E731
        self.peak = peak

    def add(self, z, value: float, arclength: float, error: float) -> None:
        """A point: its state on the problem's current mesh, parameter value,
        arclength and error estimate."""
        U, phi = self.problem.profiles(z, self.y)
        self.values.append(value)
        self.arcs.append(arclength)
        self.Us.append(U)
        self.phis.append(phi)
        self.folds.append(False)
        self.errors.append(error)
        self.peaks.append(self.peak(z, self.y, U))
        self.states.append(z)
        if self.grid is not None:
            centres, face = self.grid
            self.sampled.append(
                interleave(
                    self.problem.profiles(z, centres)[1],
                    self.problem.profiles(z, face)[0],
                )
            )

    def variables(self, name: str) -> dict:
        """The data variables along ``point`` (no growth rates, no estimates)."""
        n = self.y.size
        Us = np.array(self.Us).reshape(-1, n)
        phis = np.array(self.phis).reshape(-1, n)
        peaks = np.array(self.peaks, dtype=float).reshape(-1, 2)  # (U, y)
        return {
            name: ("point", np.array(self.values), var_attrs(name)),
            "arclength": (
                "point",
                np.array(self.arcs),
                dimensionless(
                    "arclength along the branch (norm: rms of the unknowns and "
                    "the parameter)"
                ),
            ),
            "U": (("point", "y"), Us, var_attrs("U")),
            "phi": (("point", "y"), phis, var_attrs("phi")),
            "peak_U": ("point", peaks[:, 0], row_attrs("peak_U")),
            "y_peak_U": ("point", peaks[:, 1], row_attrs("y_peak_U")),
            "phi_bottom": ("point", phis[:, 0], row_attrs("phi_bottom")),
            "phi_top": ("point", phis[:, -1], row_attrs("phi_top")),
            "fold": (
                "point",
                np.array(self.folds, dtype=bool),
                {"long_name": "a fold (turning point) between this point and the next"},
            ),
        }


def _attrs(p, name, start, stop, problem, fold_values) -> dict:
    """The global attributes of a converged branch."""
    attrs = {
        "title": f"granpde branch of steady states in {name}",
        **param_attrs(p),
        "solver": f"granpde (branch: pseudo-arclength continuation, {_name(problem)})",
        "parameter": name,
        "start": start,
        "stop": stop,
        "method": _name(problem),
        "fold_count": len(fold_values),
        "status": "converged",
        "converged": 1,
    }
    if isinstance(problem, FiniteVolumeSteady):
        attrs["n"] = problem.n
    if fold_values:
        attrs["fold_values"] = np.array(fold_values)
    return attrs


def _growth_rates(rows: _Rows, at, stability_n, same: bool, budget):
    """Leading growth rate at each point: the shift-invert spectrum at the
    finite-volume steady state on ``stability_n`` cells (the branch's own
    state where it is one on that grid, ``same``); NaN where that fails.

    The state comes from Newton's method started from the point's profiles
    on that grid plus the discretisation's difference to them at the last
    point (smooth along the branch, so the start is about the grid's error
    times the step off, against a neighbour's 2e-3 to 2e-2 on the base case's
    branch in alpha: 3-4 factorisations a point instead of 5-6); from the
    profiles alone at the first point or where phi would be 0 or below.
    NaN from where the ``budget`` is spent on.
    """
    if stability_n is None or not rows.values:
        return None
    out = np.full(len(rows.values), np.nan)
    s = _grid_cells("stability_n", stability_n)
    with warnings.catch_warnings():
        # phi outside [0, 1] is the branch's own check, one warning for all
        # points (_check_physical), not one per relaxation of a growth rate
        warnings.simplefilter("ignore", PhysicalRangeWarning)
        _fill_rates(out, rows, at, s, same, budget)
    return out


def _fill_rates(out, rows: _Rows, at, s: RelaxSettings, same: bool, budget) -> None:
    """The growth rates of :func:`_growth_rates` into ``out``."""
    shift = None  # the last point's finite-volume state minus its profiles
    for j, v in enumerate(rows.values):
        if budget.spent(1.0):
            break
        q = at(v)
        try:
            if same:
                z = rows.states[j]
            else:
                guess = rows.sampled[j]
                if shift is not None and np.all(guess[0::2] + shift[0::2] > 0):
                    guess = guess + shift
                z = fv.steady_state(q, s, guess).z
                shift = z - rows.sampled[j]
            out[j] = spectrum(z, disc.coefficients(q), 1, share=False).leading.real
        except (NumericalError, ArithmeticError):
            shift = None
