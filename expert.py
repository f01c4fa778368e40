"""Actor-critic experts and the compiled time-step loop of Algorithm 1 (lines 21-26).

What is modelled (paper, section IV-B.6 "Experts" and the Appendix): each expert reads the 4
joint angles of its arm through Gaussian radial basis functions on a 5^4 grid, has a linear
critic ``V = u . y + b_V`` and a logistic actor ``o = sigmoid(W y + b)`` with 4 outputs, sends
``o^n = clip(o + n, 0, 1)`` with ``n`` filtered Gaussian noise of scale ``S = sd (1 - d)``, and
learns by TD(0). ``actor_critic.py`` writes these equations in plain numpy, and is the place to
read them; this module runs them fast, and the tests check it against that reference.

:func:`_run_steps` is the inner loop (act, integrate, observe, update) compiled with numba;
with ``NUMBA_DISABLE_JIT=1`` the very same source runs as plain Python (tests/test_step_loop.py
compares the two). All sums are written out (no BLAS calls). The compiled kernels trust their
inputs and are private (``_``); the agent's methods are the checked way in.

The 625-term passes of the critic and the actor are compiled with
``fastmath={"reassoc", "contract"}`` (:data:`SUMS`): summed in one running total they are
chains of 625 dependent additions, which bounded the whole loop; reassociated, the compiler
splits them into vector lanes (the five sums of a step: 0.73 -> 0.26 us); contracted, each
multiply-add (a weight's update, a term of a sum) is one fused instruction that rounds once
instead of twice, which halves the arithmetic of the TD pass, the loop's bound. The last bits
then differ from the plain equations': an updated weight by at most one rounding, values
and outputs by ~1e-15, and the per-trial logs are identical: the golden log test, and every
line of the reference protocol (docs/performance.md).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from actor_critic import Transition
from kinematics import STEP_KERNEL, _arm_points
from scene import FIRST_OBSTACLE_ID, NO_CONTACT, _arm_touch_change, _move_arm

N_JOINTS = 4
RBF_PER_DIM = 5          # per joint; _joint_factors writes the 5 factors out
SUMS = {"reassoc", "contract"}   # fastmath flags of the 625-term passes (module docstring)
N_FEATURES = RBF_PER_DIM ** N_JOINTS   # 625

# The step loop's inputs as named bundles (numba compiles namedtuples of arrays and numbers).
# One expert: its RBF grid and its weights (updated in place).
ExpertArrays = namedtuple("ExpertArrays", "rbf_centres inv_two_sigma2 actor_w actor_b critic_w critic_b")
# One trial's numbers: its length, the noise's scale S = sd (1 - d) and smoothing, the arm's
# speed, TD(0)'s rates, learning on/off.
StepConstants = namedtuple("StepConstants", "n_steps noise_scale noise_smoothing max_speed dt "
                                            "gamma lr_critic lr_actor learn")
# Scratch and output arrays: features, actor output, command; the postures and commands logged,
# and the camera's change map of a touched target (60 x 80 booleans).
StepBuffers = namedtuple("StepBuffers", "y o command q_log command_log change")


def rbf_grid(lower: np.ndarray, upper: np.ndarray, per_dim: int = RBF_PER_DIM):
    """Centres (4, per_dim) spanning each joint's range, and 1 / (2 sigma_d^2) per joint.

    sigma_d is set so that an input midway between two neighbouring centres activates both
    at 0.5 along that dimension: exp(-(h/2)^2 / (2 sigma^2)) = 0.5 (Appendix, eq. RBF).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    centres = np.linspace(lower, upper, per_dim, axis=1)
    spacing = (upper - lower) / (per_dim - 1)
    inv_two_sigma2 = np.log(2.0) / (0.5 * spacing) ** 2
    return centres, inv_two_sigma2


