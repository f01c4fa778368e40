"""The two engines are one model: the same per-trial log, sha256 for sha256 (issue 34).

``cgrail.PLAIN`` runs the model as it reads (actor_critic.run_steps, Pinocchio's forward
kinematics, scene.py's contact and camera, numpy's softmax and Generator.choice);
``compiled.ENGINE`` runs the same model through numba kernels that reassociate and fuse the
expert's sums. Their weights and postures differ in the last bits (tests/test_compiled.py
bounds them); what a trial does, and so every field of the log, is the same:

- each of the four systems, 300 trials from seed 0 (C-Transfer's first transfer trials, with
  learning off, among them; splits in the smart detector's systems);
- a stretch of C-GRAIL (seed 2, trials 721-760) holding a split, transfer trials and a copy,
  each engine continuing from one agent at trial 720;
- the held-out trials (learning off) of that agent at the stretch's end.

``python -m harness.engine_check`` measures the same over 10,000 trials per system: no
attempt differed (docs/design.md, "Two engines, one model").
"""
import copy
import dataclasses
import hashlib
import pickle

import numpy as np
import pytest

import compiled
from cgrail import PLAIN, SYSTEMS, Agent, Config, TrialRecord
from harness import experiment

FIELDS = [f.name for f in dataclasses.fields(TrialRecord)]


def log_sha256(records) -> str:
    """The sha256 of the records as a run's per-trial log file holds them."""
    return hashlib.sha256(experiment.log_text([experiment.log_row(r) for r in records])).hexdigest()


def count(records, field, predicate=bool) -> int:
    return sum(1 for r in records if predicate(getattr(r, field)))


@pytest.mark.long(20)
@pytest.mark.parametrize("system", SYSTEMS)
def test_each_system_logs_the_same_300_trials_from_seed_0_on_both_engines(system):
    logs = {}
    for engine in (compiled.ENGINE, PLAIN):
        agent = Agent(Config.preset(system), np.random.default_rng(0), engine=engine)
        logs[engine.name] = [agent.run_trial() for _ in range(300)]
    plain, fast = logs["plain"], logs["compiled"]
    first = next((i for i, (a, b) in enumerate(zip(plain, fast)) if a != b), None)
    assert first is None, f"trial {first + 1} differs: {plain[first]} against {fast[first]}"
    assert log_sha256(plain) == log_sha256(fast)
    assert count(plain, "gm") > 20 and count(plain, "new_goal", lambda g: g >= 0) == 3
    if system in ("smart_c_bandit", "c_grail"):
        assert count(plain, "feature_added", lambda k: k >= 0) >= 2       # splits
    if system == "c_transfer":
        assert count(plain, "transfer_attempted") >= 1                    # learning off


@pytest.fixture(scope="module")
def stretch(made_once):
    """C-GRAIL, seed 2, at trial 720 (made by the compiled engine), then trials 721-760 on
    each engine from copies of that one agent; returns (the two agents, their records),
    made once for the session."""
    def make(folder):
        start = Agent(Config.preset("c_grail"), np.random.default_rng(2), engine=compiled.ENGINE)
        for _ in range(720):
            start.run_trial()
        agents, records = {}, {}
        for engine in (compiled.ENGINE, PLAIN):
            agent = copy.deepcopy(start)
            agent.engine = engine
            records[engine.name] = [agent.run_trial() for _ in range(40)]
            agents[engine.name] = agent
        (folder / "stretch.pkl").write_bytes(pickle.dumps((agents, records)))
    return pickle.loads((made_once("engines-stretch", make) / "stretch.pkl").read_bytes())


@pytest.mark.long(8)
def test_a_stretch_with_a_split_transfer_trials_and_a_copy_logs_the_same(stretch):
    _, records = stretch
    plain, fast = records["plain"], records["compiled"]
    assert [dataclasses.astuple(r) for r in plain] == [dataclasses.astuple(r) for r in fast]
    assert log_sha256(plain) == log_sha256(fast)
    assert count(plain, "feature_added", lambda k: k >= 0) >= 1           # a split
    assert count(plain, "transfer_attempted") >= 1                        # learning off
    assert count(plain, "transfer_done") >= 1                             # a copy


def test_held_out_trials_give_the_same_outcomes_on_both_engines(stretch):
    """The final evaluation's trials (learning off, their own Generator): the same goal,
    boxes, length, object touched, camera event and goal matching, trial for trial."""
    agents, _ = stretch

    def outcomes(agent):
        return [(t.goal.index, t.phi.tolist(), t.attempt.steps, t.attempt.touched, t.gm,
                 None if t.attempt.change is None else t.attempt.change.tobytes())
                for t in experiment.held_out_trials(agent, np.random.default_rng([9, 1]), 10)]

    plain, fast = outcomes(agents["plain"]), outcomes(agents["compiled"])
    assert plain == fast
    assert len(plain) == 10 * len(agents["plain"].known_goals) == 30
    assert 0 < sum(gm for *_, gm, _ in plain) < len(plain)       # successes and failures


@pytest.mark.long(8)
def test_run_paper_runs_the_plain_model_end_to_end_to_the_compiled_engines_results(tmp_path):
    """``run_paper.py --engine plain``: a whole run (training, held-out evaluations, the
    final evaluation, the summary) on the model itself, its final.json the compiled run's,
    the log's sha256 included."""
    import json
    import os
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    finals = {}
    for engine in ("plain", "compiled"):
        out = tmp_path / engine
        subprocess.run([sys.executable, "run_paper.py", "--systems", "c_grail", "--seeds", "1",
                        "--trials", "24", "--checkpoint-every", "12", "--eval-every", "12",
                        "--eval-trials", "2", "--final-eval-trials", "3", "--jobs", "1",
                        "--no-progress", "--no-figures", "--engine", engine, "--out", str(out)],
                       cwd=root, check=True, capture_output=True, timeout=600)
        with open(out / "runs" / "c_grail-seed0" / "final.json") as f:
            finals[engine] = json.load(f)
    assert finals["plain"] == finals["compiled"]
    assert len(finals["plain"]["evaluation"]) == 2 and finals["plain"]["log_sha256"]


@pytest.mark.long(3)
def test_temperatures_whose_softmax_overflowed_run_alike_on_both_engines():
    """--set goal_tau=1e-320 and expert_tau=1e-310 were accepted, then the compiled draw
    returned an index past the end (IndexError) where the plain one raised numpy's
    "Probabilities contain NaN". Now both run the greedy limit, the same log."""
    logs = {}
    for engine in (compiled.ENGINE, PLAIN):
        agent = Agent(Config(goal_tau=1e-320, expert_tau=1e-310), np.random.default_rng(0),
                      engine=engine)
        logs[engine.name] = [agent.run_trial() for _ in range(60)]
    assert logs["plain"] == logs["compiled"]
    assert count(logs["plain"], "goal", lambda g: g >= 0) > 20        # the selectors drew
