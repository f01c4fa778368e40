"""Each C-GRAIL component against hand-computed values."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import compiled
import kinematics as kin
from actor_critic import N_FEATURES, Expert, Transition, features, rbf_grid, td_update
from cgrail import (CM, GM, Agent, Config, chi, competence_improvement, is_new_goal,
                    normalised_event, softmax, softmax_draw)
from compiled.step_loop import rbf_features
from scene import SceneConfig


def test_rbf_midpoint_between_two_centres_activates_both_at_half():
    lower, upper = kin.joint_limits("right")
    centres, inv = rbf_grid(lower, upper)
    assert centres.shape == (4, 5)
    np.testing.assert_allclose(centres[:, 0], lower)
    np.testing.assert_allclose(centres[:, -1], upper)
    # Joint 0 midway between centres 1 and 2, the other joints on centres 0, 3, 4.
    q = np.array([0.5 * (centres[0, 1] + centres[0, 2]), centres[1, 0], centres[2, 3],
                  centres[3, 4]])
    y = features(q, centres, inv).reshape(5, 5, 5, 5)
    assert y[1, 0, 3, 4] == pytest.approx(0.5)
    assert y[2, 0, 3, 4] == pytest.approx(0.5)
    assert y.max() == pytest.approx(0.5)
    # On a grid vertex: that unit is 1, a neighbour along one joint exp(-4 ln 2) = 1/16.
    y = features(centres[:, 2], centres, inv).reshape(5, 5, 5, 5)
    assert y[2, 2, 2, 2] == pytest.approx(1.0)
    assert y[3, 2, 2, 2] == pytest.approx(1 / 16)


def weights(actor_w, actor_b, critic_w, critic_b) -> Expert:
    """An expert of any size with these weights."""
    expert = Expert(0, 0)
    expert.actor_w, expert.actor_b = np.array(actor_w, float), np.array(actor_b, float)
    expert.critic_w, expert.critic_b = np.array(critic_w, float), np.array(critic_b, float)
    return expert


def test_one_td_step_of_critic_and_actor():
    y = np.array([0.5, 0.25, 0.0])
    o = np.array([0.6, 0.3])
    command = np.array([0.8, 0.1])
    expert = weights([[0.1, -0.2, 0.3], [0.0, 0.4, -0.1]], [0.05, -0.05], [0.2, 0.1, -0.3], [0.1])
    v_prev, v_next, r, gamma, lr_c, lr_a = 0.4, 0.7, -0.5, 0.99, 0.02, 0.4
    delta = td_update(expert, Transition(y, v_prev, o, command), r, v_next, gamma, lr_c, lr_a)
    actor_w, actor_b, critic_w, critic_b = (expert.actor_w, expert.actor_b, expert.critic_w,
                                            expert.critic_b)
    expected_delta = -0.5 + 0.99 * 0.7 - 0.4                  # = -0.207
    assert delta == pytest.approx(expected_delta)
    np.testing.assert_allclose(critic_w, [0.2 + 0.02 * expected_delta * 0.5,
                                          0.1 + 0.02 * expected_delta * 0.25, -0.3])
    assert critic_b[0] == pytest.approx(0.1 + 0.02 * expected_delta)
    # eta_a delta (o^n - o) o (1 - o) y
    g0 = 0.4 * expected_delta * (0.8 - 0.6) * 0.6 * 0.4
    g1 = 0.4 * expected_delta * (0.1 - 0.3) * 0.3 * 0.7
    np.testing.assert_allclose(actor_w, [[0.1 + g0 * 0.5, -0.2 + g0 * 0.25, 0.3],
                                         [0.0 + g1 * 0.5, 0.4 + g1 * 0.25, -0.1]])
    np.testing.assert_allclose(actor_b, [0.05 + g0, -0.05 + g1])


def test_terminal_step_uses_zero_next_value():
    y, o, cmd = np.ones(2), np.array([0.5]), np.array([0.5])
    expert = weights(np.zeros((1, 2)), np.zeros(1), np.zeros(2), np.zeros(1))
    delta = td_update(expert, Transition(y, 0.3, o, cmd), 1.0, 0.0, 0.99, 0.02, 0.4)
    assert delta == pytest.approx(0.7)


def test_competence_predictor_counts_missing_attempts_as_failures():
    assert chi([], 20) == 0.0
    assert chi([1], 20) == pytest.approx(0.05)
    assert chi([1] * 15 + [0] * 5, 20) == pytest.approx(0.75)


def test_delta_c_with_fewer_than_two_windows_splits_history_in_halves():
    assert competence_improvement([], 20) == (0.0, 0.0, 0.0)
    assert competence_improvement([0.05], 20) == (0.0, 0.0, 0.0)
    prior, posterior, delta = competence_improvement([0.0, 0.05, 0.10], 20)
    assert (prior, posterior) == (pytest.approx(0.05), pytest.approx(0.10))   # oldest dropped
    prior, posterior, delta = competence_improvement([0.1, 0.2, 0.3, 0.4], 20)
    assert prior == pytest.approx(0.15) and posterior == pytest.approx(0.35)
    assert delta == pytest.approx(0.2)


def test_delta_c_with_full_history_uses_two_windows_of_pt():
    history = [0.0] * 10 + [0.2] * 20 + [0.6] * 20          # 50 entries, only 40 used
    prior, posterior, delta = competence_improvement(history, 20)
    assert prior == pytest.approx(0.2) and posterior == pytest.approx(0.6)
    assert delta == pytest.approx(0.4)                       # positive while competence grows
    falling = [0.9] * 20 + [0.5] * 20
    assert competence_improvement(falling, 20)[2] == pytest.approx(-0.4)


def test_softmax_is_stable_at_tau_001_with_large_gaps():
    p = np.array(softmax([0.0, 50.0, 100.0, -1e6], 0.01))
    assert np.all(np.isfinite(p)) and p.sum() == pytest.approx(1.0)
    assert p[2] == pytest.approx(1.0)
    np.testing.assert_allclose(softmax([0.3, 0.3], 0.01), [0.5, 0.5])
    p = np.array(softmax([0.0, 0.01], 0.01))                 # a gap of tau: odds e
    assert p[1] / p[0] == pytest.approx(np.e)


def test_softmax_is_finite_where_values_over_tau_overflow():
    """[1e308, -1e308] and a tau of 1e-320 gave NaN: the limit now, the largest values
    sharing the probability."""
    np.testing.assert_array_equal(softmax([1e308, -1e308], 1.0), [1.0, 0.0])
    np.testing.assert_array_equal(softmax([1e308, -1e308], 0.01), [1.0, 0.0])
    np.testing.assert_array_equal(softmax([-1e308, -1e308], 0.01), [0.5, 0.5])
    np.testing.assert_array_equal(softmax([0.5, 0.2, 0.5], 1e-320), [0.5, 0.0, 0.5])
    np.testing.assert_array_equal(softmax([0.3, 0.2], 1e-310), [1.0, 0.0])


@pytest.mark.parametrize("values, tau, message", [
    ([np.nan, 1.0], 1.0, r"softmax's values must be finite, got \[nan, 1.0\]"),
    ([np.inf, 1.0], 1.0, r"softmax's values must be finite, got \[inf, 1.0\]"),
    ([], 1.0, r"softmax's values must hold at least one number, got none"),
    (["a", "b"], 1.0, r"softmax's values must be real numbers"),
    ([1.0, 2.0], 0, r"softmax's tau must be a finite number > 0, got 0"),
    ([1.0, 2.0], -1, r"softmax's tau must be a finite number > 0, got -1"),
    ([1.0, 2.0], np.nan, r"softmax's tau must be a finite number > 0, got nan"),
], ids=["nan", "inf", "empty", "strings", "tau=0", "tau=-1", "tau=nan"])
def test_softmax_refuses_what_has_no_softmax_by_name(values, tau, message):
    """NaN came back for NaN, inf and tau = 0, tau = -1 favoured the smaller value, [] gave
    numpy's error."""
    with pytest.raises(ValueError, match=message):
        softmax(values, tau)


