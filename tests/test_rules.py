"""Sixteen rules of the agent and the harness that no other test held (issues 20 and 27).

Each of these rules could be changed, one at a time, with the whole suite still passing, or
failing only in the golden log's hash, which says that something changed but not what.
Each test here is named for its rule and fails when the rule is changed (docs/robustness.md
lists the change made by hand for each and what the test then said). The transfer rules'
tests are kept small, one rule each, so that a change of the transfer rule itself changes
one test.
"""
import importlib.util
from pathlib import Path

import numpy as np
import pytest
from test_agent import goal_seen_at, hit_attempt

import actor_critic as ac
import compiled
import kinematics as kin
from actor_critic import Transition
from cgrail import Agent, Attempt, Config, ContextRecord, Goal, trial_reward
from actor_critic import N_FEATURES
from harness import experiment, planning
from scene import FIRST_OBSTACLE_ID, N_OBSTACLES, N_TARGETS, Scene, SceneConfig, change_map, is_blue

ROOT = Path(__file__).resolve().parent.parent
NONE = np.zeros(N_OBSTACLES, np.uint8)
NO_STEP = Transition(np.zeros(N_FEATURES), 0.0, np.zeros(4), np.zeros(4))   # not learnt from


# --------------------------------------------------------------------------- transfer
def goal_with_contexts(agent, wins: dict) -> Goal:
    """Goal 0 with ucf = [1, 2] and one record per context, chi = wins / PT; each record's
    right-arm expert is its best, with random weights."""
    goal = Goal(0, np.zeros((60, 80)), target=0, ucf=[1, 2])
    agent.known_goals.append(goal)
    for phi_g, n in wins.items():
        goal.contexts[phi_g] = record = ContextRecord()
        for gm in [1] * n + [0] * (agent.config.chi_window - n):
            agent.update_competence(0, phi_g, gm)
        record.expert_values[:] = [0.1, 0.9]
        expert = agent._expert_of(record, 1)
        expert.actor_w[:] = agent.rng.normal(size=expert.actor_w.shape)
        expert.critic_w[:] = agent.rng.normal(size=expert.critic_w.shape)
    return goal


LOW, HIGH, NEW = ((1, 0), (2, 1)), ((1, 1), (2, 0)), ((1, 1), (2, 1))


def test_rule_the_transfer_source_is_drawn_uniformly_not_the_most_competent():
    """Section IV-B.7: one of the competent contexts, drawn uniformly (here chi 0.8 and 1.0,
    each one feature away from the new context)."""
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0), engine=compiled.ENGINE)
    goal = goal_with_contexts(agent, {LOW: 16, HIGH: 20, NEW: 0})
    threshold = agent.config.transfer_threshold
    assert {phi_g for phi_g, r in goal.contexts.items() if r.chi > threshold} == {LOW, HIGH}
    picks = [agent.transfer_source(0, NEW, prior_prob=0.0)[0] for _ in range(2000)]
    drawn = [p for p in picks if p is not None]
    assert 400 < drawn.count(LOW) < 600 and 400 < drawn.count(HIGH) < 600


def transfer_trial():
    """One whole trial of C-GRAIL in which a source expert acts (every obstacle present, the
    selected goal's context new, transfer certain): (agent, the source expert before the
    trial, the source expert, the trial's record)."""
    scene = Scene(SceneConfig(obstacle_prob=1.0))                    # phi = 9 ones: NEW
    agent = Agent(Config.preset("c_grail", transfer_prob=1.0), np.random.default_rng(3), scene, engine=compiled.ENGINE)
    goal = goal_with_contexts(agent, {LOW: 20, NEW: 0})
    source = goal.contexts[LOW].experts[1]
    source.noise_decrease = 0.3                      # so that an update of d would show
    before = {name: getattr(source, name).copy() for name in
              ("actor_w", "actor_b", "critic_w", "critic_b")}
    before["noise_decrease"] = source.noise_decrease
    record = agent.run_trial()
    assert record.transfer_attempted and record.expert_id == source.expert_id
    return agent, before, source, record


