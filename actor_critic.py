"""An expert's equations in plain numpy: the reference to read (section IV-B.6, Appendix).

| paper | code |
|---|---|
| y_i(s), the RBF features of the state (4 joint angles) | ``features(q, ...)``, ``y`` |
| u_i, b_V: the critic's weights; V(s) | ``critic_w``, ``critic_b``; ``critic_value`` |
| u^a_ji, b_j: the actor's weights; o_j | ``actor_w``, ``actor_b``; ``actor_output`` |
| n, sd, d, S = sd (1 - d) | ``noise``, ``Config.noise_sd``, ``Expert.noise_decrease``, ``noise_scale`` |
| o^n = clip(o + n, 0, 1) | ``command`` |
| V_{t-1}, V_t | ``Transition.v`` (the step's own state), ``v_next`` |
| delta, eta_c, eta_a, gamma_k | the value ``td_update`` returns, ``lr_critic``, ``lr_actor``, ``gamma`` |

Each expert is one actor-critic of one arm. Per time step of a trial (Algorithm 1 L22-L26):

    y      = features(q)                           5^4 Gaussian RBFs of the 4 joint angles
    V      = u . y + b_V                           the critic
    o      = logistic(u^a y + b)                   the actor: 4 joint-velocity commands in [0, 1]
    n     <- n + 0.08 (S N(0, 1) - n)              the exploration noise, an EMA of Gaussian draws,
    S      = sd (1 - d)                              whose scale shrinks as the success EMA d grows
    o^n    = clip(o + n, 0, 1)                     the command sent (Alg.1 L22)
    delta  = r_t + gamma V_t - V_{t-1}             TD(0), V_t = 0 at the trial's last step
    u     += eta_c delta y                         (Alg.1 L26; biases at the same rates)
    u^a_j += eta_a delta (o^n_j - o_j) o_j (1 - o_j) y

Why a module of its own: ``expert.py`` runs these equations compiled, with the TD update and
the next step's five 625-term sums fused into one pass over the features, those sums
reassociated into vector lanes and each multiply-add fused into one instruction
(docs/performance.md), which is what makes the protocol fast
and the equations hard to see. Here each is a few lines in the paper's symbols, and
``tests/test_actor_critic.py`` checks the compiled kernels against them on random inputs:
the updated weights to one rounding, values and outputs to 1e-12. The agent itself calls one
of them, once per trial: the noise scale S. The TD update of a trial's last transition, which
waits for goal matching to give its reward, runs compiled (``expert.td_update``, tested equal
to :func:`td_update`).

The noise starts at 0 in every trial; weights start at 0 (``expert.Expert``), so an
untrained actor outputs 0.5 everywhere: rest. :func:`run_steps` is the whole time-step loop
of one trial, these equations in the paper's order; ``expert._run_steps`` is the same loop
compiled, tested equal to it (tests/test_actor_critic.py: steps and contacts exactly,
weights to 1e-9 after six learning trials).
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

import kinematics as kin

# One time step as the TD update needs it: the features y of the state it started from, the
# critic's V there (V_{t-1}), the actor's output o and the command o^n that was sent.
Transition = namedtuple("Transition", "y v o command")


def features(q, centres, inv_two_sigma2) -> np.ndarray:
    """y: one Gaussian per node of the 5^4 grid, a product of one factor per joint d,
    exp(-(q_d - c_d)^2 / (2 sigma_d^2)); the last joint varies fastest."""
    a = np.exp(-(q[:, None] - centres) ** 2 * inv_two_sigma2[:, None])      # (4 joints, 5)
    return (a[0][:, None, None, None] * a[1][None, :, None, None]
            * a[2][None, None, :, None] * a[3][None, None, None, :]).ravel()


def critic_value(y, critic_w, critic_b) -> float:
    """V = u . y + b_V."""
    return float(critic_w @ y + critic_b[0])


def actor_output(y, actor_w, actor_b) -> np.ndarray:
    """o = logistic(u^a y + b), one output per joint."""
    return 1.0 / (1.0 + np.exp(-(actor_w @ y + actor_b)))


def noise_scale(noise_sd: float, d: float) -> float:
    """S = sd (1 - d): the standard deviation of the noise's Gaussian draws."""
    return noise_sd * (1.0 - d)