@given(st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=12),
       st.sampled_from([0.01, 0.05, 1.0]))
def test_softmax_is_a_distribution(values, tau):
    p = np.array(softmax(values, tau))
    assert np.all(p >= 0) and p.sum() == pytest.approx(1.0)
    assert p[int(np.argmax(values))] == p.max()


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
def test_a_normalised_event_is_the_change_map_over_the_root_of_its_pixels(seed, density):
    """Bit for bit: goal maps are these arrays, and goal matching reads their overlaps."""
    change = np.random.default_rng(seed).random((60, 80)) < density
    n = int(np.count_nonzero(change))
    event = normalised_event(change)
    if n == 0:
        assert event is None
    else:
        assert event.dtype == np.float64 and np.array_equal(event, change / math.sqrt(n))


def test_context_matching_filters_phi_through_ucf():
    phi = np.array([1, 0, 1, 1, 0, 0, 1, 0, 1], dtype=np.uint8)
    assert CM(phi, []) == ()
    assert CM(phi, [2, 0]) == ((0, 1), (2, 1))
    assert CM(phi, [4, 8]) == ((4, 0), (8, 1))
    assert CM(phi, [4, 8]) != CM(phi, [4])                   # different ucf, different context
    assert len(CM(phi, range(9))) == 9


def test_goal_discovery_novelty_and_goal_matching_overlap():
    a = np.zeros((60, 80), bool)
    a[10:14, 10:14] = True
    b = np.zeros((60, 80), bool)
    b[30:33, 50:55] = True
    partial = np.zeros((60, 80), bool)
    partial[12:16, 12:16] = True                             # overlaps a, not b
    ea, eb, ep = normalised_event(a), normalised_event(b), normalised_event(partial)
    assert np.linalg.norm(ea) == pytest.approx(1.0)
    assert normalised_event(np.zeros((60, 80), bool)) is None   # no pixel: no event
    assert is_new_goal(ea, []) and is_new_goal(eb, [ea])
    assert not is_new_goal(ep, [ea, eb])
    assert GM(ep, ea) == 1 and GM(ep, eb) == 0 and GM(None, ea) == 0