def test_rule_the_borrowed_source_expert_does_not_learn_in_a_transfer_trial():
    _, before, source, record = transfer_trial()
    assert record.steps > 1                          # steps it could have learnt from
    for name in ("actor_w", "actor_b", "critic_w", "critic_b"):
        np.testing.assert_array_equal(getattr(source, name), before[name], err_msg=name)


def test_rule_a_transfer_trial_leaves_the_source_experts_noise_state_d():
    _, before, source, _ = transfer_trial()
    assert source.noise_decrease == before["noise_decrease"] == 0.3


# --------------------------------------------------------------------------- held-out trials
def test_rule_the_final_evaluation_tables_a_goal_by_its_own_targets_boxes():
    """Goal 0 is the right target's (2): its table is keyed by bits 6-8, not 0-2."""
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0),
                  Scene(SceneConfig(obstacle_prob=0.5)), engine=compiled.ENGINE)
    agent.known_goals.append(Goal(0, np.zeros((60, 80)), target=2))
    (table,) = experiment.held_out_evaluation(agent, np.random.default_rng(7), 40,
                                              by_context=True)
    expected = {}
    for trial in experiment.held_out_trials(agent, np.random.default_rng(7), 40):
        own = "".join(map(str, trial.phi[6:9].tolist()))
        expected[own] = expected.get(own, 0) + 1
    assert {key: n for key, (n, _) in table["by_own_boxes"].items()} == expected


def test_rule_held_out_trials_discover_no_goal():
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0), engine=compiled.ENGINE)
    while not agent.known_goals:
        agent.run_trial()
    known = [goal.target for goal in agent.known_goals]
    trials = list(experiment.held_out_trials(agent, np.random.default_rng(1), 300))
    touched_others = [t for t in trials if 0 <= t.attempt.touched < N_TARGETS
                      and t.attempt.touched not in known]
    assert touched_others                  # events a learning trial would make goals of
    assert [goal.target for goal in agent.known_goals] == known


def test_rule_held_out_trials_leave_the_experts_weights_untouched():
    """Learning off in every held-out trial: the experts that act (the selector's best, in a
    context the agent has met: no boxes in this scene) keep their weights and their d."""
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0),
                  Scene(SceneConfig(obstacle_prob=0.0)), engine=compiled.ENGINE)
    while not (agent.known_goals and agent.known_goals[0].contexts):
        agent.run_trial()
    experts = [e for goal in agent.known_goals for record in goal.contexts.values()
               for e in record.experts if e is not None]
    weights = ("actor_w", "actor_b", "critic_w", "critic_b", "noise_decrease")
    before = [{name: np.copy(getattr(e, name)) for name in weights} for e in experts]
    trials = list(experiment.held_out_trials(agent, np.random.default_rng(1), 3))
    assert len(trials) == 3 * len(agent.known_goals) and all(t.attempt.steps > 1 for t in trials)
    for expert, saved in zip(experts, before):
        for name in weights:
            np.testing.assert_array_equal(getattr(expert, name), saved[name], err_msg=name)


# --------------------------------------------------------------------------- the detector
def test_rule_the_detector_compares_prior_prob_with_the_competence_threshold():
    """Not the learning threshold: both are 0.4 by default, so they are set apart here."""
    config = Config.preset("smart_c_bandit", competence_threshold=0.6, learning_threshold=0.2)
    agent = Agent(config, np.random.default_rng(0), engine=compiled.ENGINE)
    hit = hit_attempt(agent, 4)
    g = goal_seen_at(agent, hit, 3.0)
    assert agent.smart_context_detector(g, hit, prior_prob=0.5)[0] == -1     # 0.2 < 0.5 < 0.6
    assert agent.smart_context_detector(g, hit, prior_prob=0.65)[0] == 4


