#!/usr/bin/env bash
# One mutant's tests: mutation/test.sh "CALLERS" TEST_FILE...
# numba's cache folder is named by the hash of every compiled module (compiled/cache.py), so a
# mutant of one gets a fresh folder; CALLERS (module names) lists any other cache to clear
# first, if one is ever needed.
set -u
for module in $1; do
    rm -f __pycache__/"$module".*.nbi __pycache__/"$module".*.nbc
done
shift
exec python -m pytest -x -q -p no:cacheprovider -p no:randomly "$@"
