"""The compiled step loop agrees with its own source run as plain Python (NUMBA_DISABLE_JIT=1).

The compiled 625-term sums are reassociated into vector lanes and their multiply-adds fused
(``compiled.step_loop.SUMS``), the plain ones run in feature order, rounding twice: steps and contacts must agree exactly, angles, values and weights
to the last few bits.
"""
import os
import subprocess
import sys

import numpy as np
from step_loop_probe import probe

import compiled
from compiled import step_loop

HERE = os.path.dirname(os.path.abspath(__file__))


def test_jitted_and_plain_python_step_loop_agree_on_contacts_trajectories_and_weights(tmp_path):
    assert hasattr(step_loop._run_steps, "py_func")       # it really is compiled here
    jitted, plain = tmp_path / "jit.npz", tmp_path / "plain.npz"
    probe(jitted)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1",
               PYTHONPATH=os.pathsep.join([os.path.dirname(HERE), HERE]))
    run = subprocess.run([sys.executable, os.path.join(HERE, "step_loop_probe.py"), str(plain)],
                         check=True, env=env, cwd=HERE, timeout=600, capture_output=True, text=True)
    said = [line for line in run.stderr.splitlines() if "NUMBA_DISABLE_JIT is set" in line]
    assert len(said) == 1 and "about 100x slower" in said[0]      # said once, in one line
    a, b = np.load(jitted), np.load(plain)
    assert sorted(a.files) == sorted(b.files)
    for name in a.files:
        if name.startswith("end_"):                      # steps, object touched: exact
            np.testing.assert_array_equal(a[name][:2], b[name][:2], err_msg=name)
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, atol=1e-14, err_msg=name)
    # The probe really learnt something and moved the arm.
    assert np.abs(a["actor_w_0"]).max() > 0 and np.abs(a["critic_w_1"]).max() > 0
    assert np.ptp(a["q_0_0"], axis=0).max() > 0.05


def test_every_trial_draws_its_full_noise_budget_as_numpy_would():
    """The loop draws 4 normals per step from the run's Generator (numba's draws are
    NumPy's), and a trial ending early discards the rest: max_steps x 4 draws per trial."""
    from cgrail import Agent, Config
    from scene import NO_CONTACT
    config = Config(max_steps=300)
    agent = Agent(config, np.random.default_rng(3), engine=compiled.ENGINE)
    phi = np.zeros(9, dtype=np.uint8)
    lengths = set()
    for trial in range(6):
        rng, twin = np.random.default_rng(trial), np.random.default_rng(trial)
        attempt = agent.act(agent.explorers[trial % 2], phi, learn=False, rng=rng)
        lengths.add("early" if attempt.touched != NO_CONTACT else "full")
        normals = twin.standard_normal((config.max_steps, 4))
        assert rng.bit_generator.state == twin.bit_generator.state
        # the first command is o + the first filtered draw (o = 0.5 for an untrained expert)
        first = np.clip(0.5 + config.noise_smoothing * config.noise_sd * normals[0], 0, 1)
        np.testing.assert_allclose(attempt.commands[0], first, rtol=1e-12)
    assert lengths == {"early", "full"}      # both kinds of trial were checked


def test_a_trial_starts_at_home_and_only_the_scoop_touches():
    """q_log[0] is the home posture, and the swept contact test follows the scoop point from
    home: a box between the elbow and the scoop (links do not collide) is never touched."""
    import kinematics as kin
    from cgrail import Agent, Config
    from scene import NO_CONTACT, Scene, SceneConfig
    elbow, scoop = kin.both_arms_points(0, kin.HOME_ANGLES)[0][3:5]
    mid = 0.5 * (elbow + scoop)
    box = (tuple(mid - 0.004), tuple(mid + 0.004))
    far = ((5.0, 5.0, 5.0), (5.01, 5.01, 5.01))
    scene = Scene(SceneConfig(target_centres=((5, 5, 5), (6, 6, 6), (7, 7, 7)),
                              boxes=(box,) + (far,) * 8))
    agent = Agent(Config(max_steps=5), np.random.default_rng(0), scene, compiled.ENGINE)
    compiled.engine.step_buffers(5).q_log[:] = np.nan
    still = agent.explorers[0]
    still.noise_decrease = 1.0                  # no noise: the untrained arm stays at rest
    attempt = agent.act(still, np.ones(9, np.uint8), learn=False)
    np.testing.assert_array_equal(attempt.q_trajectory[0], kin.HOME_ANGLES)
    assert attempt.touched == NO_CONTACT and attempt.steps == 5
