"""Steady boundary-value solver: the project's accuracy reference.

The fully developed flow solves (see ``docs/model.md``)::

    d(tau)/dy + phi G sin(alpha) = 0,     d(Tyy)/dy - phi G cos(alpha) = 0,
    U(-1) = U(1) = 0,                     (1/2) * integral of phi over [-1, 1] = N.

As a first-order system in z = [U, U', phi, Q] with Q(y) = integral of phi from -1
to y, the two balances are a 2x2 linear system for (U'', phi') whose determinant
never vanishes for 2 M1 + M2 >= 0. The mean constraint becomes the two boundary
conditions Q(-1) = 0, Q(1) = 2 N, so no unknown parameter is needed. The system
is handed to :func:`scipy.integrate.solve_bvp` (4th-order collocation, the Python
counterpart of the paper's bvp4c) with the exact Jacobian built from the
constitutive derivatives of :mod:`granpde.model`.

Hard cases (S in the thousands, strong normal stresses, steep compaction) are
reached by continuation from easier parameters, transparently to the caller.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numba
import numpy as np
import xarray as xr
from scipy.integrate import solve_bvp

from . import model
from .params import Params

__all__ = ["solve_steady", "SteadyStateError", "steady_rhs", "steady_jacobian"]

#: mesh of the first guess; fine enough for the base case to converge directly
_GUESS_NODES = 41

#: parameters pulled towards these "easy" values to start a continuation
_EASY = {"S": 100.0, "c_normal": 3.0, "Br": -10.0, "k": 10.0, "G": 2.5}
#: parameters continued in log space (positive scales) rather than linearly
_LOG_CONTINUED = ("S", "k", "G")


class SteadyStateError(RuntimeError):
    """The steady boundary-value problem could not be solved.

    Attributes:
        params: the parameters of the failed solve.
        reason: scipy's message or the continuation's failure.
    """

    def __init__(self, params: Params, reason: str):
        self.params = params
        self.reason = reason
        super().__init__(f"solve_steady did not converge for {params!r}: {reason}")


def _coefficients(p: Params) -> tuple[float, ...]:
    return (p.B31, p.B32, p.k, p.Bp, p.Br, p.c_normal, p.S, p.phi_c, p.g_x, p.g_y)


def steady_rhs(y: np.ndarray, z: np.ndarray, p: Params) -> np.ndarray:
    """Right-hand side of the first-order system ``z' = f(y, z)``."""
    return _rhs(z, _coefficients(p))[0]


def _rhs(z, coef):
    B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = coef
    w, phi = z[1], z[2]
    t = model.tau_derivs(w, phi, B31, B32, k)
    T = model.Tyy_derivs(w, phi, Bp, Br, c, S, phi_c)
    a, b, cc, d = t[1], t[2], T[1], T[2]
    det = a * d - b * cc
    rx, ry = -phi * gx, phi * gy  # A [w', phi'] = [rx, ry]
    dw = (d * rx - b * ry) / det
    dphi = (a * ry - cc * rx) / det
    f = np.empty_like(z)
    f[0] = w
    f[1] = dw
    f[2] = dphi
    f[3] = phi
    return f, (t, T, a, b, cc, d, det, dw, dphi)


def steady_jacobian(y: np.ndarray, z: np.ndarray, p: Params) -> np.ndarray:
    """Exact Jacobian ``df/dz`` of :func:`steady_rhs`, shape (4, 4, m)."""
    return _jac(z, _coefficients(p))


def _jac(z, coef, cache=None):
    gx, gy = coef[8], coef[9]
    if cache is None:
        cache = _rhs(z, coef)[1]
    t, T, a, b, cc, d, det, dw, dphi = cache
    # d[x]/dv = A^-1 (d[rhs]/dv - dA/dv x) for v in (w, phi)
    rw0 = -(t[3] * dw + t[4] * dphi)
    rw1 = -(T[3] * dw + T[4] * dphi)
    rp0 = -gx - (t[4] * dw + t[5] * dphi)
    rp1 = gy - (T[4] * dw + T[5] * dphi)
    jac = np.zeros((4, 4, z.shape[1]))
    jac[0, 1] = 1.0
    jac[3, 2] = 1.0
    jac[1, 1] = (d * rw0 - b * rw1) / det
    jac[2, 1] = (a * rw1 - cc * rw0) / det
    jac[1, 2] = (d * rp0 - b * rp1) / det
    jac[2, 2] = (a * rp1 - cc * rp0) / det
    return jac


