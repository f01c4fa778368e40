"""The agent as a whole: Algorithm 1 tags, presets, transfer, determinism, learning."""
import dataclasses
import os
import re

import numpy as np
import pytest

import kinematics as kin
from cgrail import CM, Agent, Config, ContextRecord, Goal, TrialRecord
from scene import N_TARGETS, Scene, SceneConfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEADERS = {9, 18, 32}            # comment lines of Algorithm 1 as typeset


def tagged_lines(text):
    """Algorithm 1 lines named by '# Alg.1 L<a>[-L<b>][, L<c>]' tags in ``text``."""
    lines = set()
    for tag in re.findall(r"Alg\.1 ((?:L\d+(?:-L\d+)?(?:, )?)+)", text):
        for a, b in re.findall(r"L(\d+)(?:-L(\d+))?", tag):
            lines.update(range(int(a), int(b or a) + 1))
    return lines


def algorithm_tags(*files):
    lines = set()
    for name in files:
        with open(os.path.join(ROOT, name)) as f:
            lines |= tagged_lines(f.read())
    return lines


def test_every_line_of_algorithm_1_is_tagged():
    tagged = algorithm_tags("cgrail.py", "expert.py")
    missing = sorted(set(range(1, 36)) - HEADERS - tagged)
    assert not missing, f"Algorithm 1 lines without a '# Alg.1 L<n>' tag: {missing}"
    # The time-step loop (lines 21-26) is tagged statement by statement in the compiled loop.
    assert {21, 22, 23, 24, 25, 26} <= algorithm_tags("expert.py")


def test_the_trial_function_carries_the_tags():
    import inspect
    source = inspect.getsource(Agent.run_trial)
    assert len(source.splitlines()) < 45
    assert {6, 7, 10, 11, 15, 16, 17, 19, 20, 21, 25, 27, 31, 33, 35} <= tagged_lines(source)


def run(system, trials, seed=0, **overrides):
    scene = Scene(SceneConfig(**overrides.pop("scene", {})))
    agent = Agent(Config.preset(system, **overrides), np.random.default_rng(seed), scene)
    return agent, [agent.run_trial() for _ in range(trials)]


@pytest.fixture(scope="module")
def runs():
    return {system: run(system, 1200) for system in ("bandit", "c_transfer", "smart_c_bandit")}


def test_records_carry_the_fields_of_the_log():
    _, records = run("c_grail", 30)
    fields = {f.name for f in dataclasses.fields(TrialRecord)}
    assert {"trial", "goal", "context", "phi_g", "arm", "expert_id", "steps", "outcome", "prior",
            "posterior", "delta_c", "transfer_attempted", "transfer_done", "feature_added",
            "contexts_created"} <= fields
    assert [r.trial for r in records] == list(range(1, 31))
    for r in records:
        assert len(r.context) == 9 and set(r.context) <= {"0", "1"}
        assert r.arm in kin.ARMS and 1 <= r.steps <= 700
        assert re.fullmatch(r"goal|timeout|target:[0-2]|obstacle:[0-8]", r.outcome)


def test_exploration_until_a_goal_is_discovered(runs):
    agent, records = runs["bandit"]
    first = next(i for i, r in enumerate(records) if r.new_goal >= 0)
    assert all(r.goal == -1 for r in records[:first + 1])
    assert all(r.goal >= 0 for r in records[first + 1:])
    targets = [g.target for g in agent.known_goals]
    assert len(targets) == len(set(targets)) <= N_TARGETS
    maps = [g.goal_map for g in agent.known_goals]
    for i in range(len(maps)):
        assert np.linalg.norm(maps[i]) == pytest.approx(1.0)
        for j in range(i + 1, len(maps)):
            assert float(np.vdot(maps[i], maps[j])) == 0.0


def test_bandit_never_adds_a_context(runs):
    agent, records = runs["bandit"]
    assert agent.known_goals
    for goal in agent.known_goals:
        assert goal.ucf == [] and list(goal.contexts) == [()]
    assert all(r.feature_added == -1 and not r.transfer_attempted for r in records)
    assert any(r.outcome.startswith("obstacle") for r in records)   # there was a reason to


def test_c_transfer_sees_all_nine_bits_from_the_start(runs):
    agent, records = runs["c_transfer"]
    for goal in agent.known_goals:
        assert goal.ucf == list(range(9))
        assert all(len(ctx) == 9 for ctx in goal.contexts)
        assert len(goal.contexts) > 50
    for r in records:
        if r.goal >= 0:
            assert r.phi_g == ",".join(f"{k}:{b}" for k, b in enumerate(r.context))
            assert r.feature_added == -1


def test_smart_c_bandit_adds_a_feature_only_after_an_obstacle_hit_while_competent():
    threshold = 0.05            # low, so that a short run makes several additions
    agent, records = run("smart_c_bandit", 1500, competence_threshold=threshold)
    added = [r for r in records if r.feature_added >= 0]
    assert added
    for r in added:
        assert r.outcome == f"obstacle:{r.feature_added}" and r.prior > threshold
    assert not any(r.transfer_attempted for r in records)
    for goal in agent.known_goals:            # each added feature is in that goal's ucf once
        assert len(goal.ucf) == len(set(goal.ucf))
        ours = {r.feature_added for r in added if r.goal == goal.index}
        assert ours == set(goal.ucf)


