"""An expert's equations in plain numpy: the reference to read (section IV-B.6, Appendix).

Each expert is one actor-critic of one arm. Per time step of a trial (Algorithm 1 L22-L26):

    y      = features(q)                           5^4 Gaussian RBFs of the 4 joint angles
    V      = u . y + b_V                           the critic
    o      = logistic(W y + b)                     the actor: 4 joint-velocity commands in [0, 1]
    n     <- n + 0.08 (S N(0, 1) - n)              the exploration noise, an EMA of Gaussian draws,
    S      = sd (1 - d)                              whose scale shrinks as the success EMA d grows
    o^n    = clip(o + n, 0, 1)                     the command sent (Alg.1 L22)
    delta  = r_t + gamma V_t - V_{t-1}             TD(0), V_t = 0 at the trial's last step
    u     += eta_c delta y                         (Alg.1 L26; biases at the same rates)
    W_j   += eta_a delta (o^n_j - o_j) o_j (1 - o_j) y

Why a module of its own: ``expert.py`` runs these equations compiled, with the TD update and
the next step's five 625-term sums fused into one pass over the features, those sums
reassociated into vector lanes and each multiply-add fused into one instruction
(docs/performance.md), which is what makes the protocol fast
and the equations hard to see. Here each is a few lines in the paper's symbols, and
``tests/test_actor_critic.py`` checks the compiled kernels against them on random inputs:
the updated weights to one rounding, values and outputs to 1e-12. The agent itself runs two of
them, once per trial: the noise scale S, and the TD update of the trial's last transition,
which waits for goal matching to give its reward.

The noise starts at 0 in every trial (``expert._run_steps``); weights start at 0
(``expert.Expert``), so an untrained actor outputs 0.5 everywhere: rest.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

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
    """o = logistic(W y + b), one output per joint."""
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
