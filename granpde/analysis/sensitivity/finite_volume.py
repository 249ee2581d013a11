"""Local sensitivities of the steady profiles to every parameter at once:
the finite-volume method (``method="finite-volume"``, the second opinion),
and the front :func:`sensitivity` of both methods.

The steady state of the relaxation's staggered finite-volume system
(:mod:`granpde.relaxation.discretization`, ``n`` cells) is differentiated
exactly with the implicit function theorem: if ``F(z; p) = 0`` is the discrete
steady system, then ``J dz/dp = -dF/dp`` with ``J = dF/dz``, one banded LU and one
solve per parameter set, no re-solving.

The discrete system is the relaxation's rate ``f(z)`` (:func:`evaluate`) with one
row changed. Its volume-fraction rows are a flux divergence, so they sum to zero
identically and ``df/dz`` is singular; the mean volume fraction is what removes
the freedom. The last phi row is therefore replaced by the integral constraint
``mean(phi) - N = 0`` (scaled by ``1/dy^2`` so that the row is of the size of its
neighbours): the steady system of :mod:`granpde.relaxation.fv_steady`, whose Newton's
method finds the state and whose banded factorisation with a bordering step
(:class:`granpde.relaxation.fv_steady.SteadyJacobian`) solves for every parameter at
once.

``dF/dp`` is assembled from the derivatives of the cell stresses with respect to
the coefficients of :func:`granpde.core.model.coefficients`
(:func:`granpde.analysis.sensitivity.terms.stress_derivative`: tau is linear in
B31 and B32, Tyy in Bp, Br and c = 2 M1 + M2; k, S and phi_c by the complex
step, exact to round-off); the gravity components enter the balances linearly.

Coefficient derivatives map to :class:`~granpde.core.params.Params` by the chain rule:
d/dM1 = 2 d/dc, d/dM2 = d/dc, d/dalpha_deg = (pi/180)(G cos(alpha) d/dg_x -
G sin(alpha) d/dg_y), d/dG = sin(alpha) d/dg_x + cos(alpha) d/dg_y, and N enters
only through the constraint.

``method="collocation"``, the default of :func:`sensitivity`,
differentiates the converged spectral-element collocation solution of
:func:`granpde.solve_steady` instead
(:mod:`granpde.analysis.sensitivity.collocation`: the same theorem with the
exact sparse Jacobian of the collocation residual, an error estimate per
derivative from degree + 4); this module checks the settings of either
(:func:`method_settings`, also :func:`granpde.fit`'s) and makes the Dataset
of either.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
import xarray as xr

from ...core.checks import check_request
from ...core.deprecation import renamed_keyword
from ...core.params import Params, check_physical
from ...io.netcdf import dimensionless, param_attrs
from ...relaxation import fv_steady as fv
from ...relaxation.discretization import coefficients
from ...relaxation.fv_steady import bordered_jacobian  # noqa: F401  (its old home)
from ...relaxation.fv_steady import residual as bordered_residual  # noqa: F401  (its old home)
from ...relaxation.grid import cell_centres, face_values, faces
from ...settings.relax import RelaxSettings
from ...settings.steady import SteadySettings
from ...steady.solve import SteadyStateError  # noqa: F401  (raised by the collocation method)
from .collocation import (  # noqa: F401  (their old home: kept importable)
    CollocationSensitivity,
    check_collocation_settings,
    collocation_derivatives,
    collocation_jacobian,
    collocation_parameter_derivatives,
    collocation_sensitivities,
    profile_derivatives,
)
from .terms import (
    STRESS_COEFFICIENTS,
    SteadySensitivity,
    check_names,
    stress_derivative,
)

__all__ = [
    "sensitivity",
    "steady_sensitivities",
    "steady_state",
    "method_settings",
    "METHODS",
    "NORMALISATION",
]

#: how the normalised sensitivities are formed (also stored in the attrs)
NORMALISATION = (
    "scale * dX/dp / max|X| with scale = |p|, or, where p = 0, the magnitude of "
    "its base-case value (Params()); so for p != 0 it is the relative change of "
    "X (in units of its maximum) per relative change of p. alpha_deg is "
    "treated like the others: a relative change of the angle. Where max|X| = 0 "
    "(U at alpha_deg = 0: no flow) the division is left out, scale * dX/dp; the "
    "variable's max_abs_profile attribute holds the max|X| used"
)


def steady_state(
    p: Params,
    settings: RelaxSettings,
    initial: np.ndarray | None = None,
    *,
    z0: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Steady interleaved state at ``settings.n`` cells, polished to round-off.

    Starts with Newton from ``initial`` (the interleaved unknowns of a
    neighbouring steady state, on any number of cells) if given, and
    otherwise (or if that fails) relaxes first with ``settings`` switched to
    ``method="ptc"`` without a trajectory (the fastest path to the state):
    :func:`granpde.relaxation.fv_steady.steady_state`. ``z0`` is the deprecated name of
    ``initial``.

    Returns:
        the state and the max-norm of :func:`bordered_residual` there.
    Raises:
        FiniteVolumeSteadyError: Newton's method failed.
        RelaxationError: the relaxation failed.
    """
    initial = renamed_keyword("steady_state", "z0", z0, "initial", initial)
    res = fv.steady_state(p, settings, initial)
    return res.z, res.residual


