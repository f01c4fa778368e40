"""Keep a seeded random sample of a cosmic-ray session's mutants; skip the rest.

    python mutation/sample.py SESSION N [SEED]

For a module whose every mutant would take longer than a session (scene.py: 1,339 mutants at
about 40 s each), the score of a random sample estimates the whole one's: the mutants outside
it are recorded as SKIPPED, as cosmic-ray's own operator filter records its exclusions.
"""
import sqlite3
import sys

import numpy as np


def keep_sample(session: str, n: int, seed: int = 0) -> int:
    db = sqlite3.connect(session)
    pending = sorted(row[0] for row in db.execute(
        "select job_id from work_items where job_id not in (select job_id from work_results)"))
    if n >= len(pending):
        return len(pending)
    kept = set(np.random.default_rng(seed).choice(pending, size=n, replace=False))
    db.executemany(
        "insert into work_results (job_id, worker_outcome, output, test_outcome, diff) "
        "values (?, 'SKIPPED', ?, NULL, NULL)",
        [(job, f"outside the random sample of {n} (seed {seed})")
         for job in pending if job not in kept])
    db.commit()
    return n


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    print(keep_sample(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) == 4 else 0),
          "mutants kept")
