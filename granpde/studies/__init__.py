"""Studies of many cases: `case` (the per-case pipeline), `cases` (the
catalogue), `scene` and `runner` (scene files), `sweeps`, `stress`, `bench`
and `executor` (Dask or in-process)."""