def _stress_derivatives(z: np.ndarray, p: Params) -> dict[str, tuple]:
    """d(tau)/dq and d(Tyy)/dq at the cell centres for the coefficients q."""
    n = (z.size + 1) // 2
    dy = 2.0 / n
    phi = z[0::2]
    U = face_values(z)
    w = np.diff(U) / dy
    zero = np.zeros(n)
    out = {}
    for q in STRESS_COEFFICIENTS:
        dtau, dT = stress_derivative(q, w, phi, p)
        out[q] = (zero if dtau is None else dtau, zero if dT is None else dT)
    return out


def _rows(z, dtau, dT, dgx, dgy, mobility):
    """dF/dq for the bordered system from cell-stress and gravity derivatives."""
    n = (z.size + 1) // 2
    dy = 2.0 / n
    phi = z[0::2]
    pf = 0.5 * (phi[:-1] + phi[1:])
    drx = np.diff(dtau) / dy + pf * dgx
    dry = np.diff(dT) / dy - pf * dgy
    dJ = np.concatenate([[0.0], mobility * pf * dry, [0.0]])
    out = np.empty(z.size)
    out[1::2] = drx / pf
    out[0::2] = -np.diff(dJ) / dy
    out[-1] = 0.0  # the constraint row
    return out


def parameter_derivatives(
    z: np.ndarray, p: Params, names: Sequence[str], mobility: float = 1.0
) -> np.ndarray:
    """dF/dp of the bordered steady system, one row per name (alpha per degree)."""
    n = (z.size + 1) // 2
    cell = _stress_derivatives(z, p)
    zero = np.zeros(n)
    by_coef = {q: _rows(z, *cell[q], 0.0, 0.0, mobility) for q in cell}
    gx = _rows(z, zero, zero, 1.0, 0.0, mobility)
    gy = _rows(z, zero, zero, 0.0, 1.0, mobility)
    a = p.alpha
    dN = np.zeros(z.size)
    dN[-1] = -((n / 2.0) ** 2)
    chain = {
        "M1": 2.0 * by_coef["c"],
        "M2": by_coef["c"],
        "alpha_deg": math.pi / 180 * p.G * (math.cos(a) * gx - math.sin(a) * gy),
        "G": math.sin(a) * gx + math.cos(a) * gy,
        "N": dN,
    }
    return np.array([chain[q] if q in chain else by_coef[q] for q in names])


def steady_sensitivities(
    params: Params,
    names: Sequence[str] | None = None,
    settings: RelaxSettings | None = None,
    *,
    n: int | None = None,
    initial: np.ndarray | None = None,
    mobility: float | None = None,
    z0: np.ndarray | None = None,
) -> SteadySensitivity:
    """Steady state at ``n`` cells and its derivatives (arrays, no Dataset);
    ``settings``, ``n`` and ``mobility`` as in :func:`sensitivity`, ``initial``
    a warm start as in :func:`steady_state` (``z0`` its deprecated name)."""
    initial = renamed_keyword("steady_sensitivities", "z0", z0, "initial", initial)
    names = check_names(names)
    s = relax_settings(settings, "steady_sensitivities", n=n, mobility=mobility)
    res = fv.steady_state(params, s, initial)
    z = res.z
    coef = coefficients(params, s.mobility)
    dF = parameter_derivatives(z, params, names, s.mobility)
    dz = -fv.SteadyJacobian.at(z, coef).solve(dF.T).T
    return SteadySensitivity(params, s.n, z, names, np.atleast_2d(dz), res.residual)


