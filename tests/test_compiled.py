"""Each kernel of the compiled engine (compiled/) computes the plain function it replaces.

The expert's (compiled/step_loop.py against actor_critic.py), on random inputs: the updated
weights to one rounding (the kernels fuse each multiply-add, step_loop.SUMS), the critic's
value and the actor's output to 1e-12 (they reassociate their 625-term sums), the noise
filter and the command of a whole compiled trial to the same tolerance, and whole trials,
learning on and off. The arm's chain against Pinocchio (kinematics.arm_points), the world's
contact and camera against scene.py's, the selectors' draw against Generator.choice.
tests/test_engines.py compares the two engines' whole runs.
"""
import os
import shutil

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import actor_critic as ac
import compiled
import kinematics as kin
from actor_critic import N_FEATURES, Expert, rbf_grid
from cgrail import PLAIN, Agent, Config, softmax
from compiled import cache, chain, engine, world
from compiled.step_loop import _critic_value, _td_update_and_act, _value_and_action, rbf_features
from scene import N_OBSTACLES, N_TARGETS, NO_CONTACT, Scene, SceneConfig, change_map, is_blue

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
    lower, upper = kin.joint_limits(kin.ARMS[seed % 2])
    centres, inv = rbf_grid(lower, upper)
    for _ in range(20):
        q = lower + (upper - lower) * rng.random(4)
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
    agent = Agent(config, np.random.default_rng(0), far, compiled.ENGINE)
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
    """actor_critic.run_steps against the compiled engine's, learning on and off: the same
    steps, the same object touched and the same camera change map, the weights, postures and
    the last transition to 1e-9 after six trials, the random stream left at the same draw.
    In the main scene, with a decided actor, so that trials end on targets and boxes as well
    as at the time-out."""
    rng = np.random.default_rng(seed)
    agent = Agent(Config(max_steps=300), np.random.default_rng(seed), engine=compiled.ENGINE)
    expert = random_expert(rng, arm=seed % 2)
    expert.actor_w *= 6.0                       # a decided actor: it reaches something
    plain = copy_of(expert)
    outcomes = set()
    for trial in range(6):
        phi = (rng.random(9) < 0.5).astype(np.uint8)
        learn = trial % 3 != 2
        a, b = np.random.default_rng([seed, trial]), np.random.default_rng([seed, trial])
        fast = agent.act(expert, phi, learn=learn, rng=a)
        slow = ac.run_steps(plain, agent.rbf[plain.arm], agent.scene, phi, agent.scene.home.copy(),
                            agent.step_constants(plain, learn=learn), b)
        assert (slow.steps, slow.touched, slow.arm) == (fast.steps, fast.touched, fast.arm)
        assert (slow.change is None) == (fast.change is None)
        if fast.change is not None:
            np.testing.assert_array_equal(slow.change, fast.change)
        for name in WEIGHTS:
            np.testing.assert_allclose(getattr(plain, name), getattr(expert, name),
                                       **WHOLE_TRIALS, err_msg=name)
        np.testing.assert_allclose(slow.q_trajectory, fast.q_trajectory, **WHOLE_TRIALS)
        np.testing.assert_allclose(slow.commands, fast.commands, **WHOLE_TRIALS)
        np.testing.assert_allclose(slow.scoop, fast.scoop, **WHOLE_TRIALS)
        for field in ("y", "o", "command"):
            np.testing.assert_allclose(getattr(slow.last_step, field),
                                       getattr(fast.last_step, field), **WHOLE_TRIALS)
        assert slow.last_step.v == pytest.approx(fast.last_step.v, rel=1e-9, abs=1e-11)
        assert a.random() == b.random()          # n_steps x 4 draws each, whatever the end
        outcomes.add(("learning" if learn else "acting",
                      "timeout" if fast.touched == NO_CONTACT else "contact"))
    assert {end for _, end in outcomes} == {"timeout", "contact"}   # both ends compared
    assert {kind for kind, _ in outcomes} == {"learning", "acting"}


def test_the_compiled_last_step_update_is_td_update_bit_for_bit():
    rng = np.random.default_rng(4)
    plain = random_expert(rng)
    fast = copy_of(plain)
    step = ac.Transition(rng.random(N_FEATURES), float(rng.normal()), rng.random(4), rng.random(4))
    d_plain = PLAIN.td_update(plain, step, -0.5, 0.0, 0.99, 0.02, 0.4)
    d_fast = compiled.ENGINE.td_update(fast, step, -0.5, 0.0, 0.99, 0.02, 0.4)
    assert d_plain == d_fast
    for name in WEIGHTS:
        np.testing.assert_array_equal(getattr(fast, name), getattr(plain, name), err_msg=name)


# -- the arm's chain against Pinocchio -------------------------------------------------
@pytest.mark.parametrize("arm", kin.ARMS)
def test_the_compiled_chain_is_pinocchios_forward_kinematics(arm):
    rng = np.random.default_rng(kin.ARMS.index(arm))
    lower, upper = kin.joint_limits(arm)
    for _ in range(200):
        q = lower + (upper - lower) * rng.random(4)
        np.testing.assert_allclose(chain.arm_points(arm, q), kin.arm_points(arm, q),
                                   rtol=0, atol=1e-12)
    np.testing.assert_array_equal(chain.scoop_point(arm, q), chain.arm_points(arm, q)[4])


