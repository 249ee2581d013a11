"""Names of a package loaded on first use (PEP 562), as scipy does.

A package's ``__init__`` names what it offers and the module that defines
each name; nothing is imported until a name is touched, so that ``import
granpde`` and the command line's ``--help`` stay instant.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping


def attach(
    package: str, exports: Mapping[str, str], modules: Iterable[str] = ()
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of a package with lazy names.

    Args:
        package: the package's ``__name__``.
        exports: each public name and the module (relative to ``package``,
            dotted) that defines it.
        modules: modules (relative) whose every public name the package
            also offers on first use (the home of a package's old flat
            module, e.g. ``granpde.steady`` for ``granpde.steady.solve``).

    Returns:
        ``(__getattr__, __dir__)`` to assign in the package's namespace.
    """
    exports = dict(exports)
    modules = tuple(modules)
    namespace = importlib.import_module(package).__dict__

    def __getattr__(name: str):
        module = exports.get(name)
        if module is not None:
            value = getattr(importlib.import_module(f"{package}.{module}"), name)
            namespace[name] = value
            return value
        if not name.startswith("_"):
            for module in modules:
                mod = importlib.import_module(f"{package}.{module}")
                if name in getattr(mod, "__all__", ()) or (
                    hasattr(mod, name) and not isinstance(getattr(mod, name), type(mod))
                ):
                    return getattr(mod, name)
            try:
                return importlib.import_module(f"{package}.{name}")
            except ModuleNotFoundError as err:
                if err.name != f"{package}.{name}":
                    raise  # the submodule exists but an import inside it failed
        msg = f"module {package!r} has no attribute {name!r}"
        raise AttributeError(msg)

    def __dir__() -> list[str]:
        return sorted({*namespace, *exports})

    return __getattr__, __dir__