def _bc(za, zb, N):
    return np.array([za[0], zb[0], za[3], zb[3] - 2.0 * N])


def _bc_jac(za, zb):
    ja = np.zeros((4, 4))
    jb = np.zeros((4, 4))
    ja[0, 0] = jb[1, 0] = ja[2, 3] = jb[3, 3] = 1.0
    return ja, jb


def _first_guess(p: Params) -> tuple[np.ndarray, np.ndarray]:
    """Uniform phi = N and the Newtonian-like velocity it implies."""
    y = np.linspace(-1.0, 1.0, _GUESS_NODES)
    mu = 2 * (p.N + p.N**2) * (p.B31 + p.B32)
    U = p.N * p.g_x * (1 - y**2) / (2 * mu)
    z = np.array([U, -p.N * p.g_x * y / mu, np.full_like(y, p.N), p.N * (y + 1)])
    return y, z


@numba.njit(cache=True, error_model="numpy")
def _scaled_system(z, coef, scale, f, jac, want_jac):
    """Compiled right-hand side (and Jacobian) in the scaled state.

    The state is [U/s, U'/s, phi, Q] with s a velocity scale, so that all four
    components are of order one and ``solve_bvp``'s tolerance means the same
    relative accuracy for slow and fast flows. Same equations as :func:`_rhs`.
    """
    B31, B32, k, Bp, Br, c, S, phi_c, gx, gy = coef
    for i in range(z.shape[1]):
        w = scale * z[1, i]
        phi = z[2, i]
        t = model.tau_derivs(w, phi, B31, B32, k)
        T = model.Tyy_derivs(w, phi, Bp, Br, c, S, phi_c)
        a, b, cc, d = t[1], t[2], T[1], T[2]
        det = a * d - b * cc
        rx, ry = -phi * gx, phi * gy
        dw = (d * rx - b * ry) / det
        dphi = (a * ry - cc * rx) / det
        f[0, i] = z[1, i]
        f[1, i] = dw / scale
        f[2, i] = dphi
        f[3, i] = phi
        if want_jac:
            rw0 = -(t[3] * dw + t[4] * dphi)
            rw1 = -(T[3] * dw + T[4] * dphi)
            rp0 = -gx - (t[4] * dw + t[5] * dphi)
            rp1 = gy - (T[4] * dw + T[5] * dphi)
            jac[0, 1, i] = 1.0
            jac[3, 2, i] = 1.0
            jac[1, 1, i] = (d * rw0 - b * rw1) / det
            jac[2, 1, i] = scale * (a * rw1 - cc * rw0) / det
            jac[1, 2, i] = (d * rp0 - b * rp1) / det / scale
            jac[2, 2, i] = (a * rp1 - cc * rp0) / det


_NO_JAC = np.zeros((4, 4, 1))


class _Solution:
    """A ``solve_bvp`` result mapped back from the scaled state."""

    def __init__(self, sol, scale: float):
        self.status, self.message = sol.status, sol.message
        self.rms_residuals = sol.rms_residuals
        self.x = sol.x
        self._sol, self._unscale = sol.sol, np.array([scale, scale, 1.0, 1.0])[:, None]
        self.y = sol.y * self._unscale
        self.yp = sol.yp * self._unscale

    def sol(self, x, nu=0):
        return self._sol(x, nu) * self._unscale


