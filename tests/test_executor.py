"""granpde.executor: the LocalCluster it starts."""

from __future__ import annotations

import socket
import warnings

import pytest

from granpde.executor import Executor


@pytest.mark.slow
def test_local_cluster_leaves_port_8787_alone():
    """With port 8787 taken (another cluster on the machine, as when several
    people share it), a new LocalCluster says nothing about it: before, its
    scheduler's HTTP server went for 8787 and every sweep and stress printed
    Dask's "Port 8787 is already in use" (and an "unclosed socket")."""
    holder = socket.socket()
    try:
        holder.bind(("", 8787))
        holder.listen()
    except OSError:
        pass  # taken already: by another cluster, the case of the test
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            results = []
            Executor(workers=1, progress=False).map(
                sorted, [3, 1, 2], on_result=results.append
            )
    finally:
        holder.close()
    assert sorted(x for r in results for x in r) == [1, 2, 3]
    said = [str(w.message) for w in caught]
    assert not [s for s in said if "8787" in s or "unclosed" in s], said
