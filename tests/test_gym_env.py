"""The Gymnasium environment: API conformity, options, and one code path with the agent."""
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import gym_env  # noqa: E402  (registers CGrail/ICubReach-v0)
import compiled  # noqa: E402
import kinematics as kin  # noqa: E402
from cgrail import Agent, Config, trial_reward  # noqa: E402
from actor_critic import Expert  # noqa: E402
from scene import FIRST_OBSTACLE_ID, NO_CONTACT, TARGET_ON, Scene, SceneConfig  # noqa: E402


def test_registered_and_passes_the_env_checker_without_warnings():
    from gymnasium.utils.env_checker import check_env
    env = gym.make(gym_env.ENV_ID, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def rollout(env, seed, actions, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs["observation"].copy()]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append(np.concatenate([obs["observation"], obs["achieved_goal"], [reward]]))
        if terminated or truncated:
            break
    return out


def test_same_seed_same_trajectory():
    env = gym_env.ICubReachEnv()
    actions = np.random.default_rng(0).random((300, 4)).astype(np.float32)
    a, b = rollout(env, 5, actions), rollout(env, 5, actions)
    assert len(a) == len(b) > 1 and all(np.array_equal(x, y) for x, y in zip(a, b))
    c = rollout(env, 6, actions)
    assert len(c) != len(a) or not all(np.array_equal(x, y) for x, y in zip(a, c))


@pytest.mark.parametrize("options,message", [
    ({"goal": 3}, "goal"), ({"goal": "left"}, "goal"), ({"arm": "middle"}, "arm"),
    ({"context": [1, 0, 1]}, "context"), ({"context": [2] * 9}, "context"),
    ({"target": 1}, "unknown reset option"),
])
def test_bad_options_are_refused_by_name(options, message):
    with pytest.raises(ValueError, match=message):
        gym_env.ICubReachEnv().reset(seed=0, options=options)


def test_options_are_used_and_drawn_when_missing():
    env = gym_env.ICubReachEnv()
    ctx = [1, 0, 0, 0, 1, 0, 0, 0, 1]
    obs, info = env.reset(seed=1, options={"context": ctx, "goal": 1, "arm": "left"})
    assert info["arm"] == "left" and info["goal"] == 1
    np.testing.assert_array_equal(obs["observation"][4:], ctx)
    np.testing.assert_array_equal(obs["desired_goal"], env.scene.target_centres[1])
    drawn = {(env.reset(seed=s)[1]["goal"], env.reset(seed=s)[1]["arm"]) for s in range(40)}
    assert {g for g, _ in drawn} == {0, 1, 2}
    assert {arm for _, arm in drawn} == set(kin.ARMS)


def test_contacts_and_rewards_agree_with_the_agents_step_loop():
    """Replay the commands of the agent's compiled loop in the env: same postures, same
    contact, same step count, and the reward the agent's rule gives."""
    open_scene = SceneConfig.preset("open")     # random policies touch its targets often
    agent = Agent(Config(), np.random.default_rng(3), Scene(open_scene), engine=compiled.ENGINE)
    env = gym_env.ICubReachEnv(scene_config=open_scene)
    rng = np.random.default_rng(4)
    seen = set()
    for trial in range(60):
        arm = int(rng.integers(2))
        expert = Expert(arm, 0)
        expert.actor_w[:] = rng.normal(0, 1.5, expert.actor_w.shape)
        phi = (rng.random(9) < 0.6).astype(np.uint8)
        goal = int(rng.choice([0, 1] if arm == 0 else [1, 2]))
        attempt = agent.act(expert, phi, learn=False)
        env.reset(seed=0, options={"context": phi, "goal": goal, "arm": kin.ARMS[arm]})
        for t, command in enumerate(attempt.commands):
            _, reward, terminated, truncated, info = env.step(command)
            np.testing.assert_array_equal(env.q, attempt.q_trajectory[t + 1])
            if terminated or truncated:
                break
            assert reward == 0.0
        assert t + 1 == attempt.steps and info["touched"] == attempt.touched
        assert reward == trial_reward(agent.config, attempt.touched, attempt.touched == goal)
        kind = ("timeout" if attempt.touched == NO_CONTACT else
                "obstacle" if attempt.touched >= FIRST_OBSTACLE_ID else
                "goal" if attempt.touched == goal else "other target")
        seen.add(kind)
        if len(seen) == 4:
            break
    assert seen >= {"timeout", "obstacle", "goal"}


def test_compute_reward_is_vectorised_for_her_relabelling():
    env = gym_env.ICubReachEnv()
    env.reset(seed=0, options={"goal": 2, "arm": "right"})
    centre = env.scene.target_centres[2]
    achieved = np.array([centre + [env.scene.target_radius, 0, 0], centre + [0.2, 0, 0],
                         centre + [0.2, 0, 0], centre + [0.2, 0, 0]])
    desired = np.repeat(centre[None], 4, axis=0)
    infos = np.array([{"touched": 2, "timed_out": False}, {"touched": NO_CONTACT, "timed_out": False},
                      {"touched": FIRST_OBSTACLE_ID + 7, "timed_out": False},
                      {"touched": NO_CONTACT, "timed_out": True}])
    np.testing.assert_array_equal(env.compute_reward(achieved, desired, infos),
                                  [1.0, 0.0, -1.0, -0.5])
    relabelled = env.compute_reward(achieved, achieved, infos)     # HER: the goal reached
    np.testing.assert_array_equal(relabelled, [1.0, 1.0, 1.0, 1.0])


def test_render_is_the_colour_camera_with_the_touched_target_green():
    env = gym_env.ICubReachEnv(render_mode="rgb_array")
    env.reset(seed=0, options={"goal": 2, "arm": "right", "context": [0] * 9})
    frame = env.render()
    assert frame.shape == (60, 80, 3) and frame.dtype == np.uint8
    assert not np.all(frame == TARGET_ON, axis=-1).any()
    env.touched = 2
    assert np.all(env.render() == TARGET_ON, axis=-1).sum() > 10
    with pytest.raises(ValueError, match="render_mode"):
        gym_env.ICubReachEnv(render_mode="human")


@pytest.mark.parametrize("action,message", [
    ([np.nan, 0.5, 0.5, 0.5], "action must be finite"),
    ([np.inf, 0.5, 0.5, 0.5], "action must be finite"),
    (np.full((2, 2), 0.5), r"action must have shape \(4,\) \(4 commands in \[0, 1\], 0.5 = rest\), got shape \(2, 2\)"),
    (np.full(3, 0.5), r"action must have shape \(4,\).*got shape \(3,\)"),
    (np.full(5, 0.5), r"action must have shape \(4,\).*got shape \(5,\)"),
    ("left", "action must be real numbers of shape .* got strings"),
    # issue 36: cast to float and accepted, the imaginary part dropped with a ComplexWarning
    (["0.5", "0.5", "0.5", "0.5"], r"action must be real numbers of shape \(4,\) .* got strings: "
                                   r"\['0.5'"),
    (np.full(4, 0.5 + 1j), "action must be real numbers .* got complex numbers"),
    (np.ones(4, bool), "action must be real numbers .* got booleans"),
])
def test_a_bad_action_is_refused_by_name_and_leaves_the_episode_as_it_was(action, message):
    env = gym_env.ICubReachEnv()
    env.reset(seed=0, options={"goal": 0, "arm": "left"})
    env.step(np.full(4, 0.9, np.float32))
    q, t = env.q.copy(), env.t
    with pytest.raises(ValueError, match=message):
        env.step(action)
    np.testing.assert_array_equal(env.q, q)
    assert env.t == t and np.isfinite(env.step(np.full(4, 1.7))[0]["observation"]).all()  # clipped


@pytest.mark.parametrize("call,message", [
    (lambda env: gym_env.ICubReachEnv().step(np.full(4, 0.5)), r"call reset\(\) before step\(\)"),
    (lambda env: gym_env.ICubReachEnv(render_mode="rgb_array").render(),
     r"call reset\(\) before render\(\)"),
    (lambda env: gym_env.ICubReachEnv(max_steps=2.5), "max_steps must be a positive integer"),
    (lambda env: gym_env.ICubReachEnv(max_steps=True), "max_steps must be a positive integer"),
    (lambda env: gym_env.ICubReachEnv(scene_config="pie"), "scene_config must be a SceneConfig"),
    (lambda env: env.reset(options=[("goal", 1)]), "options must be a dict"),
    (lambda env: env.reset(options={"goal": True}), "goal"),
    (lambda env: env.compute_reward(np.zeros(2), np.zeros(2), {"touched": -1, "timed_out": False}),
     r"achieved_goal must have shape \(3,\)"),
    (lambda env: env.compute_reward(np.zeros((2, 3)), np.zeros((3, 3)), [{}] * 2),
     r"desired_goal must have shape \(2, 3\)"),
    (lambda env: env.compute_reward(np.zeros((2, 3)), np.zeros((2, 3)),
                                    [{"touched": -1, "timed_out": False}]),
     "info must be one step's info dict .* per goal pair: 2 pair"),
    (lambda env: env.compute_reward(np.full(3, np.nan), np.zeros(3), {"touched": -1, "timed_out": False}),
     "achieved_goal must be finite"),
])
def test_the_envs_other_doors_refuse_bad_input_by_name(call, message):
    env = gym_env.ICubReachEnv()
    env.reset(seed=0)
    with pytest.raises((ValueError, gym.error.ResetNeeded), match=message):
        call(env)


@pytest.mark.parametrize("bad", [dict(options={"goal": 7}), dict(options="x"),
                                 dict(options={"arm": "middle"}), dict(seed=-1)],
                         ids=["goal=7", "options=x", "arm=middle", "seed=-1"])
def test_a_refused_first_reset_leaves_a_made_env_usable(bad):
    """gymnasium's passive checker marks its first reset done before it calls the env's: a
    refused first reset left it without the reset's data, and the first step of the valid
    episode after it raised the checker's TypeError. The registered env's outer wrapper
    (gym_env.CheckedReset) refuses before the checker sees the reset."""
    env = gym.make(gym_env.ENV_ID)
    with pytest.raises((ValueError, gym.error.Error)):
        env.reset(**bad)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert info["steps"] == 1


def test_a_refused_reset_leaves_the_episode_and_the_seeding_as_they_were():
    env = gym_env.ICubReachEnv()
    env.reset(seed=3, options={"goal": 1, "arm": "left"})
    before = (env.goal, env.arm, env.context.copy(), env.np_random.bit_generator.state)
    for bad in ({"goal": 7}, {"context": [2] * 9}, {"goal": 0, "arm": "middle"}):
        with pytest.raises(ValueError):
            env.reset(seed=11, options=bad)
        assert (env.goal, env.arm) == before[:2]
        np.testing.assert_array_equal(env.context, before[2])
        assert env.np_random.bit_generator.state == before[3]        # not reseeded by 11


def test_an_ended_episode_needs_a_reset_whether_terminated_or_truncated():
    """After truncation step went on (-0.5 each step), while after termination it raised;
    render before reset gave an AttributeError."""
    env = gym_env.ICubReachEnv(max_steps=3)
    env.reset(seed=0, options={"goal": 0, "arm": "left", "context": [0] * 9})
    rest = np.full(4, 0.5, np.float32)
    ends = [env.step(rest)[2:4] for _ in range(3)]
    assert ends == [(False, False), (False, False), (False, True)]
    q = env.q.copy()
    with pytest.raises(gym.error.ResetNeeded, match=r"the episode has ended \(truncated after 3 "
                                                     r"steps\); call reset\(\) before step\(\)"):
        env.step(rest)
    np.testing.assert_array_equal(env.q, q)
    env.reset(seed=0, options={"goal": 0, "arm": "left", "context": [0] * 9})
    assert env.step(rest)[2:4] == (False, False)             # a reset starts a new episode
    env.touched = FIRST_OBSTACLE_ID                             # as a contact leaves it
    with pytest.raises(gym.error.ResetNeeded, match="terminated: a contact"):
        env.step(rest)