class Expert:
    """One actor-critic expert: the policy pi_{g, phi_g} of one arm (weights start at 0)."""

    def __init__(self, arm: int, expert_id: int):
        self.arm = arm
        self.expert_id = expert_id
        self.actor_w = np.zeros((N_JOINTS, N_FEATURES))
        self.actor_b = np.zeros(N_JOINTS)
        self.critic_w = np.zeros(N_FEATURES)
        self.critic_b = np.zeros(1)
        self.noise_decrease = 0.0     # d: EMA of the expert's success per trial

    def copy_policy_from(self, source: "Expert", with_noise: bool = False) -> None:
        """Transfer: the source's actor and critic become this expert's (and its noise
        state d only ``with_noise``, as when a new context starts from its parent's)."""
        self.actor_w[:] = source.actor_w
        self.actor_b[:] = source.actor_b
        self.critic_w[:] = source.critic_w
        self.critic_b[:] = source.critic_b
        if with_noise:
            self.noise_decrease = source.noise_decrease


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

    ``chain``: the acting arm (``kinematics.ChainArrays``); ``objects``, ``camera`` and
    ``present``: the scene (``scene.ObjectArrays``, the acting arm's ``scene.CameraArrays``)
    and the context's 9 bits; ``expert``: :data:`ExpertArrays`
    (its weights are learnt in place); ``constants``: :data:`StepConstants`; ``rng``: the
    run's Generator; ``buffers``: :data:`StepBuffers`.

    Runs every step until the scoop touches an object or the time is up. Each step that
    does not end the trial is learnt from at once (reward 0). The last step's transition is
    returned, not learnt: its reward needs goal matching, which the caller does. If the last
    step touched a target, the camera's change map of that step is written to
    ``buffers.change`` (``scene.Scene.arm_touch_event``, the same kernel): the event that
    goal matching reads (Alg.1 L25), computed here to spare a second call a trial.
    ``q`` ends at the final posture; ``q_log[t]`` is the posture after t steps,
    ``command_log[t]`` the command of step t + 1. The noise starts from 0.

    The noise's Gaussian draws come from ``rng`` (numba draws exactly as NumPy does), 4 per
    step; a trial that ends early still draws its remaining steps' (and discards them), so
    every trial takes n_steps x 4 draws and the run's random stream does not depend on
    where trials end.

    Returns (steps taken, id of the object touched or -1, the last step's
    ``actor_critic.Transition``).

    Compiled and unchecked (a wrong shape reads or writes past an array): ``Agent.act``
    builds every input.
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
    _arm_points(chain.rotations, chain.translations, chain.axes, chain.tip, q, points)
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
    return t + 1, hit, Transition(y.copy(), v_prev, o.copy(), command.copy())


# ---------------------------------------------------------------------------------------
# Once-a-trial arithmetic of the agent, here with the other code kept fast: each helper is
# the plain numpy expression it names, the same numbers bit for bit but the softmax's last bits
# (its docstring says why no draw depends on them; tests/test_components.py)
# ---------------------------------------------------------------------------------------

def numpy_sum(values: list) -> float:
    """``float(np.add.reduce(values))`` of a list of floats, bit for bit, in Python floats:
    numpy's pairwise order (left to right below 8 values; eight running sums, added in pairs,
    then the rest, up to 128 values), numpy itself beyond that (tests/test_components.py)."""
    n = len(values)
    if n < 8:
        total = 0.0
        for x in values:
            total += x
        return total
    if n > 128:
        return float(np.add.reduce(np.asarray(values, dtype=float)))
    r0, r1, r2, r3, r4, r5, r6, r7 = values[:8]
    whole = n - n % 8
    for i in range(8, whole, 8):
        r0 += values[i]
        r1 += values[i + 1]
        r2 += values[i + 2]
        r3 += values[i + 3]
        r4 += values[i + 4]
        r5 += values[i + 5]
        r6 += values[i + 6]
        r7 += values[i + 7]
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(whole, n):
        total += values[i]
    return total


def softmax(values, tau: float) -> list[float]:
    """Softmax of values / tau, computed stably (the max subtracted: tau = 0.01 overflows
    exp), as a list: ``e = exp(z - max z); e / sum e`` for ``z = values / tau``, in Python
    floats, the sum in numpy's order. math.exp (the C library's) differs from numpy's
    vectorised exponential in the last bit of about one value in twenty; the selectors only
    compare these numbers with a uniform draw and none is logged, so a draw changes only if
    the uniform falls within about 1e-16 of a boundary (tests/test_components.py; no log
    changed: docs/performance.md). Without numpy's three calls, 3-4 us less a trial."""
    if isinstance(values, np.ndarray):
        values = values.tolist()        # Python floats: numpy's scalars divide slower
    z = [v / tau for v in values]
    top = max(z)
    e = [math.exp(x - top) for x in z]
    total = numpy_sum(e)
    return [x / total for x in e]


def draw_index(rng: np.random.Generator, p: list[float]) -> int:
    """The index ``rng.choice(len(p), p=p)`` draws, drawn as it draws it: one uniform
    through the cumulative sum, so the same index and the same random stream (tested in
    tests/test_components.py). Without Generator.choice's argument checks, which take
    about 25 us: two draws per trial would add 4-8% to the protocol's time. The cumulative
    sum of a few probabilities is summed in Python floats, in numpy's order (left to right),
    and the count of its normalised values <= u (``searchsorted(u, side="right")``) is the
    index of the first one above u, as they never decrease."""
    total = 0.0
    for x in p:
        total += x
    u = rng.random()
    cumulative, index = 0.0, 0
    for x in p:
        cumulative += x
        if cumulative / total > u:
            break
        index += 1
    return index


def mean(values: list) -> float:
    """``float(np.mean(values))`` of a list of floats, bit for bit: :func:`numpy_sum` and the
    division. 0.7 us for Delta C's 20 values instead of 1.5 (np.mean's reduction without its
    wrapper), twice a trial."""
    return numpy_sum(values) / len(values)


def td_update(expert: Expert, step: Transition, reward: float, v_next: float, gamma: float,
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
