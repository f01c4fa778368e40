"""The compiled kernels of expert.py compute the plain equations of actor_critic.py.

On random inputs: the updated weights to one rounding (the kernels fuse each multiply-add,
expert.SUMS), the critic's value and the actor's output to 1e-12 (they reassociate their
625-term sums),
and the noise filter and the command of a whole compiled trial to the same tolerance.
"""
import numpy as np
import pytest

import actor_critic as ac
import kinematics as kin
from cgrail import Agent, Config
from expert import (N_FEATURES, Expert, _critic_value, _td_update_and_act, _value_and_action,
                    rbf_features, rbf_grid)
from scene import NO_CONTACT, Scene, SceneConfig

TIGHT = dict(rtol=1e-12, atol=1e-14)
# After whole trials: hundreds of updates and postures, each a few roundings apart.
WHOLE_TRIALS = dict(rtol=1e-9, atol=1e-11)


def random_expert(rng, arm=0) -> Expert:
    expert = Expert(arm, 0)
    expert.actor_w[:] = rng.normal(0, 0.3, expert.actor_w.shape)
    expert.actor_b[:] = rng.normal(0, 0.3, 4)
    expert.critic_w[:] = rng.normal(0, 0.3, N_FEATURES)
    expert.critic_b[:] = rng.normal(0, 0.3, 1)
    return expert


def copy_of(expert: Expert) -> Expert:
    twin = Expert(expert.arm, expert.expert_id)
    twin.copy_policy_from(expert)
    return twin


WEIGHTS = ("actor_w", "actor_b", "critic_w", "critic_b")


@pytest.mark.parametrize("seed", range(5))
def test_features_are_the_compiled_rbf_features(seed):
    rng = np.random.default_rng(seed)
    chain = kin.arm_chain(kin.ARMS[seed % 2])
    centres, inv = rbf_grid(chain.lower, chain.upper)
    for _ in range(20):
        q = chain.lower + (chain.upper - chain.lower) * rng.random(4)
        np.testing.assert_allclose(rbf_features(q, centres, inv, np.empty(N_FEATURES)),
                                   ac.features(q, centres, inv), **TIGHT)


@pytest.mark.parametrize("seed", range(5))
def test_critic_and_actor_are_the_compiled_value_and_action(seed):
    rng = np.random.default_rng(seed)
    expert, y = random_expert(rng), rng.random(N_FEATURES)
    o = np.empty(4)
    v = _value_and_action(y, expert.actor_w, expert.actor_b, expert.critic_w, expert.critic_b, o)
    assert v == pytest.approx(ac.critic_value(y, expert.critic_w, expert.critic_b), rel=1e-12)
    assert _critic_value(y, expert.critic_w, expert.critic_b) == pytest.approx(v, rel=1e-12)
    np.testing.assert_allclose(o, ac.actor_output(y, expert.actor_w, expert.actor_b), **TIGHT)


@pytest.mark.parametrize("seed", range(5))
def test_td_update_is_the_compiled_step_of_the_loop(seed):
    """_td_update_and_act = td_update on the transition from y, then the critic and the
    actor at y_next with the updated weights; V_t is the critic at y_next before the
    update, as in the step loop."""
    rng = np.random.default_rng(seed)
    plain = random_expert(rng)
    fused = copy_of(plain)
    y, y_next = rng.random(N_FEATURES), rng.random(N_FEATURES)
    o, command = rng.random(4), rng.random(4)
    v_prev, reward = float(rng.normal()), 0.0
    v_next = ac.critic_value(y_next, plain.critic_w, plain.critic_b)
    gamma, lr_critic, lr_actor = 0.99, 0.02, 0.4
    ac.td_update(plain, ac.Transition(y, v_prev, o, command), reward, v_next, gamma,
                 lr_critic, lr_actor)
    o_fused = o.copy()
    v_fused = _td_update_and_act(y, y_next, o_fused, command, v_prev, v_next, reward, gamma,
                                 lr_critic, lr_actor, *(getattr(fused, w) for w in WEIGHTS))
    for name in WEIGHTS:                            # the same weights, to one rounding
        np.testing.assert_allclose(getattr(fused, name), getattr(plain, name), rtol=1e-15,
                                   atol=1e-16, err_msg=name)
    assert v_fused == pytest.approx(ac.critic_value(y_next, plain.critic_w, plain.critic_b),
                                    rel=1e-12)
    np.testing.assert_allclose(o_fused, ac.actor_output(y_next, plain.actor_w, plain.actor_b),
                               **TIGHT)


