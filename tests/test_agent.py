"""The agent as a whole: Algorithm 1 tags, presets, transfer, determinism, learning."""
import ast
import dataclasses
import inspect
import math
import os
import pickle
import re
import textwrap

import numpy as np
import pytest

import compiled
import kinematics as kin
from actor_critic import Transition
from cgrail import (CM, GM, Agent, Attempt, Config, ContextRecord, Goal, TrialRecord, image_centroid,
                    parent_context)
from scene import FIRST_OBSTACLE_ID, N_TARGETS, NO_CONTACT, Scene, SceneConfig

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
    tagged = algorithm_tags("cgrail.py", "actor_critic.py")
    missing = sorted(set(range(1, 36)) - HEADERS - tagged)
    assert not missing, f"Algorithm 1 lines without a '# Alg.1 L<n>' tag: {missing}"
    # The time-step loop (lines 21-26) is tagged statement by statement in the plain loop,
    # but for L25: goal matching needs the camera, and the agent has it (cgrail.py).
    assert {21, 22, 23, 24, 26} <= algorithm_tags("actor_critic.py")


def test_the_trial_function_carries_the_tags():
    source = inspect.getsource(Agent.run_trial)
    assert len(source.splitlines()) < 45
    assert {6, 7, 10, 11, 15, 16, 17, 19, 20, 21, 25, 27, 31, 33, 35} <= tagged_lines(source)


def test_run_trial_lists_the_steps_of_algorithm_1_in_its_order():
    """In Algorithm 1's order, but for the tags marked ", moved": the transfer (L16-L17), which
    section IV-B.7 runs in the trial of a goal with low competence, not at a new context."""
    source = inspect.getsource(Agent.run_trial)
    firsts = [int(n) for n in re.findall(r"# Alg\.1 L(\d+)\b(?!, moved)", source)]
    moved = [int(n) for n in re.findall(r"# Alg\.1 L(\d+), moved", source)]
    assert moved == [16, 17]
    assert firsts == sorted(firsts), f"tags out of Algorithm 1's order: {firsts}"
    assert firsts[0] == 6 and firsts[-1] == 33


TAG = re.compile(r"# (Alg\.1 L\d+|not in Alg\.1)")


def test_every_statement_of_run_trial_is_tagged_or_marked_outside_algorithm_1():
    """Each statement (a compound one by its header) carries '# Alg.1 L<n>' or says
    '# not in Alg.1' on one of its lines."""
    source = textwrap.dedent(inspect.getsource(Agent.run_trial))
    lines = source.splitlines()
    function = ast.parse(source).body[0]
    for node in function.body[1:]:                        # after the docstring
        for stmt in [node] + [s for s in ast.walk(node) if isinstance(s, ast.stmt)][1:]:
            end = stmt.test.end_lineno if isinstance(stmt, ast.If) else stmt.end_lineno
            text = "\n".join(lines[stmt.lineno - 1:end])
            assert TAG.search(text), f"run_trial, untagged: {text.strip()}"


def run(system, trials, seed=0, **overrides):
    scene = Scene(SceneConfig(**overrides.pop("scene", {})))
    agent = Agent(Config.preset(system, **overrides), np.random.default_rng(seed), scene, engine=compiled.ENGINE)
    return agent, [agent.run_trial() for _ in range(trials)]


@pytest.fixture(scope="module")
def runs(made_once):
    """1,200 trials of three systems, run once for the session."""
    folder = made_once("agent-runs", lambda out: (out / "runs.pkl").write_bytes(pickle.dumps(
        {system: run(system, 1200) for system in ("bandit", "c_transfer", "smart_c_bandit")})))
    return pickle.loads((folder / "runs.pkl").read_bytes())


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


def hit_attempt(agent, obstacle, steps=30, arm=0, q=None):
    """A trial that ended on ``obstacle`` (0..8) with the scoop at posture ``q``."""
    q = kin.HOME_ANGLES if q is None else np.asarray(q, float)
    return Attempt(arm=arm, steps=steps, touched=FIRST_OBSTACLE_ID + obstacle,
                   q_trajectory=np.array([kin.HOME_ANGLES, q]), commands=np.zeros((1, 4)),
                   last_step=Transition(np.zeros(625), 0.0, np.zeros(4), np.zeros(4)), change=None,
                   scoop=kin.scoop_point(kin.ARMS[arm], q))