@settings(max_examples=200, deadline=None)
@given(start=st.lists(st.floats(0, 1), min_size=4, max_size=4),
       command=st.lists(st.floats(0, 1), min_size=4, max_size=4), arm=st.sampled_from(kin.ARMS))
def test_the_compiled_integration_is_the_plain_one_bit_for_bit(start, command, arm):
    lower, upper = kin.joint_limits(arm)
    q = lower + np.array(start) * (upper - lower)
    expected = kin.integrate(q, np.array(command), kin.MAX_JOINT_SPEED, kin.DT, lower, upper)
    chain.integrate(q, np.array(command), kin.MAX_JOINT_SPEED, kin.DT, lower, upper)
    np.testing.assert_array_equal(q, expected)


# -- the world: contact and the camera against scene.py ----------------------------------
SCENE = Scene()


@settings(max_examples=300, deadline=None)
@given(p=st.lists(st.floats(-0.5, 0.3), min_size=3, max_size=3),
       d=st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3),
       bits=st.lists(st.integers(0, 1), min_size=9, max_size=9))
def test_the_compiled_contact_is_the_scenes(p, d, bits):
    p_from = np.array(p)
    p_to = p_from + np.array(d)
    context = np.array(bits, np.uint8)
    assert world.contact(SCENE, p_from, p_to, context) == SCENE.contact(p_from, p_to, context)


def test_the_compiled_contact_is_the_scenes_on_segments_aimed_at_every_object():
    """Random segments hit the objects rarely: these start outside each object and end
    inside or just past it, so that every object's answer is compared."""
    rng = np.random.default_rng(5)
    centres = list(SCENE.target_centres) + list(0.5 * (SCENE.box_lo + SCENE.box_hi))
    hits = set()
    for _ in range(400):
        aim = centres[int(rng.integers(len(centres)))] + rng.normal(0, 0.01, 3)
        start = aim + rng.normal(0, 0.08, 3)
        end = start + (aim - start) * rng.uniform(0.5, 1.5)
        context = (rng.random(N_OBSTACLES) < 0.7).astype(np.uint8)
        got = SCENE.contact(start, end, context)
        assert world.contact(SCENE, start, end, context) == got
        hits.add(got)
    assert len(hits) >= 10         # targets, boxes and misses all compared


@settings(max_examples=200, deadline=None)
@given(bits=st.lists(st.integers(0, 1), min_size=9, max_size=9),
       on=st.lists(st.booleans(), min_size=3, max_size=3),
       arm=st.integers(0, 1), u=st.lists(st.floats(0, 1), min_size=4, max_size=4),
       du=st.lists(st.floats(-0.05, 0.05), min_size=4, max_size=4))
def test_the_compiled_camera_is_the_scenes(bits, on, arm, u, du):
    """The rasteriser paints the scene's frame pixel for pixel; the touch event, computed on
    the touched disc alone, is the scene's change map of the two rendered frames, and the
    step loop's (both arms' points computed in the kernel) the scene's arm_touch_event."""
    lower, upper = kin.joint_limits(kin.ARMS[arm])
    q = lower + np.array(u) * (upper - lower)
    q_after = np.clip(q + np.array(du), lower, upper)
    context, on = np.array(bits, np.uint8), np.array(on)
    before = np.array(kin.both_arms_points(arm, q))
    after = np.array(kin.both_arms_points(arm, q_after))
    frame = SCENE.render(context, on, before)
    np.testing.assert_array_equal(world.render(SCENE, context, on, before), frame)
    assert is_blue(frame).any()
    for touched in range(N_TARGETS):
        expected = SCENE.touch_event(context, touched, before, after)
        np.testing.assert_array_equal(world.touch_event(SCENE, context, touched, before, after),
                                      expected)
        np.testing.assert_array_equal(
            world.arm_touch_event(SCENE, context, touched, arm, q, q_after),
            SCENE.arm_touch_event(context, touched, arm, q, q_after))


# -- the selectors' draw -----------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.floats(-2, 2), min_size=1, max_size=10),
       tau=st.sampled_from([0.01, 0.05, 1.0]), seed=st.integers(0, 2 ** 32 - 1))
def test_the_compiled_softmax_draw_is_the_plain_one(values, tau, seed):
    """The same index from the same uniform, the random stream left at the same draw, and
    the softmax's values within 1e-14 of the plain numpy expression."""
    np.testing.assert_allclose(engine.softmax(values, tau), softmax(values, tau), rtol=1e-14,
                               atol=1e-300)
    a, b = np.random.default_rng(seed), np.random.default_rng(seed)
    assert compiled.ENGINE.softmax_draw(a, values, tau) == PLAIN.softmax_draw(b, values, tau)
    assert a.random() == b.random()


