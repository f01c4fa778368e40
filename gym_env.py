"""The reaching scene as a goal-conditioned Gymnasium environment: ``CGrail/ICubReach-v0``.

So that other agents (SAC with HER, PPO, other curricula) can be compared on the task of the
paper. It runs the very same world step as the C-GRAIL agent's loop
(``actor_critic.run_steps``: commands -> joint velocities -> integration within the limits
(``kinematics.integrate``) -> Pinocchio's FK -> swept contact (``Scene.contact``)) and the
same reward rule (``cgrail.trial_reward``).
Needs the optional extra: ``pip install -e '.[gym]'``.

- **Observation** (Dict): ``observation`` = the 4 joint angles of the arm in use followed by
  the 9 obstacle bits; ``achieved_goal`` = the scoop point (at a contact: the point where the
  scoop entered the object); ``desired_goal`` = the centre of the target of the episode.
- **Action**: Box(0, 1, (4,)): the experts' commands (0.5 = rest), for the arm of the episode.
- **Reward**: +1 touching the desired target, -1 touching an obstacle, -0.5 at the time-out,
  0 otherwise (also touching another target); ``compute_reward`` gives the same, vectorised,
  from (achieved_goal, desired_goal, info) as HER relabelling needs.
- **Start**: the arms at home; ``reset(options={"context": 9 bits, "goal": 0|1|2,
  "arm": "left"|"right"})``, each drawn from ``self.np_random`` when not given (the arm: one
  that can reach the goal).
- **Episode end**: terminated on any contact; truncated after 700 steps.
- ``render_mode="rgb_array"``: the 80x60 camera image in colour (touched target green).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import WrapperSpec
from gymnasium.utils import seeding

import kinematics as kin
from cgrail import Config, trial_reward
import checks as check
from scene import (FIRST_OBSTACLE_ID, N_OBSTACLES, N_TARGETS, NO_CONTACT, Scene, SceneConfig,
                   check_context)

ENV_ID = "CGrail/ICubReach-v0"
WORKSPACE = 1.0       # m, bound of the goal spaces (the scene fits in a 0.5 m cube)


class ICubReachEnv(gym.Env):
    """Reach one of the three spheres with one arm of the iCub, in one of 512 contexts."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / kin.DT))}

    def __init__(self, render_mode: str | None = None, scene_config: SceneConfig | None = None,
                 max_steps: int | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        if scene_config is not None and not isinstance(scene_config, SceneConfig):
            raise ValueError(f"scene_config must be a SceneConfig (SceneConfig.preset(name) for "
                             f"a named scene) or None, got {scene_config!r}")
        self.scene = Scene(scene_config)
        self.rewards = Config()                  # the paper's reward numbers
        self.max_steps = self.rewards.max_steps if max_steps is None else \
            int(check.whole("max_steps", max_steps))
        lower = np.minimum(*(kin.joint_limits(a)[0] for a in kin.ARMS))
        upper = np.maximum(*(kin.joint_limits(a)[1] for a in kin.ARMS))
        goal_box = spaces.Box(-WORKSPACE, WORKSPACE, (3,), dtype=np.float64)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(np.concatenate([lower, np.zeros(N_OBSTACLES)]),
                                      np.concatenate([upper, np.ones(N_OBSTACLES)]),
                                      dtype=np.float64),
            "achieved_goal": goal_box,
            "desired_goal": goal_box,
        })
        self.action_space = spaces.Box(0.0, 1.0, (4,), dtype=np.float32)
        self._p_prev = np.empty(3)
        self._achieved = np.empty(3)

    # -- Gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode; every input is checked (:func:`check_reset`) before anything is
        seeded, drawn or stored, so that a refused reset leaves the env as it was."""
        options = check_reset(seed, options)
        super().reset(seed=seed)
        goal = options.get("goal")
        if goal is None:
            goal = int(self.np_random.integers(N_TARGETS))
        arm = options.get("arm")
        if arm is None:
            arm = kin.ARMS[int(self.np_random.integers(2))]   # both reach every target (sealed scene)
        context = options.get("context")
        if context is None:
            context = self.scene.sample_context(self.np_random)
        self.context = context.copy()
        self.goal, self.arm = int(goal), arm
        self.limits = kin.joint_limits(arm)
        self.q = self.scene.home.copy()
        self._p_prev[:] = kin.scoop_point(arm, self.q)
        self._achieved[:] = self._p_prev
        self.t, self.touched = 0, NO_CONTACT
        return self._observation(), self._info()

    def step(self, action):
        """One control step. ``action``: 4 finite real commands (shape (4,), the action
        space's; strings and complex numbers refused, not cast); values outside [0, 1] are
        clipped to it, as the agent's loop clips its commands. After the episode's end,
        terminated or truncated alike, gymnasium's ResetNeeded until the next reset."""
        self._check_reset("step")
        if self.touched != NO_CONTACT or self.t >= self.max_steps:
            raise gym.error.ResetNeeded(
                "the episode has ended (" + ("terminated: a contact" if self.touched != NO_CONTACT
                                             else f"truncated after {self.max_steps} steps")
                + "); call reset() before step()")
        command = np.clip(check.real_array("action", action, self.action_space.shape,
                                           "4 commands in [0, 1], 0.5 = rest"), 0.0, 1.0)
        start = self._p_prev.copy()
        self.q = kin.euler_step(self.q, command, kin.MAX_JOINT_SPEED, kin.DT, *self.limits)
        scoop = kin.scoop_point(self.arm, self.q)
        hit = self.scene.first_contact(start, scoop, self.context)
        self._p_prev[:] = scoop
        self.t += 1
        self.touched = int(hit)
        self._achieved[:] = scoop if hit == NO_CONTACT else self._entry_point(start, scoop, hit)
        terminated = hit != NO_CONTACT
        truncated = not terminated and self.t >= self.max_steps
        info = self._info(timed_out=truncated)
        reward = self.compute_reward(self._achieved, self.scene.target_centres[self.goal], info)
        return self._observation(), reward, terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info):
        """Vectorised reward: +1 where the achieved goal lies on the desired target, else the
        paper's penalties read from ``info`` (-1 obstacle hit, -0.5 time-out), else 0.

        ``info`` is one step's info dict (goals of shape (3,)) or a sequence (array) of
        them, one per goal pair (goals of shape (N, 3)).
        """
        one = isinstance(info, dict)                  # one goal pair, or a batch of them
        achieved = check.array("achieved_goal", achieved_goal, (3,) if one else (None, 3),
                               "x, y, z" if one else "one x, y, z per info dict")
        desired = check.array("desired_goal", desired_goal, achieved.shape,
                              "as achieved_goal's")
        on_target = np.linalg.norm(achieved - desired, axis=-1) <= self.scene.target_radius + 1e-9
        infos = [info] if one else list(np.ravel(info))
        if len(infos) != on_target.size or not all(
                isinstance(i, dict) and {"touched", "timed_out"} <= set(i) for i in infos):
            raise ValueError(f"info must be one step's info dict (with 'touched' and "
                             f"'timed_out') per goal pair: {on_target.size} pair(s), got {info!r}")
        touched = np.array([i["touched"] for i in infos]).reshape(on_target.shape)
        timed_out = np.array([i["timed_out"] for i in infos]).reshape(on_target.shape)

        def one(hit_target, obj, late):
            if obj == NO_CONTACT and not late and not hit_target:
                return 0.0                      # a step inside the episode
            return trial_reward(self.rewards, int(obj), bool(hit_target))

        reward = np.vectorize(one, otypes=[float])(on_target, touched, timed_out)
        return reward if reward.ndim else float(reward)

    def render(self):
        """The camera image in colour (``render_mode="rgb_array"``), None without a render
        mode; gymnasium's ResetNeeded before the first reset."""
        self._check_reset("render")
        if self.render_mode != "rgb_array":
            return None
        on = np.zeros(N_TARGETS, dtype=bool)
        if 0 <= self.touched < N_TARGETS:
            on[self.touched] = True
        return self.scene.render(self.context, on,
                                 kin.both_arms_points(kin.ARMS.index(self.arm), self.q,
                                                      self.scene.home))

    # -- helpers --------------------------------------------------------------------------
    def _check_reset(self, call: str) -> None:
        """gymnasium's ResetNeeded for ``call`` before the first reset (an AttributeError
        from render before)."""
        if not hasattr(self, "q"):
            raise gym.error.ResetNeeded(f"call reset() before {call}()")

    def _observation(self):
        return {"observation": np.concatenate([self.q, self.context.astype(np.float64)]),
                "achieved_goal": self._achieved.copy(),
                "desired_goal": self.scene.target_centres[self.goal].copy()}

    def _info(self, timed_out: bool = False):
        hit = self.touched
        return {"touched": hit, "timed_out": bool(timed_out), "is_success": hit == self.goal,
                "obstacle": hit - FIRST_OBSTACLE_ID if hit >= FIRST_OBSTACLE_ID else -1,
                "arm": self.arm, "goal": self.goal, "steps": self.t}

    def _entry_point(self, p, q, hit):
        """Where the segment p -> q enters the touched object (bisection on the contact test)."""
        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if self.scene.contact(p, p + mid * (q - p), self.context) == hit:
                hi = mid
            else:
                lo = mid
        return p + hi * (q - p)


