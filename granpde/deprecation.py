"""Renamed keywords of the public functions, accepted for a while with a warning.

The package face uses one name per concept (docs/architecture.md, "Names"):
``initial`` for a warm start, ``out`` for the one file a function writes and
``out_dir`` for the folder of a function that writes several. The names used
before are accepted with a :class:`DeprecationWarning` through
:func:`renamed_keyword`.
"""

from __future__ import annotations

import warnings
from typing import Any

__all__ = ["renamed_keyword"]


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
