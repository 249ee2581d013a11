"""Renamed keywords and moved modules, accepted for a while with a warning.

The package face uses one name per concept (docs/architecture.md, "Names"):
``initial`` for a warm start, ``out`` for the one file a function writes and
``out_dir`` for the folder of a function that writes several. The names used
before are accepted with a :class:`DeprecationWarning` through
:func:`renamed_keyword`. The flat module paths of the releases before the
subpackages (``granpde.collocation``, ``granpde.storage``, ...) import the
module at its new path with a :class:`DeprecationWarning`
(:data:`MOVED_MODULES`, :func:`install_moved_modules`).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import sys
import types
import warnings
from typing import Any

__all__ = ["MOVED_MODULES", "install_moved_modules", "renamed_keyword"]


def renamed_keyword(
    func: str, old: str, old_value: Any, new: str, new_value: Any, *, stacklevel=3
) -> Any:
    """The value of a keyword that was renamed from ``old`` to ``new``.

    Args:
        func: the function's name, for the messages.
        old: the deprecated name.
        old_value: what was passed under it (None: nothing).
        new: the current name.
        new_value: what was passed under it (None: nothing).
        stacklevel: of the warning (3: the caller of ``func``).

    Returns:
        ``new_value``, or ``old_value`` (with a :class:`DeprecationWarning`)
        when only the old name was given.

    Raises:
        TypeError: both names were given.
    """
    if old_value is None:
        return new_value
    if new_value is not None:
        msg = f"{func}: give {new}= only ({old}= is its deprecated name)"
        raise TypeError(msg)
    warnings.warn(
        f"{func}({old}=...) is deprecated; use {new}=...",
        DeprecationWarning,
        stacklevel=stacklevel,
    )
    return old_value


#: the flat module paths of granpde 0.x before the subpackages, and where each
#: module lives now; ``import granpde.<old>`` works with a DeprecationWarning
#: for one release
MOVED_MODULES = {
    "params": "core.params",
    "model": "core.model",
    "errors": "core.errors",
    "interrupt": "core.interrupt",
    "limits": "core.checks",
    "collocation": "steady.collocation",
    "homotopy": "steady.homotopy",
    "grid": "relaxation.grid",
    "banded": "relaxation.banded",
    "discretization": "relaxation.discretization",
    "integrators": "relaxation.integrators",
    "pde": "relaxation.pde",
    "solver_base": "relaxation.solver_base",
    "solvers": "relaxation.solvers",
    "trackers": "relaxation.trackers",
    "fv_steady": "relaxation.fv_steady",
    "relax": "relaxation.run",
    "compare": "analysis.comparison",
    "sensitivity": "analysis.sensitivity.finite_volume",
    "stability": "analysis.linear_stability",
    "continuation": "analysis.continuation",
    "branch": "analysis.branch",
    "fit": "analysis.fit",
    "fit_joint": "analysis.fit.joint",
    "case": "studies.case",
    "cases": "studies.cases",
    "scene": "studies.scene",
    "runner": "studies.runner",
    "sweeps": "studies.sweeps",
    "stress": "studies.stress",
    "executor": "studies.executor",
    "bench": "studies.bench",
    "storage": "io.netcdf",
    "files": "io.files",
    "warmup": "cli.warmup",
    "coarse_grain": "datasets.coarse_grain",
}


class _MovedModule(types.ModuleType):
    """An old module path: attributes are read from and written to the module
    that lives at the new path, so that a monkeypatch through the old path
    reaches the code."""

    def __getattr__(self, name: str) -> Any:
        target = self.__dict__.get("_target")
        if target is None:  # being set up by the import system
            raise AttributeError(name)
        return getattr(target, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name.startswith("__") or "_target" not in self.__dict__:
            super().__setattr__(name, value)  # the import system's own
        else:
            setattr(self._target, name, value)

    def __dir__(self) -> list[str]:
        return dir(self._target)


class _CallableMovedModule(_MovedModule):
    """An old module path that shares its name with the package's function
    (``granpde.relax``, ``granpde.fit``, ...): importing it binds it on the
    package, so it calls that function, which stays ``granpde.<name>``."""

    def __call__(self, *args, **kwargs):
        return getattr(self._target, self.__name__.rpartition(".")[2])(*args, **kwargs)


class _MovedLoader:
    # the loader protocol (create_module, exec_module), not importlib.abc's
    # base class: importing importlib.abc costs ~20 ms of `import granpde`
    def __init__(self, new: str, callable_: bool):
        self.new = new
        self.callable = callable_

    def create_module(self, spec):
        kind = _CallableMovedModule if self.callable else _MovedModule
        return kind(spec.name)

    def exec_module(self, module) -> None:
        target = importlib.import_module(self.new)
        module.__dict__["_target"] = target
        module.__doc__ = target.__doc__
        warnings.warn(
            f"{module.__name__} is deprecated; import from {self.new} (the "
            "module moved in granpde 0.3; the old path goes in the next release)",
            DeprecationWarning,
            stacklevel=_import_stacklevel(),
        )


def _import_stacklevel() -> int:
    """The stack level of the first frame outside the import system."""
    frame, level = sys._getframe(1), 1
    while frame is not None and (
        frame.f_code.co_filename.startswith("<frozen importlib")
        or frame.f_code.co_filename == __file__
        or "importlib" in frame.f_code.co_filename
    ):
        frame, level = frame.f_back, level + 1
    return level


class _MovedFinder:
    """Finds ``granpde.<old>`` for the old flat module paths."""

    def __init__(self, package: str, public: frozenset[str]):
        self.package = package
        self.public = public

    def find_spec(self, fullname: str, path=None, target=None):
        parent, _, old = fullname.rpartition(".")
        if parent != self.package or old not in MOVED_MODULES:
            return None
        new = f"{self.package}.{MOVED_MODULES[old]}"
        return importlib.machinery.ModuleSpec(
            fullname, _MovedLoader(new, old in self.public)
        )


def install_moved_modules(package: str, public) -> None:
    """Let the old module paths of ``package`` be imported (once per process)."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder(package, frozenset(public)))