def relax_settings(
    settings: RelaxSettings | None,
    owner: str,
    *,
    n: int | None = None,
    mobility: float | None = None,
) -> RelaxSettings:
    """``settings`` (default :class:`RelaxSettings`) with the keyword overrides
    ``n`` and ``mobility`` (None: not given), checked by the rules of the
    fields of the same names; errors name ``owner``.

    Raises:
        TypeError: ``settings`` is not a RelaxSettings.
        SettingsError: a bad ``n`` or ``mobility``.
    """
    changes = {
        name: value
        for name, value in (("n", n), ("mobility", mobility))
        if value is not None
    }
    return RelaxSettings.resolve(settings, owner, **changes)


def _scales(value: dict, names) -> np.ndarray:
    """The normalisation's scale of each name: |p|, or where p = 0 the
    magnitude of its base-case value; ``value`` is ``p.as_dict()``."""
    return np.array(
        [abs(value[q]) if value[q] != 0 else abs(_BASE_VALUES[q]) for q in names]
    )


#: the base case's values (the scales of the parameters that are 0)
_BASE_VALUES = Params().as_dict()

#: the methods of :func:`sensitivity`, the default first
METHODS = ("collocation", "finite-volume")


def sensitivity(
    params: Params | None = None,
    names: Sequence[str] | str | None = None,
    settings: SteadySettings | RelaxSettings | None = None,
    *,
    n: int | None = None,
    mobility: float | None = None,
    method: str = "collocation",
) -> xr.Dataset:
    """Derivatives of the steady profiles with respect to the parameters.

    By default (``method="collocation"``) the converged spectral-element
    collocation solution of :func:`granpde.solve_steady` is differentiated
    exactly (implicit function theorem with the exact Jacobian of the
    collocation residual: one sparse LU, one solve per parameter) and
    evaluated on the n-cell output grid, each derivative with an error
    estimate (``dU_dp_error``, ``dphi_dp_error``: the difference to the same
    computation at degree + 4 on the same edges). Against central
    differences of an independent solver it agrees to 1e-4 relative or
    better on every resolvable derivative of the figure cases and of the
    dilute case (``docs/calibration.md``).

    ``method="finite-volume"`` is the second opinion: the steady state of
    the relaxation's staggered finite-volume system (n cells), differentiated
    exactly (banded LU with a bordering step); second-order accurate in 1/n
    against the derivatives of the exact steady profiles (up to 16 % off at
    n = 256 in the dilute case).

    Args:
        params: the parameters (default: the figures' base case).
        names: parameters to differentiate by (a sequence or a comma-separated
            string); default all twelve of :meth:`Params.names`.
        settings: collocation: a :class:`SteadySettings` (its ``tol``,
            ``max_nodes``, ``continuation``; default ``SteadySettings()``);
            finite-volume: a :class:`RelaxSettings` (its ``n`` cells and
            ``mobility``; the steady state is found with them switched to
            ``method="ptc"``, another method warns
            :class:`~granpde.core.errors.IgnoredOptionWarning`). Settings of
            the other method are a TypeError,
            a ``SteadySettings(method="bvp")`` a ValueError.
        n: cells of the output grid (collocation) or of the discrete model
            (finite-volume, overriding ``settings.n``); the rule of
            :attr:`RelaxSettings.n`, default 256.
        mobility: finite-volume only (a ValueError with collocation):
            mobility of the relaxation, overriding ``settings.mobility`` (does
            not change the steady state; the rule of
            :attr:`RelaxSettings.mobility`).
        method: ``"collocation"`` (the default) or ``"finite-volume"``.

    Returns:
        Dataset with coordinates ``param`` (names), ``y`` (cell centres, phi) and
        ``y_face`` (faces, U; plates included); variables ``U``, ``phi`` (the
        steady profiles), ``dU_dp(param, y_face)``, ``dphi_dp(param, y)``, their
        normalised forms ``dU_dp_normalised`` and ``dphi_dp_normalised``
        (see :data:`NORMALISATION`), ``value(param)`` and ``scale(param)``;
        collocation also ``dU_dp_error(param)`` and ``dphi_dp_error(param)``.
        ``alpha_deg`` derivatives are per degree. At ``alpha_deg = 0`` U is
        identically 0 and ``dU_dp_normalised`` is ``scale * dU/dp`` (its
        ``comment`` attribute says so). The attribute ``method`` names the
        method. Warns :class:`~granpde.core.errors.PhysicalRangeWarning`
        where the steady phi leaves [0, 1], as :func:`granpde.solve_steady`
        does.

    Raises:
        ValueError: an unknown name or method; ``mobility``, or a
            SteadySettings of method bvp, with collocation.
        TypeError: ``settings`` of the other method (or of neither).
        SettingsError: a bad ``n`` or ``mobility`` (a ValueError naming it).
        SteadyStateError: collocation: no collocation solution or a singular
            Jacobian (a NumericalError).
        FiniteVolumeSteadyError: finite-volume: no steady state (Newton's
            method failed; a NumericalError).
        RelaxationError: finite-volume: the relaxation to the steady state
            failed.
    """
    p = Params.or_default(params)
    settings, n = method_settings(
        method, settings, "sensitivity", n=n, mobility=mobility
    )
    count = len(check_names(names))
    check_request("sensitivity", f"n={n}", n=n, names=count)
    start = time.perf_counter()
    if method == "collocation":
        s = collocation_sensitivities(p, names, settings, n=n)
        # as solve_steady warns of its result (the finite volume's relaxation
        # does too): the default said nothing where phi left [0, 1]
        check_physical(s.phi, "sensitivity")
    else:
        s = steady_sensitivities(p, names, settings)
    return make_sensitivity_dataset(s, time.perf_counter() - start, settings=settings)