def test_smart_context_detector_rule():
    agent = Agent(Config.preset("smart_c_bandit"), np.random.default_rng(0))
    agent.known_goals.append(Goal(0, np.zeros((60, 80)), target=0))
    assert agent.smart_context_detector(0, "obstacle:4", 30, prior_prob=0.3) == -1   # not competent
    assert agent.smart_context_detector(0, "timeout", 700, prior_prob=0.9) == -1     # not a hit
    assert agent.smart_context_detector(0, "target:1", 40, prior_prob=0.9) == -1     # not an obstacle
    assert agent.smart_context_detector(0, "obstacle:4", 30, prior_prob=0.45) == 4
    assert agent.smart_context_detector(0, "obstacle:4", 30, prior_prob=0.45) == -1  # already in
    assert agent.known_goals[0].ucf == [4]
    for system in ("bandit", "c_transfer"):
        other = Agent(Config.preset(system), np.random.default_rng(0))
        other.known_goals.append(Goal(0, np.zeros((60, 80)), target=0))
        assert other.smart_context_detector(0, "obstacle:4", 30, prior_prob=0.9) == -1


def agent_with_competent_source(system="c_grail"):
    """One goal with a competent context (chi = 1) and a new one, hand-made."""
    agent = Agent(Config.preset(system), np.random.default_rng(5))
    goal = Goal(0, np.zeros((60, 80)), target=0, ucf=[1])
    source, target = ContextRecord(serial=0), ContextRecord(serial=1)
    goal.contexts = {((1, 0),): source, ((1, 1),): target}
    agent.known_goals.append(goal)
    for _ in range(20):
        agent.update_competence(0, ((1, 0),), 1)          # chi = 1: a transfer source
    source.expert_values[:] = [0.2, 0.9]                  # the right arm's expert is best
    for arm in range(2):
        expert = agent._expert_of(source, arm)
        expert.actor_w[:] = agent.rng.normal(size=expert.actor_w.shape)
        expert.critic_w[:] = agent.rng.normal(size=expert.critic_w.shape)
    return agent, source, target


def test_transfer_picks_the_best_expert_of_a_competent_context_half_of_the_time():
    agent, source, target = agent_with_competent_source()
    picks = [agent.transfer_source(0, ((1, 1),), prior_prob=0.0) for _ in range(400)]
    chosen = [p for p in picks if p is not None]
    assert 150 < len(chosen) < 250                        # transfer probability 0.5
    assert all(p is source.experts[1] for p in chosen)
    assert agent.transfer_source(0, ((1, 1),), prior_prob=0.5) is None    # competent enough
    agent_sb, _, _ = agent_with_competent_source("smart_c_bandit")
    assert all(agent_sb.transfer_source(0, ((1, 1),), 0.0) is None for _ in range(50))


def test_transfer_copies_the_policy_only_after_a_successful_source_trial():
    agent, source, target = agent_with_competent_source()
    src = source.experts[1]
    assert agent.transfer(src, target, gm=0) is False
    assert target.experts == [None, None]                 # nothing copied, nothing made
    assert agent.transfer(src, target, gm=1) is True
    copied = target.experts[1]
    assert copied is not src and copied.arm == src.arm
    for name in ("actor_w", "actor_b", "critic_w", "critic_b"):
        np.testing.assert_array_equal(getattr(copied, name), getattr(src, name))
    assert copied.noise_decrease == 0.0                   # d is the target's own


def test_c_grail_transfers_in_a_run_and_only_copies_on_success():
    # Thresholds that make transfers frequent in a short run; the rules stay the paper's.
    agent, records = run("c_grail", 1500, competence_threshold=0.05, transfer_threshold=0.1)
    attempted = [r for r in records if r.transfer_attempted]
    done = [r for r in records if r.transfer_done]
    assert attempted and done
    assert all(r.transfer_attempted and r.gm == 1 for r in done)
    assert all(r.prior < 0.4 for r in attempted)
    assert all(not r.transfer_done for r in attempted if r.gm == 0)


def test_same_seed_same_records_different_seed_different_records():
    a = [dataclasses.astuple(r) for r in run("c_grail", 300, seed=3)[1]]
    b = [dataclasses.astuple(r) for r in run("c_grail", 300, seed=3)[1]]
    c = [dataclasses.astuple(r) for r in run("c_grail", 300, seed=4)[1]]
    assert a == b
    assert a != c


def test_agent_needs_the_run_generator():
    with pytest.raises(ValueError, match="rng"):
        Agent(Config())


def test_c_grail_learns_to_reach_a_target_in_the_empty_context():
    """Learning smoke test: no obstacles, 2,500 trials; some goal reaches 80% success."""
    agent, records = run("c_grail", 2500, seed=0, scene={"obstacle_prob": 0.0})
    best = 0.0
    for goal in agent.known_goals:
        attempts = [r.gm for r in records if r.goal == goal.index]
        if len(attempts) >= 200:
            best = max(best, float(np.mean(attempts[-200:])))
    assert best >= 0.8
    assert CM(np.zeros(9, np.uint8), []) == ()
