"""The words of every figure: axis labels, the paper's symbols of the
parameters (:func:`symbols`), the case of a result in words
(:func:`case_caption`) and a footer with every parameter.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.params import C_NORMAL, C_NORMAL_NAME, Params

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "SYMBOLS",
    "Y_LABEL",
    "U_LABEL",
    "PHI_LABEL",
    "T_LABEL",
    "symbols",
    "case_caption",
    "all_params_line",
    "footer",
    "case_description",
]


#: the paper's symbols (matplotlib mathtext) of the parameters' code names
SYMBOLS = {
    "B31": r"B_{31}",
    "B32": r"B_{32}",
    "k": r"k",
    "M1": r"M_1",
    "M2": r"M_2",
    "Bp": r"B_p",
    "Br": r"B_r",
    "phi_c": r"\phi_c",
    "S": r"S",
    "alpha_deg": r"\alpha",
    "alpha": r"\alpha",
    "G": r"G",
    "N": r"N",
    "2M1+M2": r"2M_1 + M_2",
}
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_ASSIGNMENT = None  # compiled on first use (re is cheap, the table is not)

#: what the axes of every profile figure show
Y_LABEL = "y (dimensionless)"
U_LABEL = "U (dimensionless)"
PHI_LABEL = r"volume fraction $\phi$"
#: the relaxation's clock: physical time of U, pseudo-time of phi (the phi
#: equation's rate is scaled by the mobility)
T_LABEL = r"t (dimensionless): time of U, pseudo-time of $\phi$"


def symbols(text: str) -> str:
    """Code names in a label as the paper's symbols, in mathtext:
    ``"2M1+M2 = 3, alpha_deg = 20"`` -> ``"$2M_1 + M_2 = 3$, $\\alpha = 20^\\circ$"``.

    ``NAME = VALUE`` pairs of known names (an angle with its degree sign; a
    trailing ``deg`` is taken as that unit) and bare ``2M1+M2`` or ``phi_c``
    are converted; the rest of the text stays.
    """
    import re

    global _ASSIGNMENT
    if _ASSIGNMENT is None:
        names = "|".join(re.escape(k) for k in sorted(SYMBOLS, key=len, reverse=True))
        _ASSIGNMENT = (
            re.compile(rf"(?<![\w$])({names}) = ({_NUMBER})(?: deg\b)?"),
            re.compile(r"(?<![\w$\\])(2M1\+M2|phi_c)(?![\w$])"),
        )
    pair, bare = _ASSIGNMENT

    def assignment(m) -> str:
        name, value = m.group(1), m.group(2)
        unit = r"^\circ" if name.startswith("alpha") else ""
        return f"${SYMBOLS[name]} = {value}{unit}$"

    out = pair.sub(assignment, text)
    return bare.sub(lambda m: f"${SYMBOLS[m.group(1)]}$", out)


def _parameter_label(name: str, *, unit: bool = True) -> str:
    """A parameter's axis label: its symbol, with the angle's unit (degrees)
    or "(dimensionless)"; ``unit=False``: the symbol alone (a legend's)."""
    if name not in SYMBOLS:
        return name
    if not unit:
        return f"${SYMBOLS[name]}$"
    return f"${SYMBOLS[name]}$ " + (
        "(degrees)" if name.startswith("alpha") else "(dimensionless)"
    )


def case_caption(attrs: Mapping[str, Any]) -> str:
    """The case of a result in words: the parameters that differ from the base
    case (``Params()``), in the paper's symbols, or "base case"."""

    try:
        p = Params.from_attrs(attrs)
    except (KeyError, TypeError, ValueError):
        return ""
    base = Params()
    changed = []
    c, c0 = 2 * p.M1 + p.M2, 2 * base.M1 + base.M2
    for name in Params.names():
        value = getattr(p, name)
        if name in ("M1", "M2"):
            continue
        if value != getattr(base, name):
            changed.append(f"{name} = {value:g}")
    if c != c0 or (p.M1, p.M2) != (base.M1, base.M2):
        changed.insert(0, f"2M1+M2 = {c:g}")
    return symbols(", ".join(changed)) if changed else "base case"


def all_params_line(attrs: Mapping[str, Any], skip: set[str] = frozenset()) -> str:
    """The parameters of a result (those of ``attrs``, all of them for a
    result of one case) but ``skip`` (a sweep's swept ones), for a figure's
    footer, in two lines ("" where ``attrs`` hold none)."""
    items = [
        f"{k} = {float(attrs[k]):g}"
        for k in Params.names()
        if k in attrs and k not in skip
    ]
    half = (len(items) + 1) // 2  # two lines: the footer fits a narrow figure too
    return "\n".join(
        symbols(", ".join(part)) for part in (items[:half], items[half:]) if part
    )


def footer(fig: Figure, text: str, head: str = "") -> None:
    """A figure's footer, small and grey below its axes: ``head`` then
    ``text`` (usually :func:`all_params_line`); none where ``text`` is ""."""
    if text:
        fig.supxlabel(head + text, fontsize=7, color="0.35")


def _caption(fig: Figure, attrs: Mapping[str, Any], what: str) -> None:
    """Title (what the figure shows, for which case) and a footer with every
    parameter: a figure says what it shows without its file name."""
    case = case_caption(attrs)
    fig.suptitle(f"{what}: {case}" if case else what)
    footer(fig, all_params_line(attrs))


def _values(values: Any) -> str:
    """Numbers as ``a, b, c`` (``%g``), one number as itself."""
    try:
        items = np.atleast_1d(np.asarray(values, dtype=float)).ravel()
    except (TypeError, ValueError):
        return str(values)
    return ", ".join(f"{v:g}" for v in items)


def case_description(data: Any, shown: str = "") -> str:
    """The case of a figure in words, for its file's metadata: every
    parameter of :class:`~granpde.core.params.Params` with its value.

    A parameter that varies (a coordinate of ``data``: a sweep's dimension or
    the cases of a scene along ``case``) is given with all its values.

    Args:
        data: a Dataset (its attributes and coordinates), a mapping of
            attributes, or a :class:`~granpde.core.params.Params`.
        shown: what part of it the figure shows (a sweep's slice), appended.

    Returns:
        ``"B31 = 1.3, B32 = 0.5, ..."``; a parameter found nowhere is given as
        ``NAME = ?``.
    """
    if isinstance(data, Params):
        data = data.as_dict()
    attrs = getattr(data, "attrs", data) or {}
    coords = getattr(data, "coords", {})
    items = []
    for name in Params.names():
        if name in coords:
            items.append(f"{name} = {_values(coords[name].values)} (varied)")
        elif name in attrs:
            items.append(f"{name} = {_values(attrs[name])}")
        elif name == "M2" and C_NORMAL_NAME in coords:
            items.append(f"M2 = ({C_NORMAL}) - 2 M1 (varied)")
        else:
            items.append(f"{name} = ?")
    if C_NORMAL_NAME in coords:
        items.append(f"{C_NORMAL} = {_values(coords[C_NORMAL_NAME].values)} (varied)")
    text = ", ".join(items)
    return f"{text}; {shown}" if shown else text
