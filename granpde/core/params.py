"""The paper's dimensionless numbers as one immutable, validated set.

The names are the paper's (Wu, Aubry, Antaki & Massoudi): see ``docs/model.md``
for their meaning and the conventions that the paper leaves open (N is the *mean*
volume fraction; Bp < 0 and Br <= 0; the default split M1 = 3, M2 = -3).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import warnings
from typing import Any

from .checks import SettingsError, fail, real
from .errors import ParameterWarning, PhysicalRangeWarning

__all__ = [
    "Params",
    "PARAM_INFO",
    "C_NORMAL",
    "C_NORMAL_NAME",
]


def check_physical(phi, where: str) -> str:
    """``"converged"``, or ``"phi leaves [0, 1]"`` with a
    :class:`PhysicalRangeWarning` when phi leaves [0, 1]."""
    import numpy as np  # not at the top: params is on the path of `granpde --help`

    lo, hi = float(np.min(phi)), float(np.max(phi))
    if 0.0 <= lo and hi <= 1.0:
        return "converged"
    msg = (
        f"{where}: converged, but phi leaves [0, 1] (min {lo:.4g}, max {hi:.4g}): "
        "outside the model's physical range (a weak compaction stress; see "
        "docs/model.md)"
    )
    warnings.warn(msg, PhysicalRangeWarning, stacklevel=caller_stacklevel())
    return "phi leaves [0, 1]"


def outside_unit_interval(phi):
    """True at the points where phi leaves [0, 1] (NaN too): the entries of
    a 1-D ``phi``, the rows of a 2-D one (one profile a row, empty rows
    inside)."""
    import numpy as np  # not at the top: params is on the path of `granpde --help`

    phi = np.asarray(phi)
    outside = ~((phi >= 0.0) & (phi <= 1.0))
    return outside.any(axis=1) if phi.ndim == 2 else outside


def warn_outside_unit_interval(
    subject: str,
    bad,
    total: int,
    detail: str,
    consequence: str,
    category: type[Warning] = PhysicalRangeWarning,
) -> None:
    """The one warning of points where a volume fraction leaves [0, 1] (from
    :func:`outside_unit_interval`), pointed at the caller outside granpde:
    ``"{subject} [0, 1] at {bad.size} of {total} points{detail}: {consequence}"``
    (``subject``: who and its verb, "branch in G: phi leaves"; ``detail``:
    which points, from ", first at" or " (points")."""
    msg = f"{subject} [0, 1] at {bad.size} of {total} points{detail}: {consequence}"
    warnings.warn(msg, category, stacklevel=caller_stacklevel())


def caller_stacklevel() -> int:
    """The ``stacklevel`` that points a warning at the first frame outside
    granpde (and outside ``dataclasses``, whose generated code calls us)."""
    level, frame = 1, sys._getframe(1)
    while frame is not None and (
        frame.f_globals.get("__name__", "").startswith("granpde")
        or frame.f_code.co_filename.endswith("dataclasses.py")
    ):
        frame = frame.f_back
        level += 1
    return level


#: the paper's name of the combination 2 M1 + M2 (the only one of M1, M2 that
#: enters the y-balance; Figures 4 and 5 vary it): the sweep key of scenes and
#: the long_name of its NetCDF variable and attribute
C_NORMAL = "2M1+M2"
#: the same combination under a valid (CF) NetCDF name; also :attr:`Params.c_normal`
C_NORMAL_NAME = "c_normal"

#: meaning of every parameter, used by docstrings, ``--help`` and NetCDF attributes
PARAM_INFO: dict[str, str] = {
    "B31": "viscosity at infinite shear rate, mu_inf (B31 >= 0)",
    "B32": "viscosity excess at zero shear rate, mu_0 - mu_inf (B32 >= 0)",
    "k": "shear-thinning parameter of Pi (k >= 0)",
    "M1": "normal-stress coefficient alpha_1 (enters N1)",
    "M2": "normal-stress coefficient alpha_2 (only 2 M1 + M2 enters the y-balance)",
    "Bp": "pressure coefficient beta_p (Bp < 0)",
    "Br": "compaction coefficient C_r (Br <= 0; the paper's 'B_r = 10' is Br = -10)",
    "phi_c": "critical (maximum packing) volume fraction, 0 < phi_c < 1",
    "S": "steepness of the smooth step h(phi) (S > 0)",
    "alpha_deg": "inclination of the plates in degrees, 0 <= alpha_deg <= 90",
    "G": "gravity number rho/Fr (G > 0)",
    "N": "mean volume fraction, (1/2) * integral of phi over [-1, 1], 0 < N < 1",
}


@dataclasses.dataclass(frozen=True, repr=False)
class Params:
    """Dimensionless parameters of the granular flow between inclined plates.

    Defaults are the base case of the paper's figures (B31 = 1, B32 = 5, k = 10,
    2 M1 + M2 = 3, Bp = -1, Br = -10, phi_c = 0.68, S = 100, alpha = 20 deg,
    G = 2.5, N = 0.4) with the split M1 = 3, M2 = -3, which satisfies the
    thermodynamic restriction alpha_1 + alpha_2 = 0.

    Raises:
        SettingsError: a value is non-finite or outside its allowed range (a
            ValueError); the message names the parameter, its value and what
            is allowed. A value that is not a real number (None, a bool,
            text) is a SettingsTypeError, a TypeError too.
        TypeError: an unknown parameter name (from :meth:`replace`).
    """

    B31: float = 1.0
    B32: float = 5.0
    k: float = 10.0
    M1: float = 3.0
    M2: float = -3.0
    Bp: float = -1.0
    Br: float = -10.0
    phi_c: float = 0.68
    S: float = 100.0
    alpha_deg: float = 20.0
    G: float = 2.5
    N: float = 0.4

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            # numpy's scalars and 0-d arrays are numbers, as the settings take them
            value = real(
                field.name,
                getattr(self, field.name),
                owner="Params",
                allowed="a real number, finite",
            )
            object.__setattr__(self, field.name, value)
        self._validate()

    def _validate(self) -> None:
        def fail(name: str, allowed: str) -> None:
            msg = f"parameter {name}={getattr(self, name):g} is out of range: {allowed}"
            raise SettingsError(msg, name, getattr(self, name), allowed)

        if not math.isfinite(self.c_normal):
            fail(
                "M1",
                f"2 M1 + M2 = {self.c_normal:g} must be finite "
                f"(M1={self.M1:g}, M2={self.M2:g})",
            )
        if self.Br > 0:
            fail(
                "Br",
                "Br must be <= 0 (compression densifies); the paper's "
                f"'B_r = {self.Br:g}' means Br = {-self.Br:g}",
            )
        if self.Bp >= 0:
            fail("Bp", "Bp must be < 0 (the paper's beta_p < 0, eq. 14)")
        if not 0 < self.N < 1:
            fail("N", "the mean volume fraction N must lie in (0, 1)")
        if not 0 < self.phi_c < 1:
            fail("phi_c", "phi_c must lie in (0, 1)")
        if not 0 <= self.alpha_deg <= 90:
            fail("alpha_deg", "alpha_deg must lie in [0, 90]")
        for name in ("B31", "B32"):
            if getattr(self, name) < 0:
                fail(name, f"{name} must be >= 0")
        if self.B31 + self.B32 <= 0:
            fail("B31", "B31 + B32 must be > 0 (the flow needs a viscosity)")
        if self.k < 0:
            fail("k", "k must be >= 0")
        if self.S <= 0:
            fail("S", "S must be > 0")
        if self.G <= 0:
            fail("G", "G must be > 0")

        if self.N >= self.phi_c:
            msg = (
                f"N={self.N:g} >= phi_c={self.phi_c:g}: the mean volume fraction is at "
                "or above maximum packing, outside the model's physical range"
            )
            warnings.warn(msg, ParameterWarning, stacklevel=caller_stacklevel())
        if self.c_normal < 0:
            msg = (
                f"2 M1 + M2 = {self.c_normal:g} < 0 (M1={self.M1:g}, M2={self.M2:g}): "
                "normal stresses then oppose dilatancy, outside the model's "
                "physical range"
            )
            warnings.warn(msg, ParameterWarning, stacklevel=caller_stacklevel())

    # -- derived quantities ------------------------------------------------------
    @property
    def c_normal(self) -> float:
        """The combination 2 M1 + M2 that enters the y-balance."""
        return 2 * self.M1 + self.M2

    @property
    def alpha(self) -> float:
        """Inclination in radians."""
        return math.radians(self.alpha_deg)

    @property
    def g_x(self) -> float:
        """Gravity along the plates, G sin(alpha) (0 exactly at alpha = 0)."""
        return 0.0 if self.alpha_deg == 0 else self.G * math.sin(self.alpha)

    @property
    def g_y(self) -> float:
        """Gravity across the plates, G cos(alpha) (0 exactly at alpha = 90 deg)."""
        return 0.0 if self.alpha_deg == 90 else self.G * math.cos(self.alpha)

    # -- conversions ----------------------------------------------------------------
    def replace(self, **changes: Any) -> Params:
        """Return a copy with some parameters changed.

        Raises:
            TypeError: a name is not a parameter.
        """
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            msg = f"unknown parameter(s) {unknown}; known: {sorted(names)}"
            raise TypeError(msg)
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain dict, in the paper's order."""
        return dataclasses.asdict(self)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Parameter names, in the paper's order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def or_default(cls, params) -> Params:
        """``params``, or the default Params for None: the one check of every
        solver's ``params`` argument.

        Raises:
            TypeError: params is neither None nor a Params.
        """
        p = cls() if params is None else params
        if not isinstance(p, cls):
            msg = f"params must be a granpde.Params, got {type(p).__name__}"
            raise TypeError(msg)
        return p

    @classmethod
    def parse_names(cls, names, option: str = "names") -> tuple[str, ...]:
        """Parameter names from a list or a comma-separated string, checked.

        Raises:
            SettingsError: an unknown or repeated name, or none; names
                ``option`` (a SettingsTypeError, a TypeError too, for a value
                that is neither text nor a sequence of names, such as None).
        """
        given = names
        if isinstance(names, str):
            names = [s.strip() for s in names.split(",") if s.strip()]
        if not (
            isinstance(names, (list, tuple)) and all(isinstance(q, str) for q in names)
        ):
            what = "parameter names, as a list or comma-separated text"
            fail(option, given, what, kind=True)
        names = tuple(names)
        known = cls.names()
        if not names:  # was "unknown parameter(s) []": none is unknown
            msg = f"{option}={given!r} names no parameter; give at least one of {known}"
            raise SettingsError(msg, option, given, f"names from {known}")
        bad = [q for q in names if q not in known]
        if bad:
            msg = (
                f"{option}={list(names)!r}: unknown parameter(s) {bad}; known: {known}"
            )
            raise SettingsError(msg, option, given, f"names from {known}")
        if len(set(names)) != len(names):
            msg = f"{option}={list(names)!r} has duplicates"
            raise SettingsError(msg, option, given, "each name once")
        return names

    @classmethod
    def from_attrs(cls, attrs: dict[str, Any]) -> Params:
        """Rebuild parameters from a Dataset's attributes (without re-warning:
        whoever made the Dataset was warned already)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ParameterWarning)
            return cls(**{name: float(attrs[name]) for name in cls.names()})

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v:g}" for k, v in self.as_dict().items())
        return f"Params({body})"
