"""The compiled engine: what ``Agent(..., engine=compiled.ENGINE)`` runs in place of the
plain model's hot paths, behind ``cgrail.Engine``'s three fields.

- ``run_steps``: ``actor_critic.run_steps``, the time-step loop of a trial, compiled
  (``compiled/step_loop.py``), learning on or off;
- ``td_update``: ``actor_critic.td_update`` compiled, the same weights bit for bit (the
  last step's update, once goal matching has given its reward);
- ``softmax_draw``: ``cgrail.softmax_draw`` in Python floats, without numpy's calls and
  ``Generator.choice``'s argument checks (about 25 us): the same index from the same uniform;
- ``mean``: ``cgrail.mean`` (``np.mean``) bit for bit in Python floats, numpy's pairwise order
  written out: 0.7 us for a window of 20 instead of 5-15 (``np.mean`` converts the list first),
  twice a trial.

tests/test_engines.py holds the two engines equal, per-trial log for log, for every system.
"""
from __future__ import annotations

import math

import numpy as np

from actor_critic import N_FEATURES, Attempt, Transition
from cgrail import Engine
from compiled.chain import chain_arrays
from compiled.step_loop import ExpertArrays, StepBuffers, _run_steps, _td_update
from compiled.world import world_of
from scene import FIRST_OBSTACLE_ID, IMAGE_HEIGHT, IMAGE_WIDTH, NO_CONTACT

CHAINS = [chain_arrays(arm) for arm in range(2)]
_BUFFERS: dict[int, StepBuffers] = {}


def step_buffers(n_steps: int) -> StepBuffers:
    """Scratch arrays of the step loop (features, output, command, postures, the camera's
    change map), made once per trial length and reused: the Attempt gets copies."""
    buffers = _BUFFERS.get(n_steps)
    if buffers is None:
        buffers = _BUFFERS[n_steps] = StepBuffers(
            np.empty(N_FEATURES), np.empty(4), np.empty(4), np.empty((n_steps + 1, 4)),
            np.empty((n_steps, 4)), np.empty((IMAGE_HEIGHT, IMAGE_WIDTH), dtype=bool))
    return buffers


def run_steps(expert, rbf, scene, phi, q, constants, rng) -> Attempt:
    """``actor_critic.run_steps``, compiled: the same arguments, the same Attempt (``q`` is
    moved to the final posture in place)."""
    b = step_buffers(constants.n_steps)
    world = world_of(scene)
    weights = ExpertArrays(rbf[0], rbf[1], expert.actor_w, expert.actor_b, expert.critic_w,
                           expert.critic_b)
    steps, touched, last_step, scoop = _run_steps(q, CHAINS[expert.arm], world.objects,
                                                  world.cameras[expert.arm], phi, weights,
                                                  constants, rng, b)
    target = NO_CONTACT < touched < FIRST_OBSTACLE_ID
    return Attempt(arm=expert.arm, steps=steps, touched=touched,
                   q_trajectory=b.q_log[:steps + 1].copy(), commands=b.command_log[:steps].copy(),
                   last_step=last_step, change=b.change.copy() if target else None, scoop=scoop)


def td_update(expert, step: Transition, reward: float, v_next: float, gamma: float,
              lr_critic: float, lr_actor: float) -> float:
    """``actor_critic.td_update``, compiled: the same weights bit for bit (no fused
    multiply-add here), a few us instead of 15."""
    return _td_update(step.y, step.v, step.o, step.command, reward, v_next, gamma, lr_critic,
                      lr_actor, expert.actor_w, expert.actor_b, expert.critic_w, expert.critic_b)


def softmax(values, tau: float) -> list[float]:
    """``cgrail.stable_softmax`` in Python floats: ``e = exp(z - max z); e / sum e`` for
    ``z = values / tau`` (``(values - max) / tau`` where that overflows). Unchecked: the
    agent's values are finite and its temperatures checked by Config. math.exp (the C
    library's) differs from numpy's vectorised exponential in the last bit of about one value
    in twenty; these numbers are only compared with a uniform draw and none is logged, so a
    draw changes only if the uniform falls within about 1e-16 of a boundary
    (tests/test_engines.py: no log differs)."""
    if isinstance(values, np.ndarray):
        values = values.tolist()        # Python floats: numpy's scalars divide slower
    z = [v / tau for v in values]
    top = max(z)
    if math.isinf(top):                  # v / tau overflowed: cgrail.stable_softmax's limit
        largest = max(values)
        top, z = 0.0, [(v - largest) / tau for v in values]
    e = [math.exp(x - top) for x in z]
    total = 0.0
    for x in e:                          # left to right, as numpy sums fewer than 8 values
        total += x
    return [x / total for x in e]


def draw_index(rng: np.random.Generator, p: list[float]) -> int:
    """The index ``rng.choice(len(p), p=p)`` draws, drawn as it draws it: one uniform through
    the cumulative sum normalised by its last value (``searchsorted(u, side="right")``: the
    first cumulative value above u, as they never decrease), so the same index and the same
    random stream (tests/test_compiled.py)."""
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


def softmax_draw(rng: np.random.Generator, values, tau: float) -> int:
    """``cgrail.softmax_draw``: an index drawn with probabilities softmax(values / tau)."""
    return draw_index(rng, softmax(values, tau))


def numpy_sum(values: list) -> float:
    """``float(np.add.reduce(values))`` of a list of floats, bit for bit, in Python floats:
    numpy's pairwise order (left to right below 8 values; eight running sums, added in pairs,
    then the rest, up to 128 values), numpy itself beyond that (tests/test_compiled.py)."""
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


def mean(values: list) -> float:
    """``cgrail.mean``, ``float(np.mean(values))``, bit for bit: :func:`numpy_sum` and the
    division."""
    return numpy_sum(values) / len(values)


ENGINE = Engine("compiled", run_steps, td_update, softmax_draw, mean)
