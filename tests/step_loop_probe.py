"""Run a few learning trials of one expert and save trajectories and weights (npz).

Used by test_step_loop.py twice: jitted, and with NUMBA_DISABLE_JIT=1 (plain Python).
"""
import sys

import numpy as np

import compiled
from cgrail import Agent, Config
from actor_critic import Expert


def probe(out_path, n_trials=3, max_steps=120):
    agent = Agent(Config(max_steps=max_steps), np.random.default_rng(11), engine=compiled.ENGINE)
    phi = np.array([0, 1, 0, 0, 0, 0, 0, 1, 0], dtype=np.uint8)
    arrays = {}
    for arm in range(2):
        expert = Expert(arm, arm)
        for trial in range(n_trials):
            attempt = agent.act(expert, phi, learn=True)
            agent.learn_last_step(expert, attempt, 0, learn=True)
            arrays[f"q_{arm}_{trial}"] = attempt.q_trajectory
            arrays[f"end_{arm}_{trial}"] = np.array([attempt.steps, attempt.touched, attempt.last_step.v])
        arrays[f"actor_w_{arm}"] = expert.actor_w
        arrays[f"actor_b_{arm}"] = expert.actor_b
        arrays[f"critic_w_{arm}"] = expert.critic_w
        arrays[f"critic_b_{arm}"] = expert.critic_b
    np.savez(out_path, **arrays)


if __name__ == "__main__":
    probe(sys.argv[1])
