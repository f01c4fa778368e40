#!/usr/bin/env bash
# Mutation testing of the algorithm and the world, on demand (not in CI; about an hour for
# cgrail and the step loop on 2 cores). cosmic-ray mutates one module at a time, each mutant in a
# worker's own clone of the committed checkout, and runs the tests that cover it
# (mutation/<module>.toml); docs/mutation.md records the score and every surviving mutant.
#
#   pip install cosmic-ray gitpython && mutation/run.sh [cgrail actor_critic step_loop scene kinematics]
#
# Sessions (resumable: run again to finish one) and reports go to $MUTATION_WORK.
# MUTATION_SAMPLE=N keeps a seeded random N of a new session's mutants (mutation/sample.py):
# every one of scene.py's would take about 7 hours. MUTATION_RETRY=1 runs the survivors again.
set -euo pipefail
cd "$(dirname "$0")/.."
work=${MUTATION_WORK:-/tmp/cgrail-mutation}
modules=${*:-cgrail actor_critic step_loop}
mkdir -p "$work"
# Two workers (ports 9871, 9872, as in the configs), each in its own clone of HEAD.
cr-http-workers mutation/cgrail.toml "$(pwd)" > "$work/workers.log" 2>&1 &
workers=$!
trap 'kill $workers 2>/dev/null; pkill -f "cosmic-ray --verbosity INFO http-worker" || true' EXIT
for port in 9871 9872; do              # wait until both workers answer (cloning takes a while)
    until python -c "import socket; socket.create_connection(('localhost', $port), 1)" 2>/dev/null; do
        sleep 1
    done
done
for m in $modules; do
    session="$work/$m.sqlite"
    if [ ! -e "$session" ]; then
        cosmic-ray init "mutation/$m.toml" "$session"
        cr-filter-operators "$session" "mutation/$m.toml"
        if [ -n "${MUTATION_SAMPLE:-}" ]; then
            python mutation/sample.py "$session" "$MUTATION_SAMPLE"
        fi
    fi
    # A mutant whose worker failed (not its tests) is tried again; with MUTATION_RETRY=1 the
    # survivors too (after new tests, to see them killed).
    python -c "import sqlite3, sys; db = sqlite3.connect(sys.argv[1]); db.execute(\"delete from work_results where worker_outcome = 'ABNORMAL'\" + (\" or test_outcome = 'SURVIVED'\" if sys.argv[2] == '1' else '')); db.commit()" "$session" "${MUTATION_RETRY:-0}"
    cosmic-ray exec "mutation/$m.toml" "$session"
    cr-report "$session" --show-pending > "$work/$m.txt"
    tail -n 4 "$work/$m.txt"
done