def test_a_compiled_trial_sends_the_plain_command_with_the_plain_noise():
    """A trial of an expert with random weights, learning off, nothing in reach: each command
    is clip(o + n) with o the plain actor at the logged posture and n the plain noise filter
    fed with the same Gaussian draws; the last transition is the plain one at the last
    posture but one."""
    far = Scene(SceneConfig(target_centres=((5, 5, 5), (6, 6, 6), (7, 7, 7))))
    config = Config(max_steps=60)
    agent = Agent(config, np.random.default_rng(0), far)
    expert = random_expert(np.random.default_rng(1), arm=1)
    expert.noise_decrease = 0.3
    attempt = agent.act(expert, np.zeros(9, np.uint8), learn=False, rng=np.random.default_rng(2))
    assert attempt.touched == NO_CONTACT and attempt.steps == config.max_steps
    centres, inv = agent.rbf[expert.arm]
    draws = np.random.default_rng(2).standard_normal((config.max_steps, 4))
    scale = ac.noise_scale(config.noise_sd, expert.noise_decrease)
    noise = np.zeros(4)
    for t in range(attempt.steps):
        y = ac.features(attempt.q_trajectory[t], centres, inv)
        o = ac.actor_output(y, expert.actor_w, expert.actor_b)
        noise = ac.filtered_noise(noise, draws[t], config.noise_smoothing, scale)
        np.testing.assert_allclose(attempt.commands[t], ac.command(o, noise), **TIGHT)
    last = attempt.last_step
    np.testing.assert_allclose(last.y, y, **TIGHT)
    np.testing.assert_allclose(last.o, o, **TIGHT)
    np.testing.assert_array_equal(last.command, attempt.commands[-1])
    assert last.v == pytest.approx(ac.critic_value(y, expert.critic_w, expert.critic_b), rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_the_plain_step_loop_is_the_compiled_one(seed):
    """actor_critic.run_steps, learning on, against expert._run_steps (Agent.act): the same
    steps and the same object touched, the weights and the last transition to 1e-9 after
    six trials, the random stream left at the same draw. In the main scene, with the arm's expert of a
    trained run, so that trials end on targets and boxes as well as at the time-out."""
    rng = np.random.default_rng(seed)
    agent = Agent(Config(max_steps=300), np.random.default_rng(seed))
    expert = random_expert(rng, arm=seed % 2)
    expert.actor_w *= 6.0                       # a decided actor: it reaches something
    plain = copy_of(expert)
    outcomes = set()
    for trial in range(6):
        phi = (rng.random(9) < 0.5).astype(np.uint8)
        a, b = np.random.default_rng([seed, trial]), np.random.default_rng([seed, trial])
        attempt = agent.act(expert, phi, learn=True, rng=a)
        constants = agent.step_constants(plain, learn=True)
        steps, touched, last = ac.run_steps(plain, agent.rbf[plain.arm], agent.scene, phi,
                                            kin.HOME_ANGLES.copy(), constants, b)
        assert (steps, touched) == (attempt.steps, attempt.touched)
        for name in WEIGHTS:
            np.testing.assert_allclose(getattr(plain, name), getattr(expert, name),
                                       **WHOLE_TRIALS, err_msg=name)
        np.testing.assert_allclose(last.y, attempt.last_step.y, **WHOLE_TRIALS)
        np.testing.assert_allclose(last.command, attempt.last_step.command, **WHOLE_TRIALS)
        assert a.random() == b.random()          # n_steps x 4 draws each, whatever the end
        outcomes.add("timeout" if touched == NO_CONTACT else "contact")
    assert outcomes == {"timeout", "contact"}    # both ends of a trial compared
