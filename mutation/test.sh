#!/usr/bin/env bash
# One mutant's tests: mutation/test.sh "CALLERS" TEST_FILE...
# numba reloads a cached kernel unless its own file changed, so a kernel that calls into the
# mutated module (expert.py's step loop calls scene.py's and kinematics.py's) would run the
# unmutated copy it was compiled with. The caches of the CALLERS' modules go first.
set -u
for module in $1; do
    rm -f __pycache__/"$module".*.nbi __pycache__/"$module".*.nbc
done
shift
exec python -m pytest -x -q -p no:cacheprovider -p no:randomly "$@"