def goal_seen_at(agent, attempt, offset_px):
    """A goal whose image centroid lies ``offset_px`` pixels from where the hit is seen."""
    row, col = agent.scene.image_position(kin.scoop_point(kin.ARMS[attempt.arm],
                                                          attempt.q_trajectory[-1]))
    goal = Goal(len(agent.known_goals), np.zeros((60, 80)), target=0,
                centroid=(row + 0.6 * offset_px, col - 0.8 * offset_px))
    agent.known_goals.append(goal)
    return goal.index


def test_smart_context_detector_rule():
    agent = Agent(Config.preset("smart_c_bandit"), np.random.default_rng(0), engine=compiled.ENGINE)
    hit = hit_attempt(agent, 4)
    g = goal_seen_at(agent, hit, 3.0)
    assert agent.smart_context_detector(g, hit, prior_prob=0.3) == (-1, pytest.approx(3.0))  # not competent
    assert agent.smart_context_detector(g, hit, prior_prob=0.4)[0] == -1     # at the threshold: not above
    timeout = dataclasses.replace(hit, touched=NO_CONTACT, steps=700)
    assert agent.smart_context_detector(g, timeout, prior_prob=0.9) == (-1, -1.0)   # not a hit
    target = dataclasses.replace(hit, touched=1)
    assert agent.smart_context_detector(g, target, prior_prob=0.9) == (-1, -1.0)    # not an obstacle
    last_step = dataclasses.replace(hit, steps=700)      # failure & t < T: a hit at t = T is not one
    assert agent.smart_context_detector(g, last_step, prior_prob=0.9)[0] == -1
    assert agent.smart_context_detector(g, hit, prior_prob=0.45)[0] == 4
    assert agent.smart_context_detector(g, hit, prior_prob=0.45)[0] == -1   # already in
    assert agent.known_goals[g].ucf == [4]
    for system in ("bandit", "c_transfer"):
        other = Agent(Config.preset(system), np.random.default_rng(0), engine=compiled.ENGINE)
        g = goal_seen_at(other, hit, 3.0)
        assert other.smart_context_detector(g, hit, prior_prob=0.9)[0] == -1


def test_smart_context_detector_adds_only_obstacles_hit_in_proximity_of_the_goal():
    """Section III: the features of "a contacted object in proximity of the target". The
    hit is placed by hand just inside and just outside D pixels of the goal's centroid."""
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0), engine=compiled.ENGINE)
    d = agent.config.detector_proximity_px
    q = kin.HOME_ANGLES + np.array([-0.6, 0.2, 0.1, 0.4])
    hit = hit_attempt(agent, 2, q=q, arm=1)
    near, far = goal_seen_at(agent, hit, d - 0.2), goal_seen_at(agent, hit, d + 0.2)
    assert agent.smart_context_detector(far, hit, prior_prob=0.9) == (-1, pytest.approx(d + 0.2))
    assert agent.smart_context_detector(near, hit, prior_prob=0.9) == (2, pytest.approx(d - 0.2))
    assert agent.known_goals[near].ucf == [2] and agent.known_goals[far].ucf == []
    literal = Agent(Config.preset("c_grail", detector_proximity_px=math.inf), np.random.default_rng(0), engine=compiled.ENGINE)
    g = goal_seen_at(literal, hit, 40.0)                  # without the rule: any distance
    assert literal.smart_context_detector(g, hit, prior_prob=0.9)[0] == 2


def test_the_goals_centroid_is_where_its_event_is_seen():
    scene = Scene()
    event = np.zeros((60, 80))
    event[10:13, 20:25] = 1.0                       # rows 10-12, columns 20-24
    assert image_centroid(event) == (11.0, 22.0)
    assert scene.image_position(scene.target_centres[0]) == pytest.approx(
        image_centroid(scene.touch_event(np.zeros(9, np.uint8), 0, [], [])), abs=0.5)


