"""The one vocabulary of a case's summary row: each entry's name, kind, units
and long name (:data:`ROW`), declared once.

The same names are the keys of :attr:`granpde.studies.case.CaseResult.row`,
the columns of ``summary.json`` and ``stress.csv``, the variables of
``sweep.nc`` and of a branch file (with the CF attributes of
:func:`row_attrs`); :data:`NUMBERS` and :data:`TEXTS` are the numeric and text
entries, :data:`DIFFERENCES` the differences of :func:`granpde.compare`.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.errors import OUTCOMES

__all__ = ["Column", "DIFFERENCES", "NUMBERS", "ROW", "TEXTS", "row_attrs"]

#: the differences :func:`compare` returns, with their long names (the same
#: names are keys of :attr:`granpde.studies.case.CaseResult.row` and sweep variables)
DIFFERENCES = {
    "diff_max_U": "max |U_relax - U_steady|",
    "diff_rms_U": "rms of U_relax - U_steady",
    "diff_max_rel_U": "max |U_relax - U_steady| / max |U_steady|",
    "diff_max_phi": "max |phi_relax - phi_steady|",
    "diff_rms_phi": "rms of phi_relax - phi_steady",
}


@dataclass(frozen=True)
class Column:
    """One entry of a case's row: its name, kind, units and meaning.

    Attributes:
        name: the key in :attr:`CaseResult.row`, ``summary.json`` and
            ``sweep.nc``.
        long_name: what it is (the CF ``long_name``).
        kind: ``float``, ``int`` or ``str``.
        units: CF units (``"1"`` dimensionless; None for counts and texts).
        attr: the attribute of the solver's Dataset it is read from, if any.
    """

    name: str
    long_name: str
    kind: type = float
    units: str | None = "1"
    attr: str | None = None


def _run_columns(solver: str, what: str) -> tuple[Column, ...]:
    """The entries every solver has: its outcome, failure and wall time."""
    return (
        Column(
            f"{solver}_status", f"outcome of {what}: " + ", ".join(OUTCOMES), str, None
        ),
        Column(
            f"{solver}_reason", f"why {what} failed (empty if it did not)", str, None
        ),
        Column(f"{solver}_wall_time", f"wall time of {what}", float, "s"),
    )


#: every entry of a case's row, in order (the one vocabulary of every study);
#: counts have no units, and ``attr`` names the solver attribute read
ROW: tuple[Column, ...] = (
    *_run_columns("steady", "the steady solver"),
    Column("steady_nodes", "mesh nodes of the steady solution", int, None, "nodes"),
    Column(
        "steady_residual",
        "largest rms collocation residual of solve_bvp (max_residual)",
        attr="max_residual",
    ),
    Column(
        "steady_continuation_steps",
        "continuation solves of the steady solver",
        int,
        None,
        "continuation_steps",
    ),
    *_run_columns("relax", "the relaxation"),
    Column("relax_steps", "accepted steps of the relaxation", int, None, "steps"),
    Column(
        "relax_rejected_steps",
        "rejected steps of the relaxation",
        int,
        None,
        "rejected_steps",
    ),
    Column(
        "relax_residual",
        "relative residual of the two balances at the end (final)",
        attr="final_residual",
    ),
    Column("relax_peak_U", "peak velocity of the relaxation (a face value)"),
    Column("relax_y_peak_U", "position of the relaxation's peak velocity"),
    *(Column(name, long_name) for name, long_name in DIFFERENCES.items()),
    Column("peak_U", "peak velocity"),
    Column("y_peak_U", "position of the peak velocity"),
    Column("phi_bottom", "volume fraction at the bottom plate (first point)"),
    Column("phi_top", "volume fraction at the top plate (last point)"),
    Column("phi_max", "largest volume fraction"),
    Column("sediment_thickness", "thickness of the packed layer (phi > phi_c - 0.05)"),
    Column("phi_rms", "rms of phi - N"),
)
_COLUMNS = {c.name: c for c in ROW}
#: the numeric entries of a row (stored as float variables in sweeps)
NUMBERS = tuple(c.name for c in ROW if c.kind is not str)
#: the text entries of a row (outcomes and failure reasons)
TEXTS = tuple(c.name for c in ROW if c.kind is str)


def row_attrs(name: str) -> dict[str, str]:
    """CF attributes (``long_name``, ``units`` if any) of an entry of :data:`ROW`.

    Raises:
        KeyError: ``name`` is not an entry of the row (the message lists them).
    """
    if name not in _COLUMNS:
        msg = f"row entry {name!r} unknown; known: {', '.join(_COLUMNS)}"
        raise KeyError(msg)
    column = _COLUMNS[name]
    attrs = {"long_name": column.long_name}
    if column.units is not None:
        attrs["units"] = column.units
    return attrs
