"""The per-trial log of a fixed seed, pinned: optimisations must not change the numbers.

1,500 trials of each system from seed 2024 in the main scene: long enough to hold splits
(features added to ucf_g), transfer trials and copies (the test below checks that they are
there), so that a change of the detector's or the transfer's rules changes a hash. If a
change is *meant* to alter the numbers (a new scene, a fixed bug), recompute the hashes with
``golden`` and say so in the commit message.
"""
import dataclasses
import hashlib

import numpy as np
import pytest

import compiled
from cgrail import Agent, Config, TrialRecord

FIELDS = [f.name for f in dataclasses.fields(TrialRecord)]
TRIALS, SEED = 1500, 2024

GOLDEN = {
    "bandit": "19dffe495d7a8623fa34ab9501fb84db2c0dad2faa58fdc20e5db1c73a7b885f",
    "c_grail": "b4d1b651c7d0ea396c44bc070422326c30aeaf2e9aff09877a92549e0810c9e9",
    "c_transfer": "92ddacfacd671c772802f833546e1b4e498be1845e2c3b0a0d663d193b696d40",
    "smart_c_bandit": "473f171fea268c0423ad8f3c6f4581553a3520813efed2413839bed274615599",
}


def golden(system, trials=TRIALS, seed=SEED):
    """sha256 of the repr of the records' tuples of ``trials`` trials of ``system``."""
    agent = Agent(Config.preset(system), np.random.default_rng(seed), engine=compiled.ENGINE)
    records = [dataclasses.astuple(agent.run_trial()) for _ in range(trials)]
    return hashlib.sha256(repr(records).encode()).hexdigest(), records


def count(records, field, predicate=bool):
    i = FIELDS.index(field)
    return sum(1 for r in records if predicate(r[i]))


@pytest.mark.parametrize("system", sorted(GOLDEN))
def test_the_log_of_seed_2024_is_unchanged(system):
    digest, records = golden(system)
    assert count(records, "gm") > 100                  # the pinned log contains successes
    if system in ("c_grail", "smart_c_bandit"):
        assert count(records, "feature_added", lambda k: k >= 0) >= 3     # splits
    if system in ("c_grail", "c_transfer"):
        assert count(records, "transfer_attempted") > 10 and count(records, "transfer_done") >= 1
    assert digest == GOLDEN[system]