@pytest.mark.parametrize("field,value", [("chi_window", 0), ("max_steps", -3), ("max_goals", 2.5),
                                         ("transfer_prob", 1.5), ("competence_threshold", -0.1),
                                         ("goal_tau", 0.0), ("lr_actor", -1.0),
                                         ("context_detection", "sometimes")])
def test_bad_config_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        Config(**{field: value})


# The Appendix's numbers (and section V-A's trial length), field by field.
PAPER_NUMBERS = dict(max_goals=10, goal_tau=0.01, goal_value_smoothing=0.3, chi_window=20,
                     delta_c_window=20,
                     competence_threshold=0.4, expert_tau=0.05, expert_value_smoothing=0.3,
                     noise_sd=2.0, noise_smoothing=0.08, noise_decrease_smoothing=0.0005,
                     gamma=0.99, lr_critic=0.02, lr_actor=0.4, reward_goal=1.0,
                     reward_obstacle=-1.0, reward_timeout=-0.5, learning_threshold=0.4,
                     transfer_threshold=0.7, transfer_prob=0.5, max_steps=700)


def test_the_defaults_are_the_papers_numbers_and_the_presets_its_systems():
    config = Config()
    assert {k: getattr(config, k) for k in PAPER_NUMBERS} == PAPER_NUMBERS
    # Ours, documented in docs/deviations.md:
    assert (config.detector_proximity_px, config.motivation_signal) == (11.5, "absolute")
    switches = {s: (c.context_detection, c.transfer, c.inherit_at_split)
                for s, c in ((s, Config.preset(s)) for s in ("bandit", "c_transfer",
                                                            "smart_c_bandit", "c_grail"))}
    assert switches == {"bandit": ("none", False, False), "c_transfer": ("all", True, False),
                        "smart_c_bandit": ("smart", False, False),
                        "c_grail": ("smart", True, True)}
    assert Config.preset("bandit").system == "bandit"
    assert Config() == Config.preset("c_grail")           # the defaults are C-GRAIL's
    with pytest.raises(dataclasses.FrozenInstanceError):  # one config per run, never edited
        Config().chi_window = 5