# --------------------------------------------------------------------------- goal selector
def test_rule_the_goal_selector_draws_with_the_goal_temperature():
    """P(goal 1) = softmax([0, 0.01] / goal_tau): e / (1 + e) at tau 0.01, e^0.5 / (1 +
    e^0.5) at 0.02 (the expert selector's 0.05 would give 0.55)."""
    for tau, p in ((0.01, np.e / (1 + np.e)), (0.02, np.exp(0.5) / (1 + np.exp(0.5)))):
        agent = Agent(Config.preset("c_grail", goal_tau=tau), np.random.default_rng(0), engine=compiled.ENGINE)
        for index, q in enumerate((0.0, 0.01)):
            goal = Goal(index, np.zeros((60, 80)), target=index)
            goal.contexts[()] = ContextRecord(goal_value=q)
            agent.known_goals.append(goal)
        draws = [agent.select_goal([(), ()]) for _ in range(4000)]
        assert np.mean(draws) == pytest.approx(p, abs=0.03)


# --------------------------------------------------------------------------- expert selector
def test_rule_the_expert_selector_draws_at_its_temperature_not_the_greedy_arm():
    """IV-B.5: P(arm) = softmax(expert_values / expert_tau); here [0.5, 0.55] at tau 0.05
    gives the right arm 1 / (1 + e^-1) = 0.73 of the draws, where argmax gives it all."""
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0), engine=compiled.ENGINE)
    record = ContextRecord()
    record.expert_values[:] = [0.5, 0.55]
    arms = [agent.select_expert(record).arm for _ in range(4000)]
    assert np.mean(arms) == pytest.approx(1 / (1 + np.exp(-1)), abs=0.03)


# --------------------------------------------------------------------------- the step loop
def test_rule_the_compiled_loop_learns_each_step_by_the_plain_td_update():
    """Every step but the last of a compiled trial (compiled.step_loop._run_steps) changes the weights as
    actor_critic.td_update does, delta = 0 + gamma V_t - V_{t-1} with its sign: the trial
    replayed through the plain equations, from the same random weights."""
    agent = Agent(Config.preset("c_grail", max_steps=6), np.random.default_rng(0), engine=compiled.ENGINE)
    rng = np.random.default_rng(5)
    fast = agent._new_expert(0)
    for name in ("actor_w", "actor_b", "critic_w", "critic_b"):
        getattr(fast, name)[:] = rng.normal(0, 0.3, getattr(fast, name).shape)
    plain = agent._new_expert(0)
    plain.copy_policy_from(fast)
    attempt = agent.act(fast, NONE, learn=True, rng=np.random.default_rng(6))
    assert attempt.steps == 6                             # five steps learnt from, the last not
    c, (centres, inv) = agent.config, agent.rbf[0]
    for t in range(attempt.steps - 1):
        y, y_next = (ac.features(q, centres, inv) for q in attempt.q_trajectory[t:t + 2])
        step = Transition(y, ac.critic_value(y, plain.critic_w, plain.critic_b),
                          ac.actor_output(y, plain.actor_w, plain.actor_b), attempt.commands[t])
        delta = ac.td_update(plain, step, 0.0, ac.critic_value(y_next, plain.critic_w,
                                                                plain.critic_b),
                             c.gamma, c.lr_critic, c.lr_actor)
        assert abs(delta) > 1e-3                          # a step that moves the weights
    for name in ("actor_w", "actor_b", "critic_w", "critic_b"):
        np.testing.assert_allclose(getattr(fast, name), getattr(plain, name),
                                   rtol=1e-9, atol=1e-12, err_msg=name)
    assert attempt.last_step.v == pytest.approx(ac.critic_value(
        ac.features(attempt.q_trajectory[-2], centres, inv), plain.critic_w, plain.critic_b),
        rel=1e-9)


# --------------------------------------------------------------------------- the last step
def last_step(v_last: float, gm: int):
    """One call of learn_last_step on a hand-made final transition: (config, the expert's
    critic bias and actor bias changes, the TD error expected with V_t = 0)."""
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0), engine=compiled.ENGINE)
    expert = agent._new_expert(0)
    y = np.zeros(N_FEATURES)
    y[7] = 1.0
    o, command = np.full(4, 0.5), np.full(4, 0.9)
    attempt = Attempt(arm=0, steps=5, touched=0, q_trajectory=np.zeros((6, 4)),
                      commands=np.zeros((5, 4)), last_step=Transition(y, v_last, o, command),
                      change=None, scoop=np.zeros(3))
    agent.learn_last_step(expert, attempt, gm, learn=True)
    c = agent.config
    delta = trial_reward(c, 0, bool(gm)) + c.gamma * 0.0 - v_last
    return c, expert.critic_b[0], expert.actor_b[0], delta