def agent_with_competent_source(system="c_grail"):
    """One goal with a competent context (chi = 1) and a new one, hand-made."""
    agent = Agent(Config.preset(system), np.random.default_rng(5), engine=compiled.ENGINE)
    goal = Goal(0, np.zeros((60, 80)), target=0, ucf=[1])
    source, target = ContextRecord(), ContextRecord()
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
    picks = [agent.transfer_source(0, ((1, 1),), prior_prob=0.0)[1] for _ in range(400)]
    chosen = [p for p in picks if p is not None]
    assert 150 < len(chosen) < 250                        # transfer probability 0.5
    assert all(p is source.experts[1] for p in chosen)
    assert agent.transfer_source(0, ((1, 1),), prior_prob=0.5)[1] is None    # competent enough
    agent_sb, _, _ = agent_with_competent_source("smart_c_bandit")
    assert all(agent_sb.transfer_source(0, ((1, 1),), 0.0)[1] is None for _ in range(50))


def test_transfer_is_attempted_with_the_transfer_probability():
    for p, low, high in ((0.9, 330, 390), (0.1, 15, 70)):
        agent, source, _ = agent_with_competent_source()
        agent.config = Config.preset("c_grail", transfer_prob=p)
        picks = [agent.transfer_source(0, ((1, 1),), prior_prob=0.0)[1] for _ in range(400)]
        assert low < sum(s is not None for s in picks) < high


def test_the_held_out_expert_is_the_selectors_best_or_an_untrained_one():
    agent, source, target = agent_with_competent_source()
    goal = agent.known_goals[0]
    known = np.zeros(9, np.uint8)                          # feature 1 absent: the source
    assert agent.best_expert(goal, known, np.random.default_rng(0)) is source.experts[1]
    unmet = np.zeros(9, np.uint8)
    unmet[1] = 1                                           # the target context, no expert yet
    fresh = agent.best_expert(goal, unmet, np.random.default_rng(0))
    assert fresh.expert_id == -1 and not fresh.actor_w.any() and target.experts == [None, None]
    arms = {agent.best_expert(goal, unmet, np.random.default_rng(k)).arm for k in range(30)}
    assert arms == {0, 1}                                  # either arm, at random
    goal.ucf.append(5)                                     # a context never met at all
    assert agent.best_expert(goal, known, np.random.default_rng(0)).expert_id == -1


def test_a_transfer_source_is_any_other_competent_context_and_strictly_above_07():
    agent, source, target = agent_with_competent_source()
    goal = agent.known_goals[0]
    # Seen from the source's own context, the other one (after it in tuple order) is the
    # only candidate once it is competent too; the context itself never is.
    for _ in range(20):
        agent.update_competence(0, ((1, 1),), 1)
    target.expert_values[:] = [0.1, 0.8]
    best = agent._expert_of(target, 1)
    picks = {id(agent.transfer_source(0, ((1, 0),), 0.0)[1]) for _ in range(200)}
    assert picks == {id(None), id(best)}
    # chi = 14/20 = 0.7 exactly is not above the threshold; 15/20 is.
    for wins, competent in ((14, False), (15, True)):
        for gm in [1] * wins + [0] * (20 - wins):
            agent.update_competence(0, ((1, 1),), gm)
        sources = {agent.transfer_source(0, ((1, 0),), 0.0)[0] for _ in range(50)}
        assert (((1, 1),) in sources) == competent


def test_no_goal_is_discovered_beyond_the_goal_selectors_units():
    agent = Agent(Config.preset("bandit", max_goals=2), np.random.default_rng(0), engine=compiled.ENGINE)
    events = []
    for k in range(3):
        e = np.zeros((60, 80))
        e[10 * k:10 * k + 3, 5:8] = 1 / 3
        events.append(e)
    assert [agent.discover_goal(e, k) for k, e in enumerate(events)] == [0, 1, -1]
    assert len(agent.known_goals) == 2