@pytest.mark.parametrize("tau", [1e-320, 1e-310, 1e-300])
def test_both_engines_draw_alike_where_values_over_tau_overflow(tau):
    """--set goal_tau=1e-320: the compiled draw returned an index past the end where the
    plain one raised numpy's "Probabilities contain NaN". Both now draw the largest value's
    index (ties uniformly), the random stream at the same place."""
    for values in ([0.5, 0.2], [0.0, 0.3], [0.2, 0.7, 0.7], [0.0, 0.0]):
        a, b = np.random.default_rng(0), np.random.default_rng(0)
        fast = [compiled.ENGINE.softmax_draw(a, values, tau) for _ in range(20)]
        plain = [PLAIN.softmax_draw(b, values, tau) for _ in range(20)]
        assert fast == plain and a.random() == b.random()
        assert {values[i] for i in fast} == {max(values)}
    assert engine.softmax([0.5, 0.2], tau) == softmax([0.5, 0.2], tau).tolist()


@settings(max_examples=100, deadline=None)
@given(values=st.lists(st.sampled_from([0.0, 0.0, 0.1, 0.25, 1.0]), min_size=2, max_size=6)
       .filter(lambda p: sum(p) > 0), seed=st.integers(0, 2 ** 32 - 1))
def test_draw_index_is_generator_choice_with_exact_zeros_in_p(values, seed):
    p = [x / sum(values) for x in values]
    a, b = np.random.default_rng(seed), np.random.default_rng(seed)
    assert engine.draw_index(a, p) == int(b.choice(len(p), p=np.array(p)))
    assert a.random() == b.random()


@given(st.lists(st.floats(-1e6, 1e6) | st.floats(0, 1), min_size=1, max_size=200))
def test_the_sum_helper_sums_in_numpys_order(values):
    assert engine.numpy_sum(values) == float(np.add.reduce(np.array(values)))


@given(st.lists(st.sampled_from([k / 20 for k in range(21)]) | st.floats(0, 1)
                | st.floats(-1e6, 1e6), min_size=1, max_size=200))
def test_the_compiled_mean_is_the_plain_one_bit_for_bit(values):
    """Sums of many terms depend on their order: the helper must sum as numpy does (below 8
    terms, to 128, and beyond); Delta C is logged."""
    from cgrail import mean
    assert compiled.ENGINE.mean(values) == PLAIN.mean(values) == mean(values) == float(np.mean(values))


# -- numba's cache ------------------------------------------------------------------------
def test_the_compiled_cache_is_keyed_by_every_compiled_module(tmp_path):
    """numba keys a cached kernel by its own file: a change to a kernel it inlines from
    another module must move the whole cache (compiled.cache.compiled_cache_dir)."""
    if not os.environ.get("NUMBA_CACHE_DIR"):
        assert numba.config.CACHE_DIR == cache.compiled_cache_dir()
    for name in cache.COMPILED_MODULES:
        os.makedirs(os.path.dirname(tmp_path / name), exist_ok=True)
        shutil.copy(os.path.join(cache.ROOT, name), tmp_path / name)
    before = cache.compiled_cache_dir(str(tmp_path))
    assert before.startswith(str(tmp_path / "__pycache__" / "numba-"))
    for name in cache.COMPILED_MODULES:
        with open(tmp_path / name, "a") as f:
            f.write("\n# changed\n")
        after = cache.compiled_cache_dir(str(tmp_path))
        assert after != before, name
        before = after


def test_an_unreadable_cache_entry_is_discarded_in_one_line_and_the_kernel_compiled_afresh(tmp_path):
    """A truncated .nbi and .nbc of the contact kernel (a full disk, a copy cut short): the
    process goes on with one line saying so, and its answers are the ones the intact cache
    gives. (Every kernel's entries are read the same way; the step loop's took 7 s to
    compile afresh, the contact's under a second.)"""
    import subprocess
    import sys
    if os.environ.get("NUMBA_CACHE_DIR") or numba.config.DISABLE_JIT:
        pytest.skip("needs the project's own numba cache folder")
    code = ("import numpy as np; from compiled import world; from scene import Scene; s = Scene(); "
            "print([world.contact(s, c + 0.1, c, np.ones(9)) for c in s.target_centres])")
    scene = Scene()
    expected = str([world.contact(scene, c + 0.1, c, np.ones(9)) for c in scene.target_centres])
    assert str(NO_CONTACT) not in expected     # each segment ends in a target's centre
    # (in this process: the contact kernel is in the cache folder, loaded or compiled)
    shutil.copytree(numba.config.CACHE_DIR, tmp_path / "cache")
    damaged = [p for p in (tmp_path / "cache").rglob("world._first_contact-*")]
    assert {p.suffix for p in damaged} == {".nbi", ".nbc"}
    for path in damaged:
        path.write_bytes(path.read_bytes()[:len(path.read_bytes()) // 2])
    run = subprocess.run([sys.executable, "-c", code], cwd=cache.ROOT, capture_output=True,
                         text=True, env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache")))
    assert run.returncode == 0, run.stderr
    assert run.stdout == expected + "\n"
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "could not be read" in lines[0] and "_first_contact" in lines[0], lines
    assert "Traceback" not in run.stderr