def test_rule_the_last_step_learns_at_the_critic_and_actor_rates():
    c, critic_change, actor_change, delta = last_step(v_last=0.0, gm=1)
    assert (c.lr_critic, c.lr_actor) == (0.02, 0.4)                   # set apart
    assert critic_change == pytest.approx(c.lr_critic * delta)
    assert actor_change == pytest.approx(c.lr_actor * delta * (0.9 - 0.5) * 0.5 * 0.5)


def test_rule_the_last_step_bootstraps_from_a_zero_value():
    c, critic_change, _, delta = last_step(v_last=0.3, gm=1)
    assert delta == pytest.approx(0.7)                                 # 1 + gamma 0 - 0.3
    assert critic_change == pytest.approx(c.lr_critic * 0.7)


# --------------------------------------------------------------------------- exploration noise
def test_rule_the_exploration_noise_is_scaled_by_1_minus_d():
    """S = sd (1 - d): an expert with d = 0.75 under sd = 2 moves exactly as one with d = 0
    under sd = 0.5, draw for draw."""
    moves = []
    for sd, d in ((2.0, 0.75), (0.5, 0.0)):
        agent = Agent(Config.preset("c_grail", noise_sd=sd), np.random.default_rng(0), engine=compiled.ENGINE)
        expert = agent._new_expert(1)
        expert.noise_decrease = d
        attempt = agent.act(expert, NONE, learn=False, rng=np.random.default_rng(11))
        moves.append(attempt.commands)
    assert moves[0].shape[0] > 10
    np.testing.assert_array_equal(moves[0], moves[1])


# --------------------------------------------------------------------------- the world
def test_rule_the_camera_masks_the_acting_arm_where_it_covers_the_target():
    """The left arm touches the left target from above: the event is the target's disc less
    the pixels the arm covers in the last two frames, not the whole disc."""
    scene = Scene()
    top = scene.target_centres[0] + [0, 0, scene.target_radius]
    q_after, _ = planning.solve_ik("left", top)
    q_before, _ = planning.solve_ik("left", top + [0, 0, 0.02], q_after)
    event = scene.arm_touch_event(NONE, 0, 0, q_before, q_after)
    off = np.zeros(N_TARGETS, bool)
    on = np.array([True, False, False])
    disc = change_map(scene.render(NONE, off, []), scene.render(NONE, on, []))
    arm = [is_blue(scene.render(NONE, on, kin.both_arms_points(0, q)))
           for q in (q_before, q_after)]
    covered = disc & (arm[0] | arm[1])
    assert covered.sum() > 5                               # the arm hides part of the disc
    np.testing.assert_array_equal(event, disc & ~covered)


def test_rule_the_step_loop_sees_a_touch_with_the_arm_in_its_last_two_postures():
    """The change map the compiled step loop hands back with a touch of a target is the
    scene's camera event of the attempt's last two postures (which differs, in every touch
    here, from the event with the arm at home), and there is none without a target touched."""
    touches = 0
    for name in ("sealed", "open"):
        scene = Scene(SceneConfig.preset(name))
        agent = Agent(Config(max_steps=200), np.random.default_rng(0), scene, engine=compiled.ENGINE)
        rng = np.random.default_rng(1)
        for i in range(150):
            expert = agent._new_expert(i % 2)
            expert.actor_w[:] = rng.normal(0, 0.3, expert.actor_w.shape)
            phi = (rng.random(N_OBSTACLES) < 0.3).astype(np.uint8)
            attempt = agent.act(expert, phi, learn=False)
            if not 0 <= attempt.touched < FIRST_OBSTACLE_ID:
                assert attempt.change is None and agent.camera_event(attempt) is None
                continue
            touches += 1
            before, after = attempt.q_trajectory[-2], attempt.q_trajectory[-1]
            expected = scene.arm_touch_event(phi, attempt.touched, attempt.arm, before, after)
            at_home = scene.arm_touch_event(phi, attempt.touched, attempt.arm,
                                            kin.HOME_ANGLES, kin.HOME_ANGLES)
            assert (expected != at_home).any()                 # the arm's postures matter
            np.testing.assert_array_equal(attempt.change, expected)
            np.testing.assert_array_equal(agent.camera_event(attempt) > 0, expected)
    assert touches > 30