def _guess_from(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """First guess [U, U', phi, Q] on the mesh of a previous steady result."""
    from scipy.interpolate import CubicHermiteSpline

    for name in ("U", "dU_dy", "phi", "dphi_dy"):
        if name not in ds or ds[name].dims != ("y",):
            msg = f"initial must be a solve_steady Dataset with {name}(y)"
            raise ValueError(msg)
    y = ds["y"].values
    phi = ds["phi"].values
    Q = CubicHermiteSpline(y, phi, ds["dphi_dy"].values).antiderivative()(y)
    return y, np.array([ds["U"].values, ds["dU_dy"].values, phi, Q])


def _solve_once(p, y0, z0, tol, max_nodes):
    coef = np.array(_coefficients(p))
    z0 = np.ascontiguousarray(z0, dtype=float)
    scale = float(np.max(np.abs(z0[0])))
    scale = scale if scale > 0 else 1.0
    zs = z0 / np.array([scale, scale, 1.0, 1.0])[:, None]

    def fun(y, z):
        f = np.empty_like(z)
        _scaled_system(z, coef, scale, f, _NO_JAC, False)
        return f

    def fun_jac(y, z):
        f = np.empty_like(z)
        jac = np.zeros((4, 4, z.shape[1]))
        _scaled_system(z, coef, scale, f, jac, True)
        return jac

    with np.errstate(all="ignore"):
        sol = solve_bvp(
            fun,
            lambda za, zb: _bc(za, zb, p.N),
            y0,
            zs,
            fun_jac=fun_jac,
            bc_jac=lambda za, zb: _bc_jac(za, zb),
            tol=tol,
            max_nodes=max_nodes,
        )
    return _Solution(sol, scale)


#: nodes of a re-distributed mesh, and the mesh size a single solve may reach
#: before it is re-meshed
_REMESH_NODES = 1500
_STAGE_NODES = 10_000


def _remesh(sol, n_nodes: int = _REMESH_NODES) -> tuple[np.ndarray, np.ndarray]:
    """A new mesh equidistributing the curvature of phi and U, with the solution.

    ``solve_bvp`` only ever adds nodes. When the solution's features move during
    the Newton iteration (a compaction front settling into place), nodes pile up
    where the front used to be, and steep cases (S = 3000) end with 170,000
    nodes. Re-solving from this mesh, built from the current iterate, needs about
    2,000.
    """
    x = np.union1d(sol.x, np.linspace(-1.0, 1.0, 4001))
    dz = sol.sol(x, 1)
    umax = max(float(np.max(np.abs(sol.y[0]))), 1e-300)
    d2phi = np.gradient(dz[2], x)
    d2U = np.gradient(dz[0], x) / umax
    monitor = 1.0 + np.abs(d2phi) ** 0.25 + np.abs(d2U) ** 0.25
    monitor = np.where(np.isfinite(monitor), monitor, 1.0)
    cum = np.concatenate(
        [[0.0], np.cumsum(0.5 * (monitor[1:] + monitor[:-1]) * np.diff(x))]
    )
    xn = np.unique(np.interp(np.linspace(0.0, cum[-1], n_nodes), cum, x))
    xn[0], xn[-1] = -1.0, 1.0
    return xn, sol.sol(xn)


def _solve_remeshed(p, y0, z0, tol, max_nodes, *, full: bool = False):
    """Solve, re-meshing from the last iterate whenever the mesh grows too large.

    Each attempt may grow the mesh to ``_STAGE_NODES``; with ``full`` a last
    attempt may use all of ``max_nodes`` (expensive: kept for the final solve).
    """
    budget = min(max_nodes, _STAGE_NODES)
    sol = _solve_once(p, y0, z0, tol, budget)
    for _ in range(3):
        if _ok(sol) or sol.status != 1 or not np.all(np.isfinite(sol.y)):
            break
        sol = _solve_once(p, *_remesh(sol), tol, budget)
    if full and not _ok(sol) and budget < max_nodes and np.all(np.isfinite(sol.y)):
        sol = _solve_once(p, *_remesh(sol), tol, max_nodes)
    return sol


def _ok(sol) -> bool:
    return sol.status == 0 and bool(np.all(np.isfinite(sol.y)))


def _interpolate(easy: Params, target: Params, s: float) -> Params:
    changes = {}
    for name in ("S", "k", "G", "Br", "M1", "M2"):
        a, b = getattr(easy, name), getattr(target, name)
        if a == b:
            continue
        if name in _LOG_CONTINUED and a > 0 and b > 0:
            changes[name] = math.exp((1 - s) * math.log(a) + s * math.log(b))
        else:
            changes[name] = (1 - s) * a + s * b
    return target.replace(**changes) if changes else target


def _easy_params(p: Params) -> Params:
    """A nearby parameter set that converges from the first guess."""
    changes = {}
    if p.S > _EASY["S"]:
        changes["S"] = _EASY["S"]
    if p.k > _EASY["k"]:
        changes["k"] = _EASY["k"]
    if p.G > _EASY["G"]:
        changes["G"] = _EASY["G"]
    if p.Br < _EASY["Br"]:
        changes["Br"] = _EASY["Br"]
    if p.c_normal > _EASY["c_normal"]:
        # keep M1 (it enters only N1); lower M2 so that 2 M1 + M2 = 3
        changes["M2"] = _EASY["c_normal"] - 2 * p.M1
    return p.replace(**changes)


def _continue(p, tol, max_nodes, min_step=1 / 64, max_steps=24):
    """Solve ``p`` by continuation from :func:`_easy_params`; returns (sol, steps).

    Gives up after ``max_steps`` solves or when the step falls below ``min_step``:
    each failed solve near the node limit is expensive.
    """
    easy = _easy_params(p)
    if easy == p:
        return None, 0
    sol = _solve_remeshed(easy, *_first_guess(easy), max(tol, 1e-4), max_nodes)
    if not _ok(sol):
        return None, 0
    s, step, steps = 0.0, 0.25, 1
    while s < 1.0:
        s_try = min(1.0, s + step)
        trial = _interpolate(easy, p, s_try)
        # continuation steps are solved loosely (1e-4); the target is refined below
        start = _remesh(sol) if sol.x.size > 2 * _REMESH_NODES else (sol.x, sol.y)
        new = _solve_remeshed(trial, *start, max(tol, 1e-4), max_nodes)
        steps += 1
        if steps > max_steps:
            return None, steps
        if _ok(new):
            s, sol, step = s_try, new, min(2 * step, 1.0)
        else:
            step /= 2
            if step < min_step:
                return None, steps
    return sol, steps


def solve_steady(
    params: Params | None = None,
    *,
    tol: float = 1e-7,
    max_nodes: int = 200_000,
    y: Sequence[float] | np.ndarray | None = None,
    continuation: bool = True,
    initial: xr.Dataset | None = None,
) -> xr.Dataset:
    """Solve the steady fully developed flow.

    Args:
        params: the dimensionless parameters (default: the figures' base case).
        tol: ``solve_bvp`` tolerance on the relative collocation residual of
            the scaled state [U/s, U'/s, phi, Q] (s a velocity scale), so it
            means the same relative accuracy for slow and fast flows. At the
            default 1e-7 the max error is below 1e-8 in U/max(U) and in phi on
            the paper's figure cases (``benchmarks/steady.py``).
        max_nodes: largest mesh ``solve_bvp`` may build.
        y: points in [-1, 1] at which to report the profiles (default: the
            solver's own mesh), evaluated with the solver's C1 interpolant.
        continuation: if a direct solve fails, continue from easier parameters.
        initial: a previous :func:`solve_steady` result (e.g. a neighbouring
            member of a sweep) used as first guess and first mesh; faster when
            the parameters are close. Falls back to the default start if it
            does not converge.

    Returns:
        Dataset on coordinate ``y`` with ``U``, ``phi``, ``dU_dy``, ``dphi_dy``,
        ``viscosity``, ``tau``, ``Tyy``, ``N1``, ``N2``, ``h`` and every
        parameter, the solver settings and diagnostics in ``attrs``.

    Raises:
        SteadyStateError: no converged solution; nothing is returned.
        ValueError: bad options.
    """
    p = Params() if params is None else params
    if not isinstance(p, Params):
        msg = f"params must be a granpde.Params, got {type(p).__name__}"
        raise TypeError(msg)
    if not (0 < tol < 1):
        msg = f"tol={tol!r} must lie in (0, 1)"
        raise ValueError(msg)
    if int(max_nodes) < _GUESS_NODES:
        msg = f"max_nodes={max_nodes!r} must be at least {_GUESS_NODES}"
        raise ValueError(msg)

    start = time.perf_counter()
    sol = None
    if initial is not None:
        sol = _solve_remeshed(p, *_guess_from(initial), tol, max_nodes)
    if sol is None or not _ok(sol):
        sol = _solve_remeshed(p, *_first_guess(p), tol, max_nodes)
    direct = sol
    steps = 0
    if not _ok(sol) and continuation:
        cont, steps = _continue(p, tol, max_nodes)
        if cont is not None:
            sol = _solve_remeshed(p, *_remesh(cont), tol, max_nodes, full=True)
    if not _ok(sol) and direct.status == 1 and np.all(np.isfinite(direct.y)):
        # last resort: the direct attempt with the whole node budget
        sol = _solve_once(p, *_remesh(direct), tol, max_nodes)
    if not _ok(sol):
        reason = f"{sol.message} (status {sol.status}, {sol.x.size} nodes"
        if steps:
            reason += f", after {steps} continuation steps"
        reason += ")"
        raise SteadyStateError(p, reason)
    elapsed = time.perf_counter() - start

    if y is None:
        yy, z = sol.x, sol.y
        dz = sol.yp
    else:
        yy = np.asarray(y, dtype=float)
        if yy.ndim != 1 or yy.min() < -1 or yy.max() > 1 or np.any(np.diff(yy) <= 0):
            msg = "y must be an increasing 1D array of points in [-1, 1]"
            raise ValueError(msg)
        z = sol.sol(yy)
        dz = sol.sol(yy, 1)
    settings = {
        "solver": "scipy.integrate.solve_bvp",
        "tol": tol,
        "nodes": int(sol.x.size),
        "max_residual": float(np.max(sol.rms_residuals)),
        "continuation_steps": steps,
        "converged": 1,
        "wall_time": elapsed,
    }
    return make_profile_dataset(p, yy, z[0], z[2], dz[0], dz[2], settings)


def make_profile_dataset(
    p: Params,
    y: np.ndarray,
    U: np.ndarray,
    phi: np.ndarray,
    dU_dy: np.ndarray,
    dphi_dy: np.ndarray | None,
    settings: dict,
) -> xr.Dataset:
    """Profiles and derived fields on one coordinate ``y`` as a CF-style Dataset."""
    from .storage import derived_fields, param_attrs, var_attrs

    data = {"U": U, "phi": phi, "dU_dy": dU_dy}
    if dphi_dy is not None:
        data["dphi_dy"] = dphi_dy
    data.update(derived_fields(p, dU_dy, phi))
    ds = xr.Dataset(
        {
            name: ("y", np.asarray(v, dtype=float), var_attrs(name))
            for name, v in data.items()
        },
        coords={"y": ("y", np.asarray(y, dtype=float), var_attrs("y"))},
    )
    ds.attrs.update(param_attrs(p))
    ds.attrs.update(settings)
    return ds


def resample_steady(ds: xr.Dataset, y: np.ndarray) -> xr.Dataset:
    """A steady result evaluated at other points ``y`` in [-1, 1].

    ``solve_bvp``'s solution is the cubic Hermite spline through the nodes with
    the node values and slopes, so this reproduces the solver's own interpolant
    (the same as ``solve_steady(params, y=...)``) without solving again.
    """
    from scipy.interpolate import CubicHermiteSpline

    y = np.asarray(y, dtype=float)
    x = ds["y"].values
    sU = CubicHermiteSpline(x, ds["U"].values, ds["dU_dy"].values)
    sp = CubicHermiteSpline(x, ds["phi"].values, ds["dphi_dy"].values)
    p = Params.from_attrs(ds.attrs)
    settings = {k: v for k, v in ds.attrs.items() if k not in p.as_dict()}
    return make_profile_dataset(
        p, y, sU(y), sp(y), sU.derivative()(y), sp.derivative()(y), settings
    )