def test_an_event_that_matched_the_pursued_goal_is_that_goals_not_a_new_one():
    """discover_goal skips the maps' comparison when goal matching succeeded: the event then
    overlaps the pursued goal's map, which the comparison would have found."""
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0), engine=compiled.ENGINE)
    first = np.zeros((60, 80))
    first[10:13, 5:8] = 1 / 3
    assert agent.discover_goal(first, 0) == 0
    overlapping = np.zeros((60, 80))
    overlapping[12:15, 6:9] = 1 / 3
    matched = GM(overlapping, agent.known_goals[0].goal_map)
    assert matched == 1
    assert agent.discover_goal(overlapping, 0, matched) == agent.discover_goal(overlapping, 0) == -1
    elsewhere = np.zeros((60, 80))
    elsewhere[40:43, 50:53] = 1 / 3
    assert agent.discover_goal(elsewhere, 2, GM(elsewhere, agent.known_goals[0].goal_map)) == 1


def assert_copied(copied, src):
    assert copied is not src and copied.arm == src.arm
    for name in ("actor_w", "actor_b", "critic_w", "critic_b"):
        np.testing.assert_array_equal(getattr(copied, name), getattr(src, name))


def test_the_literal_transfer_copies_the_policy_after_the_sources_first_success():
    """Algorithm 1 read literally (transfer_test=False, transfer_noise=False): a failed source
    trial copies nothing, a successful one copies actor and critic, not d."""
    agent, source, target = agent_with_competent_source()
    agent.config = Config.preset("c_grail", transfer_test=False, transfer_noise=False)
    src = source.experts[1]
    src.noise_decrease = 0.3                              # so that copying d would show
    assert agent.transfer(((1, 0),), src, target, gm=0) is False
    assert target.experts == [None, None]                 # nothing copied, nothing made
    assert agent.transfer(((1, 0),), src, target, gm=1) is True
    assert_copied(target.experts[1], src)
    assert target.experts[1].noise_decrease == 0.0        # d is the target's own


def test_the_transfer_test_copies_a_source_after_5_trials_with_4_successes():
    """The transfer test (the default): a source is copied only once its transfer_tests (5)
    trials in the target context achieved the goal at least transfer_threshold (0.7) of
    the time, 4 of 5; the copy takes the source's d as well."""
    agent, source, target = agent_with_competent_source()
    src = source.experts[1]
    src.noise_decrease = 0.3
    for gm in (1, 1, 0, 1):                               # 4 trials: no verdict yet
        assert agent.transfer(((1, 0),), src, target, gm=gm) is False
    assert target.experts == [None, None]
    assert agent.transfer(((1, 0),), src, target, gm=1) is True   # 4 of 5
    assert_copied(target.experts[1], src)
    assert target.experts[1].noise_decrease == 0.3
    failing, _, other = agent_with_competent_source()
    for gm in (1, 1, 0, 1, 0):                            # 3 of 5: not copied
        assert failing.transfer(((1, 0),), failing.known_goals[0].contexts[((1, 0),)].experts[1],
                                other, gm=gm) is False
    assert other.experts == [None, None]


def test_a_tested_source_is_not_drawn_again_in_that_context():
    agent, source, target = agent_with_competent_source()
    agent.config = Config.preset("c_grail", transfer_prob=1.0)
    for _ in range(5):
        context, expert = agent.transfer_source(0, ((1, 1),), prior_prob=0.0)
        assert context == ((1, 0),)
        agent.transfer(context, expert, target, gm=0)
    assert agent.transfer_source(0, ((1, 1),), prior_prob=0.0) == (None, None)
    assert target.source_tests == {((1, 0),): [0, 0, 0, 0, 0]}


