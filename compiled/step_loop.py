"""Algorithm 1's time-step loop (lines 21-26) compiled: the expert's equations of
``actor_critic.py`` fused into one numba kernel with the world's step (``compiled/world.py``)
and the arm's chain (``compiled/chain.py``).

:func:`_run_steps` is the inner loop (act, integrate, observe, update); with
``NUMBA_DISABLE_JIT=1`` the very same source runs as plain Python (tests/test_step_loop.py
compares the two). All sums are written out (no BLAS calls). The kernels trust their inputs:
``compiled.engine.run_steps`` builds every one.

The 625-term passes of the critic and the actor are compiled with
``fastmath={"reassoc", "contract"}`` (:data:`SUMS`): summed in one running total they are
chains of 625 dependent additions, which bounded the whole loop; reassociated, the compiler
splits them into vector lanes (the five sums of a step: 0.73 -> 0.26 us); contracted, each
multiply-add (a weight's update, a term of a sum) is one fused instruction that rounds once
instead of twice, which halves the arithmetic of the TD pass, the loop's bound. The last bits
then differ from the plain equations': an updated weight by at most one rounding, values
and outputs by ~1e-15, and the per-trial logs are identical (tests/test_engines.py).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from actor_critic import RBF_PER_DIM, Transition
from compiled.chain import STEP_KERNEL, arm_points_into
from compiled.world import _arm_touch_change, _move_arm
from scene import FIRST_OBSTACLE_ID, NO_CONTACT

SUMS = {"reassoc", "contract"}   # fastmath flags of the 625-term passes (module docstring)

# The step loop's inputs as named bundles (numba compiles namedtuples of arrays and numbers).
# One expert: its RBF grid and its weights (updated in place).
ExpertArrays = namedtuple("ExpertArrays", "rbf_centres inv_two_sigma2 actor_w actor_b critic_w critic_b")
# Scratch and output arrays: features, actor output, command; the postures and commands logged,
# and the camera's change map of a touched target (60 x 80 booleans).
StepBuffers = namedtuple("StepBuffers", "y o command q_log command_log change")


@njit(cache=True)
def _joint_factors(q, centres, inv_two_sigma2, d):
    """The 5 Gaussian factors exp(-(q_d - c_dk)^2 / (2 sigma_d^2)) of joint d, a tuple
    (kept in registers: the step loop calls this 4 times a step)."""
    x, c, s = q[d], centres[d], inv_two_sigma2[d]
    return (math.exp(-(x - c[0]) * (x - c[0]) * s), math.exp(-(x - c[1]) * (x - c[1]) * s),
            math.exp(-(x - c[2]) * (x - c[2]) * s), math.exp(-(x - c[3]) * (x - c[3]) * s),
            math.exp(-(x - c[4]) * (x - c[4]) * s))


@njit(**STEP_KERNEL)
def rbf_features(q, centres, inv_two_sigma2, out):
    """y_i = exp(-sum_d (q_d - c_id)^2 / (2 sigma_d^2)) on the 5^4 grid (separable product:
    y = ((a0 a1) a2) a3 of the joints' factors, the last joint varying fastest)."""
    if centres.shape[1] != RBF_PER_DIM or out.shape[0] != RBF_PER_DIM ** 4:
        raise ValueError("rbf_features needs RBF_PER_DIM centres per joint and an output "
                         "of RBF_PER_DIM ** 4 features")
    a0 = _joint_factors(q, centres, inv_two_sigma2, 0)
    a1 = _joint_factors(q, centres, inv_two_sigma2, 1)
    a2 = _joint_factors(q, centres, inv_two_sigma2, 2)
    e0, e1, e2, e3, e4 = _joint_factors(q, centres, inv_two_sigma2, 3)
    for a in range(RBF_PER_DIM):
        for b in range(RBF_PER_DIM):
            ab = a0[a] * a1[b]
            for c in range(RBF_PER_DIM):
                abc = ab * a2[c]
                i = 125 * a + 25 * b + 5 * c     # from the loop counters: never negative,
                out[i] = abc * e0                # so the compiler drops the wrap-around test
                out[i + 1] = abc * e1
                out[i + 2] = abc * e2
                out[i + 3] = abc * e3
                out[i + 4] = abc * e4
    return out


@njit(cache=True)
def logistic(s):
    """The actor's squashing function 1 / (1 + e^-s)."""
    return 1.0 / (1.0 + math.exp(-s))


@njit(cache=True, fastmath=SUMS)
def _critic_value(y, critic_w, critic_b):
    """V = b_V + sum_i u_i y_i."""
    v = critic_b[0]
    for i in range(y.shape[0]):
        v += critic_w[i] * y[i]
    return v


@njit(cache=True, fastmath=SUMS)
def _value_and_action(y, actor_w, actor_b, critic_w, critic_b, o):
    """The critic's V and the actor's o_j = logistic(b_j + sum_i w_ji y_i), one pass over y.

    Writes ``o``, returns V. Walking the features once keeps the five sums independent, so
    the CPU overlaps them; each is reassociated into vector lanes like :func:`_critic_value`'s
    (as plain Python, each sum runs in feature order).
    """
    w0, w1, w2, w3 = actor_w[0], actor_w[1], actor_w[2], actor_w[3]
    v = critic_b[0]
    s0, s1, s2, s3 = actor_b[0], actor_b[1], actor_b[2], actor_b[3]
    for i in range(y.shape[0]):
        yi = y[i]
        v += critic_w[i] * yi
        s0 += w0[i] * yi
        s1 += w1[i] * yi
        s2 += w2[i] * yi
        s3 += w3[i] * yi
    o[0], o[1], o[2], o[3] = logistic(s0), logistic(s1), logistic(s2), logistic(s3)
    return v


@njit(cache=True)
def td_error(reward, gamma, v_next, v_prev):
    """delta = r + gamma V_t - V_{t-1} (kept out of the fast-math functions)."""
    return reward + gamma * v_next - v_prev


@njit(cache=True)
def actor_step(lr_actor, delta, command_j, o_j):
    """Step size of actor output j: eta_a delta (o^n_j - o_j) o_j (1 - o_j)."""
    return lr_actor * delta * (command_j - o_j) * o_j * (1.0 - o_j)


@njit(cache=True, fastmath=SUMS)
def _td_update_and_act(y, y_next, o, command, v_prev, v_next, reward, gamma, lr_critic,
                       lr_actor, actor_w, actor_b, critic_w, critic_b):
    """``actor_critic.td_update`` on the transition from ``y``, then :func:`_value_and_action`
    at ``y_next`` with the updated weights, in one pass over the features.

    The step loop's every step does both; in one pass each weight is loaded and stored once
    (1.6x faster). The updated weights are those of ``actor_critic.td_update`` to one
    rounding (each update is one fused multiply-add); the sums are formed as
    :func:`_value_and_action` forms them. Writes ``o``, returns
    V(y_next).
    """
    delta = td_error(reward, gamma, v_next, v_prev)
    step_c = lr_critic * delta
    a0 = actor_step(lr_actor, delta, command[0], o[0])
    a1 = actor_step(lr_actor, delta, command[1], o[1])
    a2 = actor_step(lr_actor, delta, command[2], o[2])
    a3 = actor_step(lr_actor, delta, command[3], o[3])
    w0, w1, w2, w3 = actor_w[0], actor_w[1], actor_w[2], actor_w[3]
    critic_b[0] += step_c
    actor_b[0] += a0
    actor_b[1] += a1
    actor_b[2] += a2
    actor_b[3] += a3
    v = critic_b[0]
    s0, s1, s2, s3 = actor_b[0], actor_b[1], actor_b[2], actor_b[3]
    for i in range(y.shape[0]):
        yi, ni = y[i], y_next[i]
        critic_w[i] += step_c * yi
        v += critic_w[i] * ni
        w0[i] += a0 * yi
        s0 += w0[i] * ni
        w1[i] += a1 * yi
        s1 += w1[i] * ni
        w2[i] += a2 * yi
        s2 += w2[i] * ni
        w3[i] += a3 * yi
        s3 += w3[i] * ni
    o[0], o[1], o[2], o[3] = logistic(s0), logistic(s1), logistic(s2), logistic(s3)
    return v


@njit(cache=True)
def _run_steps(q, chain, objects, camera, present, expert, constants, rng, buffers):
    """Algorithm 1's time-step loop for one trial, up to ``constants.n_steps`` steps.

    ``chain``: the acting arm (``compiled.chain.ChainArrays``); ``objects``, ``camera`` and
    ``present``: the scene (``compiled.world.ObjectArrays``, the acting arm's ``CameraArrays``)
    and the context's 9 bits; ``expert``: :data:`ExpertArrays`
    (its weights are learnt in place); ``constants``: ``actor_critic.StepConstants``; ``rng``: the
    run's Generator; ``buffers``: :data:`StepBuffers`.

    Runs every step until the scoop touches an object or the time is up. Each step that
    does not end the trial is learnt from at once (reward 0). The last step's transition is
    returned, not learnt: its reward needs goal matching, which the caller does. If the last
    step touched a target, the camera's change map of that step is written to
    ``buffers.change`` (``compiled.world.arm_touch_event``, the same kernel): the event that
    goal matching reads (Alg.1 L25), computed here to spare a second call a trial.
    ``q`` ends at the final posture; ``q_log[t]`` is the posture after t steps,
    ``command_log[t]`` the command of step t + 1. The noise starts from 0.

    The noise's Gaussian draws come from ``rng`` (numba draws exactly as NumPy does), 4 per
    step; a trial that ends early still draws its remaining steps' (and discards them), so
    every trial takes n_steps x 4 draws and the run's random stream does not depend on
    where trials end.

    Returns (steps taken, id of the object touched or -1, the last step's
    ``actor_critic.Transition``, the scoop point at the end).

    Compiled and unchecked (a wrong shape reads or writes past an array):
    ``compiled.engine.run_steps`` builds every input.
    """
    c = constants
    # The bundles' arrays as locals, read once: each read of a bundle's field inside the
    # loop is a new reference, two atomic counter updates per read and step.
    centres, inv_two_sigma2 = expert.rbf_centres, expert.inv_two_sigma2
    actor_w, actor_b, critic_w, critic_b = (expert.actor_w, expert.actor_b, expert.critic_w,
                                            expert.critic_b)
    y, o, command = buffers.y, buffers.o, buffers.command
    q_log, command_log = buffers.q_log, buffers.command_log
    y_next = np.empty(y.shape[0])           # y and y_next swap buffers each step
    points = np.empty((5, 3))
    noise = np.zeros(4)
    q_log[0] = q
    arm_points_into(chain.rotations, chain.translations, chain.axes, chain.tip, q, points)
    p_prev = points[4].copy()
    rbf_features(q, centres, inv_two_sigma2, y)
    v_prev = _value_and_action(y, actor_w, actor_b, critic_w, critic_b, o)
    t, hit = 0, NO_CONTACT
    for t in range(c.n_steps):                                        # Alg.1 L8, L21
        for j in range(4):
            noise[j] += c.noise_smoothing * (c.noise_scale * rng.standard_normal() - noise[j])
            command[j] = min(max(o[j] + noise[j], 0.0), 1.0)          # Alg.1 L22
        for j in range(4):                   # element by element: a row copy costs 3x
            command_log[t, j] = command[j]
        hit = _move_arm(q, command, c.max_speed, c.dt, chain, objects, present,    # Alg.1 L23
                       points, p_prev)
        for j in range(4):                                            # Alg.1 L24
            q_log[t + 1, j] = q[j]
        if hit != NO_CONTACT or t == c.n_steps - 1:                   # Alg.1 L21: the end
            break
        rbf_features(q, centres, inv_two_sigma2, y_next)
        if c.learn:                          # (a transfer trial's borrowed expert does not)
            v_prev = _td_update_and_act(y, y_next, o, command, v_prev,    # Alg.1 L26, r_t = 0
                                        _critic_value(y_next, critic_w, critic_b), 0.0,
                                        c.gamma, c.lr_critic, c.lr_actor, actor_w, actor_b,
                                        critic_w, critic_b)
        else:
            v_prev = _value_and_action(y_next, actor_w, actor_b, critic_w, critic_b, o)
        y, y_next = y_next, y
    for _ in range(4 * (c.n_steps - t - 1)):        # the unused steps' draws, discarded
        rng.standard_normal()
    if NO_CONTACT < hit < FIRST_OBSTACLE_ID:        # a target switched on: the camera's event
        _arm_touch_change(objects, camera, present, hit, chain, q_log[t], q, buffers.change)
    return t + 1, hit, Transition(y.copy(), v_prev, o.copy(), command.copy()), p_prev


def td_update(expert, step: Transition, reward: float, v_next: float, gamma: float,
              lr_critic: float, lr_actor: float) -> float:
    """``actor_critic.td_update``, compiled: the same weights bit for bit (no fused
    multiply-add here), a few us instead of 15. The agent's last step of each trial."""
    return _td_update(step.y, step.v, step.o, step.command, reward, v_next, gamma, lr_critic,
                      lr_actor, expert.actor_w, expert.actor_b, expert.critic_w, expert.critic_b)


@njit(cache=True)
def _td_update(y, v, o, command, reward, v_next, gamma, lr_critic, lr_actor, actor_w, actor_b,
               critic_w, critic_b):
    """The kernel of :func:`td_update`: ``actor_critic.td_update``'s operations in its order."""
    delta = td_error(reward, gamma, v_next, v)
    step_c = lr_critic * delta
    for i in range(y.shape[0]):
        critic_w[i] += step_c * y[i]
    critic_b[0] += step_c
    for j in range(actor_w.shape[0]):
        a = actor_step(lr_actor, delta, command[j], o[j])
        for i in range(y.shape[0]):
            actor_w[j, i] += a * y[i]
        actor_b[j] += a
    return delta
