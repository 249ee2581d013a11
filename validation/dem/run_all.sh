#!/bin/sh
# Run every case of cases.toml in order, one after the other, on one core.
#   validation/dem/run_all.sh [OUT]   (default /work/dem-runs or $GRANPDE_DEM_RUNS)
# A case already done is skipped, a killed one resumes from its restart file;
# a case that fails is reported and the next one runs. Then the NetCDF files.
set -u
HERE=$(cd "$(dirname "$0")" && pwd)
OUT=${1:-${GRANPDE_DEM_RUNS:-/work/dem-runs}}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
PY=${PYTHON:-python}
CASES=$($PY -c "import tomllib,sys; print(' '.join(tomllib.load(open(sys.argv[1],'rb'))['case']))" "$HERE/cases.toml")
for c in $CASES; do
    start=$(date +%s)
    echo "$(date -u +%FT%TZ) start $c"
    nice -n 5 $PY "$HERE/run_case.py" "$c" --out "$OUT"
    rc=$?
    echo "$(date -u +%FT%TZ) end $c status $rc after $(( $(date +%s) - start )) s"
    if [ -f "$HERE/to_netcdf.py" ] && [ $rc -eq 0 ]; then
        $PY "$HERE/to_netcdf.py" "$c" --out "$OUT" || echo "to_netcdf $c failed"
    fi
done