def _normalised(scale, dX, X, name: str) -> tuple[np.ndarray, dict]:
    """``scale * dX/dp / max|X|`` and its attributes; without the division
    where max|X| = 0 (U at alpha_deg = 0), which would give 0/0 and x/0."""
    peak = float(np.max(np.abs(X)))
    attrs = dimensionless(
        f"scale * d{name}/dp / max|{name}| (relative change per relative change)"
    )
    attrs["max_abs_profile"] = peak
    if peak > 0:
        return scale[:, None] * dX / peak, attrs
    attrs["long_name"] = f"scale * d{name}/dp (not divided by max|{name}| = 0)"
    attrs["comment"] = (
        f"{name} is identically 0 (max|{name}| = 0: no flow at alpha_deg = 0), "
        f"so the relative change is undefined: this is the change of {name} "
        "per relative change of the parameter"
    )
    return scale[:, None] * dX, attrs


#: per method, the Dataset's attributes that say what was differentiated
_METHOD_ATTRS = {
    "finite-volume": {
        "discretisation": "steady state of the relaxation's staggered "
        "finite-volume system (granpde.relaxation.discretization), mean(phi) = N "
        "replacing the last phi row",
        "method": "finite-volume",
        "derivatives": "implicit function theorem with the exact Jacobian "
        "(banded LU with a bordering step); dF/dp analytic, complex step "
        "for k, S, phi_c",
    },
    "collocation": {
        "discretisation": "spectral-element collocation of the steady "
        "problem (granpde.steady.collocation), evaluated on the n-cell output grid",
        "method": "collocation",
        "derivatives": "implicit function theorem with the exact Jacobian "
        "of the collocation residual (sparse LU, mean(phi) = N row "
        "included); dF/dp analytic, complex step for k, S, phi_c",
    },
}


def _error_variables(s: CollocationSensitivity, per: str) -> dict:
    """The collocation's ``dU_dp_error`` and ``dphi_dp_error`` variables."""
    out = {}
    for var, err in (("dU_dp", s.dU_error), ("dphi_dp", s.dphi_error)):
        attrs = dimensionless(
            f"estimated max|error| of {var.replace('_', '/', 1)} on the output "
            f"grid, {per}"
        )
        attrs["comment"] = (
            "difference to the same derivatives at degree + 4 on the "
            "converged mesh's edges"
        )
        out[f"{var}_error"] = ("param", err, attrs)
    return out


#: the fields of the collocation method's SteadySettings that its Dataset
#: records (those that change the solution it differentiates)
_STEADY_FIELDS = ("tol", "max_nodes", "continuation")


