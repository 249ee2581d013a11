"""A full disk, found before writing where the size is known: the free space
of a folder (:func:`free_space`), the check of an output's size against it
(:func:`check_free_space`) and the :class:`~granpde.core.errors.DiskFullError`
that names the file and the room it needs.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from ..core.errors import DiskFullError
from ..core.errors import free_space as free_space  # its home for io

__all__ = ["check_free_space"]


def check_free_space(path: str | os.PathLike, need: int) -> None:
    """Refuse, before writing, an output of ``need`` bytes that cannot fit.

    The device must hold the file rounded up to whole blocks, plus one block
    (the file's metadata, and the temporary living beside an old version).

    Raises:
        DiskFullError: less room in the folder of ``path`` than that.
    """
    folder = Path(path).parent
    try:
        st = os.statvfs(folder)
    except OSError:
        return  # cannot measure: the write itself is guarded
    block = st.f_frsize or 4096
    free = st.f_bavail * block
    if (-(-need // block) + 1) * block > free:
        raise DiskFullError(path, need, free)


def _disk_full(err: OSError) -> bool:
    return err.errno in (errno.ENOSPC, errno.EDQUOT)