def check_reset(seed, options) -> dict:
    """``reset``'s inputs checked, without side effects: the options given, the context as
    its 9 bits (uint8). Raises ValueError naming the option, or gymnasium's own error for a
    seed it does not take (the same seeding call, on a Generator thrown away)."""
    if seed is not None:
        seeding.np_random(seed)
    if options is not None and not isinstance(options, dict):
        raise ValueError(f"options must be a dict (or None), got {options!r}")
    options = dict(options or {})
    unknown = set(options) - {"context", "goal", "arm"}
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; "
                         "use 'context', 'goal' and 'arm'")
    goal = options.get("goal")
    if goal is not None and (not isinstance(goal, (int, np.integer)) or isinstance(goal, bool)
                             or not 0 <= goal < N_TARGETS):
        raise ValueError(f"options['goal'] must be a target index 0, 1 or 2, got {goal!r}")
    if options.get("arm") is not None:
        kin.check_arm(options["arm"])
    if options.get("context") is not None:
        options["context"] = check_context(options["context"])
    return options


class CheckedReset(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The outermost wrapper of ``gym.make``'s env: it refuses a bad ``reset`` before
    gymnasium's passive checker sees it. That checker marks its first reset as done before
    calling the env's, so a refused first reset left it without the reset's data, and its
    first ``step`` then failed with a TypeError of its own, after a valid reset
    (docs/robustness.md)."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_reset(seed, options)
        return self.env.reset(seed=seed, options=options)


gym.register(id=ENV_ID, entry_point="gym_env:ICubReachEnv", max_episode_steps=None,
             additional_wrappers=(WrapperSpec("CheckedReset", "gym_env:CheckedReset", {}),))