def make_sensitivity_dataset(
    s: SteadySensitivity, wall_time: float, *, settings=None
) -> xr.Dataset:
    """The CF-style Dataset of :func:`sensitivity`, of either method (a
    :class:`CollocationSensitivity` adds its error estimates, if it has
    them, and its mesh; given the :class:`SteadySettings` of its solve,
    their ``tol``, ``max_nodes`` and ``continuation``, as
    :func:`granpde.solve_steady` records them). Its ``title`` names what it
    is and the method (not the default title of a Dataset along
    ``y_face``, "relaxed (steady) states")."""
    n, names = s.n, list(s.names)
    y, y_face = cell_centres(n), faces(n)
    values = s.params.as_dict()
    scale = _scales(values, names)
    value = np.array([values[q] for q in names])
    per = "per unit of the parameter (alpha_deg: per degree)"
    colloc = isinstance(s, CollocationSensitivity)

    attrs = dimensionless
    nU, U_attrs = _normalised(scale, s.dU, s.U, "U")
    nphi, phi_attrs = _normalised(scale, s.dphi, s.phi, "phi")
    variables = {
        "U": ("y_face", s.U, attrs("steady velocity along the plates")),
        "phi": ("y", s.phi, attrs("steady volume fraction")),
        "dU_dp": (("param", "y_face"), s.dU, attrs(f"dU/dp, {per}")),
        "dphi_dp": (("param", "y"), s.dphi, attrs(f"dphi/dp, {per}")),
        "dU_dp_normalised": (("param", "y_face"), nU, U_attrs),
        "dphi_dp_normalised": (("param", "y"), nphi, phi_attrs),
        "value": ("param", value, attrs("parameter value")),
        "scale": ("param", scale, attrs("parameter scale of the normalisation")),
    }
    if colloc and s.dU_error is not None:
        variables.update(_error_variables(s, per))
    ds = xr.Dataset(
        variables,
        coords={
            "param": ("param", np.array(names, dtype=str), {"long_name": "parameter"}),
            "y": ("y", y, attrs("cell centres across the gap (phi grid)")),
            "y_face": ("y_face", y_face, attrs("cell faces across the gap (U grid)")),
        },
    )
    ds["param"].attrs["units"] = "1"
    ds.attrs.update(param_attrs(s.params))
    ds.attrs.update(
        {"n": n, **_METHOD_ATTRS["collocation" if colloc else "finite-volume"]}
    )
    ds.attrs.update(
        {
            "normalisation": NORMALISATION,
            "steady_residual": s.residual,
            "wall_time": wall_time,
        }
    )
    if colloc:
        ds.attrs.update(
            {
                "steady_error_estimate": s.error_estimate,
                "nodes": s.nodes,
                "degree": s.degree,
            }
        )
    if colloc and isinstance(settings, SteadySettings):
        given = settings.attrs()
        ds.attrs.update({k: given[k] for k in _STEADY_FIELDS if k in given})
    method = ds.attrs["method"]
    ds.attrs["title"] = f"granpde sensitivities of the steady profiles ({method})"
    return ds


def method_settings(
    method: str,
    settings,
    owner: str,
    *,
    n: int | None = None,
    mobility: float | None = None,
) -> tuple[SteadySettings | RelaxSettings, int]:
    """(settings, n) of a steady model of ``method`` (one of :data:`METHODS`),
    checked: what :func:`sensitivity` and :func:`granpde.fit` take.

    Collocation: ``settings`` a :class:`SteadySettings` (None: the default),
    ``n`` the output grid (the rule of :attr:`RelaxSettings.n`, default
    256), ``mobility`` refused. Finite-volume: :func:`relax_settings` of
    ``settings`` (a :class:`RelaxSettings`), ``n`` and ``mobility``, n its
    cells; a ``settings.method`` other than ptc warns
    :class:`~granpde.core.errors.IgnoredOptionWarning` (the steady state is
    ptc's). Errors name ``owner``.

    Raises:
        ValueError: an unknown method, mobility with collocation, or a
            SteadySettings whose ``method`` is not ``"collocation"``.
        TypeError: ``settings`` of the other method (or of neither).
        SettingsError: a bad ``n`` or ``mobility``.
    """
    if method not in METHODS:
        msg = f"{owner}: method={method!r} unknown; allowed: {', '.join(METHODS)}"
        raise ValueError(msg)
    if method == "finite-volume":
        if isinstance(settings, SteadySettings):
            msg = (
                f'{owner}: with method="finite-volume" settings must be a '
                "granpde.RelaxSettings, got a SteadySettings (the collocation "
                "method's: leave method at its default)"
            )
            raise TypeError(msg)
        s = relax_settings(settings, owner, n=n, mobility=mobility)
        fv.warn_not_ptc(s, owner, 'method="finite-volume"')
        return s, s.n
    if mobility is not None:
        msg = (
            f"{owner}: mobility={mobility!r} does not apply to "
            'method="collocation" (it only scales the relaxation of '
            'method="finite-volume")'
        )
        raise ValueError(msg)
    if settings is not None and not isinstance(settings, SteadySettings):
        msg = f'{owner}: with method="collocation" settings must be a '
        msg += f"granpde.SteadySettings, got {type(settings).__name__}"
        if isinstance(settings, RelaxSettings):
            msg += ' (the finite-volume method\'s: pass method="finite-volume")'
        raise TypeError(msg)
    if settings is not None:
        check_collocation_settings(settings, owner)
    if n is None:
        n = RelaxSettings().n
    else:
        n = RelaxSettings.check_field("n", n, owner)
    return (SteadySettings() if settings is None else settings), n