def test_a_split_context_starts_from_its_parents_experts():
    """C-GRAIL: the context created by adding feature 4 to ucf = [1] starts from the
    experts of the context seen without feature 4 (actor, critic, d, selector values);
    its competence record starts empty. Smart C-Bandit starts fresh experts."""
    for system, inherits in (("c_grail", True), ("smart_c_bandit", False)):
        agent, source, _ = agent_with_competent_source(system)
        goal = agent.known_goals[0]
        source.experts[1].noise_decrease = 0.37
        goal.ucf.append(4)                                  # the split
        phi = np.zeros(9, np.uint8)
        phi[4] = 1                                          # feature 1 absent, 4 present
        (context,), created = agent.determine_contexts(phi)
        assert created == 1 and context == ((1, 0), (4, 1))
        child = goal.contexts[context]
        assert parent_context(goal, context) is source
        assert list(child.outcomes) == [] and child.goal_value == 0.0 and not child.cp_history
        if not inherits:
            assert child.experts == [None, None] and not child.expert_values.any()
            continue
        np.testing.assert_array_equal(child.expert_values, source.expert_values)
        for mine, theirs in zip(child.experts, source.experts):
            assert mine is not theirs and mine.arm == theirs.arm
            for name in ("actor_w", "actor_b", "critic_w", "critic_b"):
                np.testing.assert_array_equal(getattr(mine, name), getattr(theirs, name))
            assert mine.noise_decrease == theirs.noise_decrease
        mine.actor_w[0, 0] += 1.0                           # a copy, not a shared array
        assert theirs.actor_w[0, 0] != mine.actor_w[0, 0]


def test_the_parent_is_the_context_without_the_newest_feature():
    goal = Goal(0, np.zeros((60, 80)), target=0, ucf=[5, 1, 7])
    a, b = ContextRecord(), ContextRecord()
    goal.contexts = {((1, 1), (5, 0)): a, ((5, 0),): b}
    assert parent_context(goal, ((1, 1), (5, 0), (7, 1))) is a      # 7 dropped
    assert parent_context(goal, ((1, 0), (5, 0), (7, 1))) is b      # 7, then 1 dropped
    assert parent_context(goal, ((1, 0), (5, 1), (7, 1))) is None   # no ancestor was met


def test_c_grail_transfers_in_a_run_and_only_copies_on_success():
    # Thresholds that make transfers frequent in a short run; the rule is Algorithm 1's.
    agent, records = run("c_grail", 1500, competence_threshold=0.05, transfer_threshold=0.1,
                         transfer_test=False)
    attempted = [r for r in records if r.transfer_attempted]
    done = [r for r in records if r.transfer_done]
    assert attempted and done
    assert all(r.transfer_attempted and r.gm == 1 for r in done)
    assert all(r.prior < 0.4 for r in attempted)
    assert all(not r.transfer_done for r in attempted if r.gm == 0)


def test_c_grail_copies_a_source_in_a_run_only_at_the_end_of_its_test():
    """With the transfer test, a copy comes at the 5th transfer trial of its source in that
    (goal, context), never before, and each source is tested at most 5 times there."""
    agent, records = run("c_grail", 1500, competence_threshold=0.05, transfer_threshold=0.1)
    trials = {}
    for r in records:
        if r.transfer_attempted:
            key = (r.goal, r.phi_g, r.transfer_from)
            trials[key] = trials.get(key, 0) + 1
            assert trials[key] <= 5
            assert not r.transfer_done or trials[key] == 5
    assert any(r.transfer_done for r in records)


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


def test_the_record_calls_q_goal_value_and_the_log_keeps_its_column_motivation():
    """One name for Q in the code (ContextRecord.goal_value, TrialRecord.goal_value); the
    log's column stays "motivation", so committed logs keep their sha256."""
    from harness import experiment as ex
    fields = [f.name for f in dataclasses.fields(TrialRecord)]
    assert "goal_value" in fields and "motivation" not in fields
    header = ex.log_text([]).decode().splitlines()[0].split(",")
    assert header[fields.index("goal_value")] == "motivation" and "goal_value" not in header
    agent, records = run("c_grail", 40)
    record = records[-1]
    assert record.goal_value == agent.known_goals[record.goal].contexts[
        tuple(tuple(int(v) for v in p.split(":")) for p in record.phi_g.split(",") if p)].goal_value
