"""Files of fit data for the tests of fit's units: a Dataset as a CSV file."""

from __future__ import annotations

import xarray as xr


def write_csv(ds: xr.Dataset, path, rename=None) -> str:
    """``ds`` as a CSV file at ``path`` (columns renamed by ``rename``)."""
    frame = ds.to_dataframe().reset_index()
    if rename:
        frame = frame.rename(columns=rename)
    frame.to_csv(path, index=False)
    return str(path)
