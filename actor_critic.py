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

The noise starts at 0 in every trial; weights start at 0 (:class:`Expert`), so an untrained
actor outputs 0.5 everywhere: rest. :func:`run_steps` is the whole time-step loop of one
trial (Alg.1 L21-L26), these equations in the paper's order, learning on or off (a transfer
trial's borrowed expert and a held-out trial act without learning). The compiled engine
(``compiled/``) runs the same loop fast; tests/test_engines.py holds the two equal.
"""
from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numpy as np

import kinematics as kin
from scene import FIRST_OBSTACLE_ID, NO_CONTACT, Scene

RBF_PER_DIM = 5                          # Gaussians per joint (Appendix)
N_FEATURES = RBF_PER_DIM ** kin.N_JOINTS  # 625 RBF features

# One time step as the TD update needs it: the features y of the state it started from, the
# critic's V there (V_{t-1}), the actor's output o and the command o^n that was sent.
Transition = namedtuple("Transition", "y v o command")
# One trial's numbers: its length T, the noise's scale S = sd (1 - d) and smoothing, the arm's
# speed and time step, TD(0)'s gamma and rates, and whether the expert learns.
StepConstants = namedtuple("StepConstants", "n_steps noise_scale noise_smoothing max_speed dt "
                                            "gamma lr_critic lr_actor learn")


class Expert:
    """One actor-critic expert: the policy pi_{g, phi_g} of one arm (weights start at 0)."""

    def __init__(self, arm: int, expert_id: int):
        self.arm = arm                # 0 left, 1 right
        self.expert_id = expert_id
        self.actor_w = np.zeros((kin.N_JOINTS, N_FEATURES))   # u^a
        self.actor_b = np.zeros(kin.N_JOINTS)                 # b
        self.critic_w = np.zeros(N_FEATURES)                  # u
        self.critic_b = np.zeros(1)                           # b_V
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


@dataclass
class Attempt:
    """What the time-step loop hands back: how the trial ended, what the camera saw change
    at its last step, and its last transition."""
    arm: int
    steps: int
    touched: int              # object id (Scene.contact), NO_CONTACT at time-out
    q_trajectory: np.ndarray  # (steps + 1, 4) postures of the acting arm
    commands: np.ndarray      # (steps, 4) the commands o^n sent
    last_step: Transition     # the final transition, learnt once goal matching gives its reward
    change: np.ndarray | None  # (60, 80) the camera's change map of the last step if it
                               # touched a target (None otherwise: nothing switched on)
    scoop: np.ndarray         # (3,) the scoop point at the end: where a hit obstacle was met

    def label(self, gm: int) -> str:
        """The outcome as the log prints it: "goal", "target:<k>", "obstacle:<k>", "timeout"."""
        if gm:
            return "goal"
        if self.touched == NO_CONTACT:
            return "timeout"
        if self.touched >= FIRST_OBSTACLE_ID:
            return f"obstacle:{self.touched - FIRST_OBSTACLE_ID}"
        return f"target:{self.touched}"


def rbf_grid(lower, upper, per_dim: int = RBF_PER_DIM):
    """Centres (4, per_dim) spanning each joint's range, and 1 / (2 sigma_d^2) per joint.

    sigma_d is set so that an input midway between two neighbouring centres activates both
    at 0.5 along that dimension: exp(-(h/2)^2 / (2 sigma^2)) = 0.5 (Appendix, eq. RBF).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    centres = np.linspace(lower, upper, per_dim, axis=1)
    spacing = (upper - lower) / (per_dim - 1)
    inv_two_sigma2 = np.log(2.0) / (0.5 * spacing) ** 2
    return centres, inv_two_sigma2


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
    return np.minimum(np.maximum(o + noise, 0.0), 1.0)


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


def run_steps(expert: Expert, rbf, scene: Scene, phi, q, constants: StepConstants,
              rng: np.random.Generator) -> Attempt:
    """Algorithm 1's time-step loop for one trial (L21-L26), in plain numpy.

    ``expert`` acts with its arm from the joint angles ``q``; ``rbf``: (centres,
    1 / (2 sigma^2)) of that arm; ``scene`` and ``phi``: the world and its 9 boxes;
    ``constants``: the trial's numbers (learning on or off); ``rng``: the run's Generator.
    Each step, in the paper's order: the noise and the command (L22); the action (L23): the
    commands as joint velocities, integrated within the limits, and the scoop's path tested
    for contact; the next state (L24) and, unless that step ended the trial, the TD update
    with r_t = 0 (L26). The last transition is returned unlearnt: its reward waits for goal
    matching (L25), which reads the camera's change at the last step (L24: a target touched
    switches on; nothing else changes but the arm).

    A trial that ends early still draws its remaining steps' noise and throws it away, so
    every trial takes ``n_steps`` x 4 draws from the run's stream, and the draws of the next
    trial do not depend on where this one ended (what a change of the step loop must keep).
    """
    c = constants
    arm = kin.ARMS[expert.arm]
    lower, upper = kin.joint_limits(arm)
    postures, commands = [q], []
    scoop = kin.scoop_point(arm, q)
    y = features(q, *rbf)
    v, o = critic_value(y, expert.critic_w, expert.critic_b), actor_output(y, expert.actor_w,
                                                                           expert.actor_b)
    noise = np.zeros(kin.N_JOINTS)
    for t in range(c.n_steps):                                        # Alg.1 L8, L21
        noise = filtered_noise(noise, rng.standard_normal(4), c.noise_smoothing, c.noise_scale)
        sent = command(o, noise)                                      # Alg.1 L22
        q = kin.euler_step(q, sent, c.max_speed, c.dt, lower, upper)  # Alg.1 L23
        scoop, before = kin.scoop_point(arm, q), scoop
        touched = scene.first_contact(before, scoop, phi)             # Alg.1 L23: the world
        postures.append(q)
        commands.append(sent)
        step = Transition(y, v, o, sent)
        if touched != NO_CONTACT or t == c.n_steps - 1:               # Alg.1 L21: the end
            break
        y = features(q, *rbf)                                         # Alg.1 L24
        if c.learn:
            v_next = critic_value(y, expert.critic_w, expert.critic_b)
            td_update(expert, step, 0.0, v_next, c.gamma, c.lr_critic, c.lr_actor)  # Alg.1 L26
        v, o = (critic_value(y, expert.critic_w, expert.critic_b),
                actor_output(y, expert.actor_w, expert.actor_b))
    rng.standard_normal(4 * (c.n_steps - t - 1))                      # the unused draws
    change = (scene.arm_touch_event(phi, touched, expert.arm, postures[-2], postures[-1])
              if NO_CONTACT < touched < FIRST_OBSTACLE_ID else None)  # Alg.1 L24: the camera
    return Attempt(arm=expert.arm, steps=t + 1, touched=touched, q_trajectory=np.array(postures),
                   commands=np.array(commands), last_step=step, change=change, scoop=scoop)