def test_rule_contact_is_swept_from_the_previous_scoop_point():
    """A plate 1 mm thick across the scoop's first step, both ends of the step outside it:
    only the swept test sees the hit, on step 1."""
    agent = Agent(Config.preset("c_grail", noise_sd=0.0), np.random.default_rng(0), engine=compiled.ENGINE)
    expert = agent._new_expert(1)
    expert.actor_b[:] = 10.0                                # o = 1: full speed on each joint
    start = kin.scoop_point("right", kin.HOME_ANGLES)
    first = agent.act(expert, NONE, learn=False).q_trajectory[1]
    end = kin.scoop_point("right", first)
    middle, axis = 0.5 * (start + end), int(np.argmax(np.abs(end - start)))
    half = np.full(3, 0.02)
    half[axis] = 0.0005
    assert abs(end - start)[axis] > 0.002                   # both ends well outside the plate
    boxes = list(SceneConfig().boxes)
    boxes[0] = (tuple(middle - half), tuple(middle + half))
    agent.scene = Scene(SceneConfig(boxes=tuple(boxes)))
    context = NONE.copy()
    context[0] = 1
    attempt = agent.act(expert, context, learn=False)
    assert (attempt.steps, attempt.touched) == (1, FIRST_OBSTACLE_ID + 0)


def test_rule_goal_matching_is_against_the_selected_goal_only():
    """A trial for goal 0 that touches target 1 does not achieve it, though touching target
    1 achieves goal 1, a known goal too (the goal selector and the arm are set by hand)."""
    home = kin.both_arms_points(0, kin.HOME_ANGLES)
    touch_1 = Attempt(arm=0, steps=3, touched=1, q_trajectory=np.array([kin.HOME_ANGLES] * 4),
                      commands=np.zeros((3, 4)), last_step=NO_STEP,
                      change=Scene().arm_touch_event(NONE, 1, 0, kin.HOME_ANGLES, kin.HOME_ANGLES),
                      scoop=kin.scoop_point("left", kin.HOME_ANGLES))
    outcomes = []
    for selected in (0, 1):
        agent = Agent(Config.preset("c_grail", noise_sd=0.0), np.random.default_rng(0),
                      Scene(SceneConfig(obstacle_prob=0.0)), engine=compiled.ENGINE)
        for target in (0, 1):
            event = agent.scene.touch_event(NONE, target, home, home)
            agent.known_goals.append(Goal(target, event / np.sqrt(event.sum()), target=target))
        agent.select_goal = lambda phi_g_of, g=selected: g
        agent.act = lambda expert, phi, learn: touch_1
        record = agent.run_trial()
        outcomes.append((record.goal, record.gm, record.outcome))
    assert outcomes == [(0, 0, "target:1"), (1, 1, "goal")]


# --------------------------------------------------------------------------- the rules' script
def test_every_change_of_the_mutation_script_finds_its_line_once_and_names_a_test_here():
    """mutation/rules.py changes one line per rule: a rewrite of that line (or a renamed
    test) must come with the rule's change written anew, or the script stops at it."""
    spec = importlib.util.spec_from_file_location("rules", ROOT / "mutation" / "rules.py")
    rules = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rules)
    here = Path(__file__).read_text()
    for name, file, old, new, test in rules.CHANGES:
        assert (ROOT / file).read_text().count(old) == 1, name
        assert old != new and f"def {test}(" in here, name
