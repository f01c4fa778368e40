"""Compile numba's kernels into the project's cache, or load them if it holds them already.

``python tests/compile_kernels.py trial`` runs C-GRAIL's first trials on the compiled engine
(the step loop and the TD update); ``... world`` the flood fill of the reachability analysis
and the camera's kernels. tests/conftest.py runs both, side by side, before pytest-xdist
starts its workers: a fresh clone's cache is empty, and each worker and each run's
subprocess compiled the same kernels at once (about 80 s of CPU over the suite).
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import compiled  # noqa: E402
import kinematics as kin  # noqa: E402
from cgrail import Agent, Config  # noqa: E402
from compiled import world  # noqa: E402
from harness import reachability  # noqa: E402
from scene import N_OBSTACLES, N_TARGETS, Scene, SceneConfig  # noqa: E402


def trial_kernels():
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(0), engine=compiled.ENGINE)
    while not agent.known_goals or agent.trial < 50:     # a goal: the TD update runs too
        agent.run_trial()


def world_kernels():
    reachability.flood_fill(Scene(SceneConfig.preset("open")), "left",
                            np.zeros(N_OBSTACLES, np.uint8), stop_at=0)
    scene = Scene()
    arms = np.array(kin.both_arms_points(0, scene.home))
    everything = np.ones(N_OBSTACLES, np.uint8)
    world.render(scene, everything, np.zeros(N_TARGETS, bool), arms)
    world.touch_event(scene, everything, 0, arms, arms)
    world.arm_touch_event(scene, everything, 0, 0, scene.home, scene.home)


if __name__ == "__main__":
    {"trial": trial_kernels, "world": world_kernels}[sys.argv[1]]()