def test_config_accepts_the_edges_of_each_range_and_nothing_beyond():
    Config(chi_window=1, delta_c_window=1, max_steps=1, max_goals=1, transfer_prob=0.0, gamma=1.0, competence_threshold=1.0,
           noise_smoothing=0.0, noise_sd=0.0, lr_actor=0.0, lr_critic=0.0,
           detector_proximity_px=1e-9, goal_tau=1e-9, expert_tau=1e-9, motivation_signal="signed",
           system="c_transfer", context_detection="all")
    for field, value in [("transfer_prob", 1.0 + 1e-9), ("gamma", -1e-9), ("noise_sd", -1e-9),
                         ("goal_tau", -0.5), ("detector_proximity_px", -3.0),
                         ("lr_critic", -1e-9), ("detector_proximity_px", 0.0), ("expert_tau", 0.0),
                         ("delta_c_window", True), ("max_goals", 0), ("goal_value_smoothing", 1.5),
                         ("expert_value_smoothing", -0.5), ("noise_decrease_smoothing", 2.0),
                         ("learning_threshold", 1.1), ("transfer_threshold", -0.2),
                         ("noise_smoothing", 1.01), ("motivation_signal", "both")]:
        with pytest.raises(ValueError, match=field):
            Config(**{field: value})


def test_presets_and_unknown_system():
    assert Config.preset("bandit").context_detection == "none"
    assert Config.preset("c_transfer").transfer and Config.preset("c_transfer").context_detection == "all"
    assert not Config.preset("smart_c_bandit").transfer
    assert Config.preset("c_grail", chi_window=10).chi_window == 10
    with pytest.raises(ValueError, match="system"):
        Config.preset("grail")
    with pytest.raises(ValueError, match="unknown field"):
        Config.preset("c_grail", temperature=3)


def test_the_goal_selector_averages_the_absolute_competence_change_by_default():
    """Q(g|phi_g) is an EMA of |Delta C| (docs/deviations.md: a goal whose competence fell
    would otherwise never be chosen again); motivation_signal="signed" is equation (8) of equation (9) read literally."""
    from cgrail import Agent, ContextRecord, Goal
    for signal, sign in (("absolute", 1.0), ("signed", -1.0)):
        agent = Agent(Config.preset("c_grail", motivation_signal=signal), np.random.default_rng(0), engine=compiled.ENGINE)
        goal = Goal(0, np.zeros((60, 80)), target=0)
        goal.contexts[()] = record = ContextRecord()
        agent.known_goals.append(goal)
        for gm in [1] * 20 + [0] * 30:                      # competence rises, then falls
            _, delta_c = agent.update_competence(0, (), gm)
        assert delta_c < 0
        assert np.sign(record.goal_value) == sign


def test_rbf_features_refuses_a_grid_or_output_of_another_size():
    centres, inv = rbf_grid(*kin.joint_limits("left"))
    q = np.asarray(kin.HOME_ANGLES, float)
    for bad_centres, size in ((centres[:, :4], N_FEATURES), (np.hstack([centres, centres[:, :1]]),
                                                             N_FEATURES),
                              (centres, N_FEATURES - 1), (centres, N_FEATURES + 1)):
        with pytest.raises(ValueError, match="RBF_PER_DIM"):
            rbf_features(q, np.ascontiguousarray(bad_centres), inv, np.empty(size))


