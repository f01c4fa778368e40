"""The per-trial log of a fixed seed, pinned: optimisations must not change the numbers.

If a change is *meant* to alter the numbers (a new scene, a fixed bug), recompute the hashes
with the snippet in the docstring of ``golden`` and say so in the commit message.
"""
import dataclasses
import hashlib

import numpy as np
import pytest

from cgrail import Agent, Config, TrialRecord

GM = [f.name for f in dataclasses.fields(TrialRecord)].index("gm")

GOLDEN = {
    "c_grail": "2faa6c1f4b82c11a738bf8364a5aee91a56c65786f1b52a00b0a4fcd3d2988d5",
    "c_transfer": "369a5b8abb4cf652c266173f77819a4fdc99e1f2eaa301b25c514b11add5d78a",
    "smart_c_bandit": "e4b395c0781aa9da86ffb3f88e9b2acd1e12be00770dd937565d44ebcaeb4657",
}


def golden(system, trials=400, seed=2024):
    """sha256 of the repr of the records' tuples of ``trials`` trials of ``system``."""
    agent = Agent(Config.preset(system), np.random.default_rng(seed))
    records = [dataclasses.astuple(agent.run_trial()) for _ in range(trials)]
    return hashlib.sha256(repr(records).encode()).hexdigest(), records


@pytest.mark.parametrize("system", sorted(GOLDEN))
def test_the_log_of_seed_2024_is_unchanged(system):
    digest, records = golden(system)
    assert sum(r[GM] for r in records) > 20      # the pinned log contains successes
    assert digest == GOLDEN[system]
