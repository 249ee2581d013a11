"""Files: `netcdf` (the CF-1.11 writer and the names, long names and units
every module uses) and `files` (atomic writes, the folder lock, the output
transaction)."""