@pytest.mark.parametrize("fields,message", [
    (dict(transfer="yes"), "transfer must be True or False, got 'yes'"),
    (dict(inherit_at_split=1), "inherit_at_split must be True or False, got 1"),
    (dict(noise_sd=float("nan")), "noise_sd must be a finite number >= 0, got nan"),
    (dict(lr_actor=float("inf")), "lr_actor must be a finite number >= 0, got inf"),
    (dict(gamma="0.99"), r"gamma must be a number in \[0, 1\], got '0.99'"),
    (dict(goal_tau=float("inf")), "goal_tau must be a finite number > 0, got inf"),
    (dict(detector_proximity_px=float("nan")), r"detector_proximity_px must be a number > 0, or inf \(no proximity rule\)"),
    (dict(reward_obstacle=float("-inf")), "reward_obstacle must be a finite number, got -inf"),
    (dict(chi_window=20.0), "chi_window must be a positive integer, got 20.0"),
    (dict(system="nonsense"), "system must be one of"),
    (dict(system="bandit"), "system 'bandit' is context_detection='none' with transfer=False, got "
                            "context_detection='smart' with transfer=True: those are the switches "
                            "of 'c_grail'"),
    (dict(context_detection="none", transfer=False), "those are the switches of 'bandit'"),
    (dict(system="c_transfer", context_detection="all", transfer=False),
     "no compared system has these switches"),
])
def test_config_refuses_a_field_by_name_and_a_label_its_switches_do_not_make(fields, message):
    with pytest.raises(ValueError, match=message):
        Config(**fields)


def test_a_system_is_its_two_switches_and_inherit_at_split_a_variant_of_any():
    from cgrail import SYSTEMS, system_of
    for system in SYSTEMS:
        config = Config.preset(system)
        assert system_of(config.context_detection, config.transfer) == system
        assert Config.preset(system, inherit_at_split=not config.inherit_at_split).system == system
    assert Config.preset("c_grail", detector_proximity_px=float("inf")).detector_proximity_px == float("inf")


@pytest.mark.parametrize("rng", [0, None, np.random.RandomState(0)], ids=["0", "None", "RandomState"])
def test_an_agent_refuses_an_rng_that_is_not_a_generator_when_made(rng):
    """Refused by Agent(...), not later by the first trial's draw."""
    with pytest.raises(TypeError, match=r"rng must be the run's numpy.random.Generator .*got "
                                         r".*default_rng\(seed\)"):
        Agent(Config.preset("c_grail"), rng, engine=compiled.ENGINE)


@pytest.mark.parametrize("args, message", [
    ((0,), r"config must be a cgrail.Config .*got 0$"),
    (("",), r"config must be a cgrail.Config .*got ''$"),
    (({"noise_sd": 1.0},), r"config must be a cgrail.Config .*got \{'noise_sd': 1.0\}"),
    ((Config(), "sealed"), r"scene must be a scene.Scene .*Scene\(SceneConfig.preset\('open'\)\).*got 'sealed'"),
    ((Config(), SceneConfig()), r"scene must be a scene.Scene .*got SceneConfig\(.*\.\.\. \(\d+ characters\)"),
    ((Config(), None, "plain"), r"engine must be cgrail.PLAIN or compiled.ENGINE, got 'plain'"),
], ids=["config=0", "config=''", "config=dict", "scene='sealed'", "scene=SceneConfig", "engine='plain'"])
def test_an_agent_refuses_a_wrong_argument_by_name_when_made(args, message):
    """Agent(0, rng) and Agent('', rng) ran the default Config; a dict, a scene's name or a
    SceneConfig were accepted and raised AttributeError at the first trial."""
    config, *rest = args
    with pytest.raises(TypeError, match=message):
        Agent(config, np.random.default_rng(0), *rest)


def test_a_selector_draws_as_generator_choice_from_the_softmax():
    """softmax_draw is Generator.choice's draw from softmax(values / tau), draw for draw:
    an index of a zero probability (exp underflows at tau = 0.01) is never drawn."""
    for seed in range(100):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        values = np.random.default_rng(seed + 999).normal(0, 0.05, 2 + seed % 4).tolist()
        p = softmax(values, 0.01)
        assert [softmax_draw(a, values, 0.01) for _ in range(10)] == [
            int(b.choice(len(p), p=p)) for _ in range(10)]
    a = np.random.default_rng(0)
    assert {softmax_draw(a, [0.0, 10.0, -1e6], 0.01) for _ in range(50)} == {1}
