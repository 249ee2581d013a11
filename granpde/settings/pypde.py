"""py-pde's own solvers as relaxation methods (``method="py-pde:NAME"``):
which of the registered solvers can relax granpde's PDE here
(:func:`pypde_methods`), the class of a method (:func:`solver_class`) and
the keyword options it takes (:func:`solver_option_names`).
"""

from __future__ import annotations

import functools
import inspect

__all__ = ["pypde_methods", "solver_class", "solver_option_names"]
#: py-pde solvers that are registered but cannot relax granpde's PDE here, and why
_PYPDE_UNUSABLE = {
    "milstein": "for stochastic equations, and the model has no noise term",
    "explicit_mpi": "for MPI runs under mpiexec, with mpi4py",
}


def pypde_methods() -> tuple[str, ...]:
    """The names NAME of ``method="py-pde:NAME"``: py-pde's registered solvers
    that can relax granpde's PDE in this process (concrete, serial and
    deterministic), by their short names."""
    return tuple(_pypde_classes())


@functools.cache
def _pypde_classes() -> dict[str, type]:
    from pde.solvers.base import SolverBase

    out = {}
    for cls in set(SolverBase._subclasses.values()):
        name = vars(cls).get("name")  # abstract bases define no name of their own
        if (
            cls.__module__.startswith("pde.solvers.")
            and isinstance(name, str)
            and not name.startswith("_")
            and not inspect.isabstract(cls)
            and name not in _PYPDE_UNUSABLE
        ):
            out[name] = cls
    return dict(sorted(out.items()))


def solver_class(method: str) -> type:
    """The py-pde solver class of ``method="py-pde:NAME"``: the only methods
    with ``solver_options`` (granpde's own, ``ros2`` and ``ptc``, take their
    numbers from the settings' fields)."""
    if not method.startswith("py-pde:"):
        msg = f"method={method!r}: only py-pde:NAME solvers take solver_options"
        raise ValueError(msg)
    return _pypde_classes()[method[7:]]


@functools.cache
def solver_option_names(method: str) -> frozenset[str] | None:
    """Keyword options the solver class of ``method`` takes, or None where it
    passes any on (py-pde's ``scipy`` hands them to ``solve_ivp``).

    granpde's own classes forward ``**kwargs`` to their base class, so the
    options of the bases count too.
    """
    names: set[str] = set()
    for klass in solver_class(method).__mro__:
        if "__init__" not in vars(klass):
            continue
        kinds = {
            p.name: p.kind
            for p in inspect.signature(klass.__init__).parameters.values()
            if p.name not in ("self", "pde")
        }
        names |= {
            k
            for k, kind in kinds.items()
            if kind
            in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
        }
        if inspect.Parameter.VAR_KEYWORD not in kinds.values():
            return frozenset(names)
        if not klass.__module__.startswith("granpde."):
            return None
    return frozenset(names)
