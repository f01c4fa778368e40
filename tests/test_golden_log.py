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
    "c_grail": "dc39982d028f3e2a0481090d28bd334765568a2120c2ab27a4ac766148bfb942",
    "c_transfer": "27fa9aeca6b726d0a23f5cf7dfb698eddbbf475587242040e91fa18de7a3fa52",
    "smart_c_bandit": "82116545d6b8b2424ba8f47a07196ba58cfde421de351883a3d62319d46649fb",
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