def filtered_noise(noise, draws, smoothing: float, scale: float) -> np.ndarray:
    """One step of the noise filter: n + smoothing (S draws - n), draws ~ N(0, 1) per joint."""
    return noise + smoothing * (scale * draws - noise)


def command(o, noise) -> np.ndarray:
    """o^n = clip(o + n, 0, 1): what the arm is sent."""
    return np.clip(o + noise, 0.0, 1.0)


def td_update(expert, step: Transition, reward: float, v_next: float, gamma: float,
              lr_critic: float, lr_actor: float) -> float:
    """One TD(0) step of critic and actor on the transition ``step`` (Alg.1 L26), in place on
    ``expert``'s weights; ``v_next`` is V_t, 0 at a trial's last step. Returns delta."""
    delta = reward + gamma * v_next - step.v
    expert.critic_w += lr_critic * delta * step.y
    expert.critic_b += lr_critic * delta
    actor_steps = lr_actor * delta * (step.command - step.o) * step.o * (1.0 - step.o)
    expert.actor_w += np.outer(actor_steps, step.y)
    expert.actor_b += actor_steps
    return delta


def run_steps(expert, rbf, scene, phi, q, constants, rng) -> tuple[int, int, Transition]:
    """Algorithm 1's time-step loop for one trial (L21-L26), learning on, in plain numpy.

    ``expert`` acts with its arm from the joint angles ``q``; ``rbf``: (centres,
    1 / (2 sigma^2)) of that arm; ``scene`` and ``phi``: the world and its 9 boxes;
    ``constants``: ``expert.StepConstants``; ``rng``: the run's Generator. Each step, in the
    paper's order: the noise and the command (L22); the action (L23): the commands as joint
    velocities, integrated within the limits, and the scoop's path tested for contact; the
    next state (L24) and, unless that step ended the trial, the TD update with r_t = 0 (L26).
    The last transition is returned unlearnt: its reward waits for goal matching (L25).

    A trial that ends early still draws its remaining steps' noise and throws it away, so
    every trial takes ``n_steps`` x 4 draws from the run's stream, and the draws of the next
    trial do not depend on where this one ended (what a change of the step loop must keep).

    Returns (steps taken, the object touched or -1, the last Transition).
    """
    c = constants
    arm = kin.ARMS[expert.arm]
    chain = kin.arm_chain(arm)
    scoop = kin.scoop_point(arm, q)
    y = features(q, *rbf)
    v, o = critic_value(y, expert.critic_w, expert.critic_b), actor_output(y, expert.actor_w,
                                                                           expert.actor_b)
    noise = np.zeros(4)
    for t in range(c.n_steps):                                        # Alg.1 L21
        noise = filtered_noise(noise, rng.standard_normal(4), c.noise_smoothing, c.noise_scale)
        sent = command(o, noise)                                      # Alg.1 L22
        q = np.clip(q + (2.0 * sent - 1.0) * c.max_speed * c.dt,       # Alg.1 L23
                    chain.lower, chain.upper)
        scoop, before = kin.scoop_point(arm, q), scoop
        touched = scene.contact(before, scoop, phi)
        step = Transition(y, v, o, sent)
        if touched != -1 or t == c.n_steps - 1:                       # the trial's end
            break
        y = features(q, *rbf)                                         # Alg.1 L24
        v_next = critic_value(y, expert.critic_w, expert.critic_b)
        td_update(expert, step, 0.0, v_next, c.gamma, c.lr_critic, c.lr_actor)  # Alg.1 L26
        v, o = (critic_value(y, expert.critic_w, expert.critic_b),
                actor_output(y, expert.actor_w, expert.actor_b))
    rng.standard_normal(4 * (c.n_steps - t - 1))                      # the unused draws
    return t + 1, touched, step
