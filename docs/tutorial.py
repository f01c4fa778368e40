# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # C-GRAIL in pictures: a tutorial
#
# <img src="replay_comparison.png" width="480" alt="the simulated iCub reaching for its three
# target spheres and their boxes (the meshcat replay of the Bandit and C-GRAIL in the same
# contexts)">
#
# A simulated iCub with two 4-DoF arms learns, on its own, to touch three spheres. It
# discovers each sphere as a goal when a touch lights it, chooses which goal to practise by
# how fast its competence there is changing, and learns one actor-critic expert per goal.
# The boxes around each sphere are the contexts: **what C-GRAIL adds over the Bandit** (one
# expert per goal, whatever the boxes) is to notice when a box made a competent skill fail
# and learn a new expert for that goal and context, and to start such experts from the
# goal's competent ones (transfer), so that it masters every context a blind skill cannot.
#
# Watch it: [Bandit vs C-GRAIL in the same contexts](../results/sealed/replay-bandit-vs-c_grail-seed0.html)
# and [one agent at 1,000, 5,000 and 50,000 trials, with goal 2's first split](../results/sealed/replay-c_grail-seed0-at1000-5000-50000-split2.html)
# ([screenshot](replay_stages.png)).
#
# The whole agent, as a three-line program (`cgrail.py`, Algorithm 1 of the paper):

# %%
import tutorial_helpers   # this repository's modules first on the path (docs/tutorial_helpers.py)

from cgrail import Agent, Config
import compiled, numpy as np
agent = Agent(Config.preset("c_grail"), np.random.default_rng(0),   # the main scene, run by
              engine=compiled.ENGINE)    # the compiled engine (cgrail.PLAIN: the model as it reads)
records = [agent.run_trial() for _ in range(2_000)]                 # one TrialRecord each

print(f"{len(agent.known_goals)} goals discovered; the last 500 trials reached their goal "
      f"{np.mean([r.gm for r in records[-500:]]):.0%} of the time")

# %% [markdown]
# An afternoon with the paper beside you: Santucci, Montella, da Silva, Baldassarre,
# *Autonomous learning of multiple, context-dependent tasks*. Every section names the lines of
# the paper's **Algorithm 1** it shows ("Alg.1 L25") and the code that implements them
# (`module.function`).
#
# **What is computed here, and what is read.** Sections 1-8, the quick comparison of
# section 9 and the exercises compute every number they print, in this run, from seed 0.
# Three things are read from committed files instead, and say so where they are printed:
# the full protocol's numbers (4 systems x 10 seeds x 50,000 trials: the lines and the
# figure marked "full protocol" in sections 7, 8 and 9, from `results/sealed/summary.json`
# and `measures.json`), the same protocol of C-GRAIL with our three additions off (sections
# 7-9, from `results/sealed-paper-text`), and the few numbers the prose quotes from
# `docs/experiments.md` and the README. The tutorial checks that those files are there
# before it starts.
#
# **Run it.** As a script: `python docs/tutorial.py`. As a notebook:
# `jupytext --to ipynb docs/tutorial.py`, then open `docs/tutorial.ipynb`.
# **Render it** (this file executed as a notebook into `docs/tutorial.md`, the figures into
# `docs/tutorial_files/`): `python docs/render_tutorial.py` (jupytext, nbclient, nbconvert;
# `pip install -e '.[test]'` installs them).
# The figures go to the folder named by the environment variable `TUTORIAL_FIGURES`;
# without it, to a new temporary folder (named at the end), so that running the tutorial
# never rewrites the committed `docs/tutorial_files/` (only `docs/render_tutorial.py`
# does). The small helpers that save and show them, and run the agent's trials keeping
# the arm's path, are in `docs/tutorial_helpers.py`.
#
# | section | Algorithm 1 | code |
# |---|---|---|
# | 1. the scene and the camera | L10 | `scene.Scene`, `Scene.render`, `Scene.sample_context` |
# | 2. one untrained trial | L6-L8, L21-L24 | `Agent.run_trial`, `Agent.act`, `actor_critic.run_steps` (compiled: `compiled/step_loop.py`) |
# | 3. goal discovery | L1-L4, L25 | `cgrail.normalised_event`, `is_new_goal`, `Agent.discover_goal`, `GM` |
# | 4. one expert, one goal | L21-L26 | `actor_critic.td_update`, `actor_critic.run_steps`, `compiled.step_loop._td_update_and_act` |
# | 5. competence and the goal selector | L5, L19-L20, L33-L35 (L35 departs); the Appendix's equations (9), (8), (7) | `cgrail.chi`, `competence_improvement`, `softmax` |
# | 6. the smart context detector | L27-L31 | `Agent.smart_context_detector`, `Scene.image_distance` |
# | 7. a split and the parent copy | L11-L15 (the copy: ours) | `Agent.new_context`, `cgrail.parent_context` |
# | 8. transfer | L16-L17, moved (IV-B.7) | `Agent.transfer_source`, `Agent.transfer` |
# | 9. the four systems | | `cgrail.PRESETS`, `results/sealed/summary.json`, `results/sealed-paper-text` |
# | 10. exercises | | |


# %%
import copy
import json
import math
import os
import time
from pathlib import Path

import numpy as np
from tutorial_helpers import (COMMITTED_MEASURES, COMMITTED_SUMMARY, FIG_DIR, PAPER_TEXT_MEASURES,
                              PAPER_TEXT_SUMMARY, ROOT, as_run, bits, context_in_words,
                              goal_label, performance_panel, phi_of, plt,
                              run_trials, show, show_file)

import actor_critic as ac
from harness import analysis
import cgrail
from harness import experiment as ex
from compiled import step_loop as ek
from actor_critic import Expert
import kinematics as kin
from harness import plots
from cgrail import (CM, GM, SYSTEM_TITLES, SYSTEMS, Agent, Config, image_centroid,
                    is_new_goal, normalised_event, softmax)
from scene import N_OBSTACLES, SIDES, TARGET_NAMES, Scene, SceneConfig, change_map

SEED = 0             # one seeded Generator per run (docs/design.md, "Determinism")
TRIALS = 3000        # the main C-GRAIL run (sections 5-8) and each quick run (9, 10)
ENGINE = compiled.ENGINE   # what runs the agents below; cgrail.PLAIN (an Agent's default)
                           # runs the model as it reads, the same numbers
                           # (tests/test_engines.py), ~100x slower: TUTORIAL_ENGINE=plain
if os.environ.get("TUTORIAL_ENGINE") == "plain":
    ENGINE = cgrail.PLAIN
STARTED = time.perf_counter()
# Read, not computed: the committed full protocol (sections 7-9; docs/results.md)
summary = json.loads((ROOT / COMMITTED_SUMMARY).read_text())
measures = json.loads((ROOT / COMMITTED_MEASURES).read_text())           # from its logs
paper_text = json.loads((ROOT / PAPER_TEXT_SUMMARY).read_text())         # our additions off
paper_text_measures = json.loads((ROOT / PAPER_TEXT_MEASURES).read_text())


# %% [markdown]
# ## 1. The scene and the camera (Alg.1 L10)
#
# The main scene, `sealed` (`SceneConfig()`, docs/scenes.md): three target spheres (left,
# centre, right; the paper's goal 1 is the left one) and nine boxes, three per target. At the
# start of each trial every box is present with probability p, independently: the 9
# presence bits are the **contextual features phi** (Alg.1 L10, `Scene.sample_context`).
# Bit k is the box `3 * target + side`, side 0/1/2 named left/middle/right (`scene.SIDES`).
# The names are the code's, not places you can read off the image: in the sealed scene
# each box covers a part of its target that an arm reaches (`scene.SEALED_LEFT_BOXES`,
# docs/scenes.md). A side target is reached on its far side (away from the robot) by the
# arm of its own side, and on its inner side (towards the robot and the midline) by the
# other arm, across the body. So the left target's *left* box (bit 0) is the outer strip of
# its far side, its *middle* box (bit 1) the inner part of its far side, its *right* box
# (bit 2) its inner side; the right target mirrors it (bit 8 its far side's outer strip, 7
# the far side's inner part, 6 its inner side). The centre target's left, middle and right
# boxes (bits 3-5) cover, from left to right as the robot sees them, the part only the left
# arm reaches, the band both arms reach and the part only the right arm reaches. Figure 02
# below labels each box with its bit; "left box", "middle box", "right box" below always
# mean these boxes of the goal's own target.
# The camera (`Scene.render`) is a top-down 80x60 image, the front at the top; the arms
# are drawn blue. The 3-D view and the all-boxes camera frame come from
# `plots.scene_figures`.

# %%
scene = Scene()                       # SceneConfig() is the main scene, "sealed"
sc = scene.config
print(f"targets (m): {np.round(scene.target_centres, 3).tolist()}, radius {sc.target_radius} m")
print(f"boxes: {N_OBSTACLES}, each present with p = {sc.obstacle_prob}; "
      f"contexts: 2^{N_OBSTACLES} = {2 ** N_OBSTACLES}")
for path, name in zip(plots.scene_figures(str(FIG_DIR), scene, "sealed"),
                      ("01_scene_camera.png", "01_scene_3d.png")):
    os.replace(path, FIG_DIR / name)
    show_file(FIG_DIR / name)

# %% [markdown]
# Which bit is which box, and one context drawn as a trial draws it (the run's Generator).

# %%
# Where each box is in the sealed scene (scene.py's SEALED_*_BOXES, docs/scenes.md)
BOX_PLACES = ("far side, outer strip", "far side, inner part", "inner side",      # left target
              "the left arm's part", "the band both arms reach", "the right arm's part",
              "inner side", "far side, inner part", "far side, outer strip")     # right target


def box_name(k):
    """Box k in words: "box 0 (the left target's left box: far side, outer strip)"."""
    return f"box {k} (the {TARGET_NAMES[k // 3]} target's {SIDES[k % 3]} box: {BOX_PLACES[k]})"


rng = np.random.default_rng(SEED)
phi = scene.sample_context(rng)
print("bit  box                    where, in the sealed scene      present in this phi")
for k in range(N_OBSTACLES):
    print(f"{k:>3}  {TARGET_NAMES[k // 3]:>6} target, {SIDES[k % 3]:<6}   {BOX_PLACES[k]:<30}  {phi[k]}")
print("phi =", cgrail.bits_to_str(phi))

home = kin.both_arms_points(0, kin.HOME_ANGLES)      # both arms at home
fig, axes = plt.subplots(1, 2, figsize=(10, 4))
axes[0].imshow(scene.render(np.ones(N_OBSTACLES, np.uint8), [False] * 3, home))
for k in range(N_OBSTACLES):                         # label each box at its centre
    row, col = scene.image_position(0.5 * (scene.box_lo[k] + scene.box_hi[k]))
    axes[0].text(col, row, str(k), color="white", fontsize=9, ha="center", va="center",
                 weight="bold")
axes[0].set_title("all 9 boxes, labelled with their bit k")
axes[1].imshow(scene.render(phi, [False] * 3, home))
axes[1].set_title(f"the drawn context phi = {cgrail.bits_to_str(phi)}")
for ax in axes:
    ax.set_xlabel("column (+y, robot's right)")
    ax.set_ylabel("row (front at the top)")
fig.tight_layout()
show(fig, "02_phi_bits.png")

# %% [markdown]
# ## 2. One untrained trial (Alg.1 L6-L8, L21-L24)
#
# A new agent knows no goal (Alg.1 L1: `known_goals = {}`), so `Agent.run_trial` makes an
# *exploration* trial: a random arm's untrained expert moves, driven only by its filtered
# noise (`Agent.exploration_trial`). The arms start at home (L7); the agent's engine runs
# the time-step loop, up to T = `Config.max_steps` steps (L8, L21): command (L22),
# integrate (L23), observe (L24), until the scoop touches an object or time is up. An
# `Agent` runs the plain model by default (`cgrail.PLAIN`: `actor_critic.run_steps`, as it
# reads); the tutorial's agents are given `ENGINE = compiled.ENGINE`, the same loop
# compiled (`compiled/step_loop.py`), for speed.

# %%
explorer = Agent(Config.preset("c_grail"), np.random.default_rng(SEED), scene, ENGINE)
(first_record,), kept = run_trials(explorer, 1, keep=lambda r: True)
attempt = kept[first_record.trial]
phi, arm = bits(first_record.context), kin.ARMS.index(first_record.arm)
print(f"trial {first_record.trial}: goal index {first_record.goal} (-1 = exploring), arm {first_record.arm}, "
      f"{first_record.steps} steps, outcome {first_record.outcome}")

path = np.array([kin.scoop_point(first_record.arm, q) for q in attempt.q_trajectory])
path_px = np.array([scene.image_position(p) for p in path])
fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
axes[0].imshow(scene.render(phi, [False] * 3, kin.both_arms_points(arm, attempt.q_trajectory[0])))
axes[0].set_title("camera, step 0")
for ax in axes[:2]:
    ax.set_xlabel("image column (px)")
    ax.set_ylabel("image row (px)")
axes[1].imshow(scene.render(phi, [False] * 3, kin.both_arms_points(arm, attempt.q_trajectory[-1])))
axes[1].plot(path_px[:, 1], path_px[:, 0], "y-", lw=1)
axes[1].set_xlim(-0.5, 79.5)                 # the camera's field: the path may leave it
axes[1].set_ylim(59.5, -0.5)
axes[1].set_title(f"camera, step {first_record.steps}; the scoop's path (yellow)")
for j, (axis, style) in enumerate(zip("xyz", ("-", "--", ":"))):
    axes[2].plot(path[:, j], "k", ls=style, label=axis)
axes[2].set_xlabel("step")
axes[2].set_ylabel("scoop point (m)")
axes[2].set_title(f"{first_record.outcome} after {first_record.steps} steps")
axes[2].legend()
fig.tight_layout()
show(fig, "03_untrained_trial.png")

# %% [markdown]
# ## 3. Goal discovery (Alg.1 L1-L4, L25; section IV-B.2)
#
# The camera compares two consecutive frames: the **event** is the binary map of the pixels
# that changed, arm (blue) pixels excluded (`scene.change_map`), scaled to unit norm
# (`cgrail.normalised_event`). Only touching a target changes anything (it turns green).
# An event that overlaps no stored goal map is new (`cgrail.is_new_goal`): it is stored as a
# new goal with an empty `ucf_g` and no contexts (L2-L4, `Agent.discover_goal`). Later,
# goal matching `GM` (L25) says 1 when an event overlaps the selected goal's map.
#
# We run the explorer's trials until one discovers a goal, then redo its event by hand
# from the last two frames. (`discovered` is that goal, whichever target it is; goals are
# named by the paper's numbers, goal 1, 2, 3 for the left, centre and right targets.)

# %%
record, kept = first_record, {first_record.trial: attempt}
while record.new_goal < 0:
    (record,), kept = run_trials(explorer, 1, keep=lambda r: r.new_goal >= 0)
attempt, phi, arm = kept[record.trial], bits(record.context), kin.ARMS.index(record.arm)
touched = attempt.touched
print(f"trial {record.trial}: the {record.arm} arm touched the {TARGET_NAMES[touched]} target "
      f"after {record.steps} steps -> new goal: {goal_label(touched)} "
      f"(the agent's goal index {record.new_goal}, in the order of discovery)")

on = np.arange(3) == touched
before = scene.render(phi, [False] * 3, kin.both_arms_points(arm, attempt.q_trajectory[-2]))
after = scene.render(phi, on, kin.both_arms_points(arm, attempt.q_trajectory[-1]))
change = change_map(before, after)
event = normalised_event(change)
discovered = explorer.known_goals[record.new_goal]
print(f"changed pixels: {int(change.sum())}; event norm {np.linalg.norm(event):.3f}")
print("the agent's event (Agent.camera_event, computed on the disc only) equals the frames':",
      np.array_equal(explorer.camera_event(attempt), event))
print("the stored goal map is that event:", np.array_equal(discovered.goal_map, event))
print("new against no stored map:", is_new_goal(event, []),
      "| new against the stored one:", is_new_goal(event, [discovered.goal_map]))
print("GM(event, goal map) =", GM(event, discovered.goal_map), "| GM(no event) =", GM(None, discovered.goal_map))
print(f"ucf_g = {discovered.ucf}, Phi_g = {list(discovered.contexts)}; "
      f"centroid (row, col) = ({discovered.centroid[0]:.2f}, {discovered.centroid[1]:.2f}) = image_centroid:",
      image_centroid(discovered.goal_map) == discovered.centroid)

fig, axes = plt.subplots(1, 4, figsize=(14, 3.2))
for ax, image, title in zip(axes, (before, after, change, discovered.goal_map),
                            ("frame before the touch", "frame after", "changed pixels",
                             "stored goal map (x: centroid)")):
    ax.imshow(image, cmap="gray_r" if image.ndim == 2 else None, interpolation="nearest")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("image column (px)")
    ax.set_ylabel("image row (px)")
axes[3].plot(discovered.centroid[1], discovered.centroid[0], "rx", ms=10)
fig.tight_layout()
show(fig, "04_goal_discovery.png")

# %% [markdown]
# ## 4. One expert learns one goal (Alg.1 L21-L26; section IV-B.6)
#
# To watch one goal being learnt, give an agent only the goal just discovered
# (`max_goals=1`: no other goal can be discovered) in a scene without boxes
# (`obstacle_prob=0`: one context, so no split and no transfer). `Agent.run_trial` then
# always selects that goal; the expert selector picks one of the two arms' experts.
# Each step learns by TD(0) (L26); the last step waits for goal matching's reward (L25):
# +1 goal, -1 box, -0.5 time-out, 0 another target (`cgrail.trial_reward`).

# %%
learner = Agent(Config.preset("c_grail", max_goals=1), np.random.default_rng(SEED),
                Scene(SceneConfig(obstacle_prob=0.0)), ENGINE)
learner.discover_goal(discovered.goal_map, discovered.target)
t0 = time.perf_counter()
one_goal, _ = run_trials(learner, 1000)
print(f"1,000 trials of {goal_label(discovered.target)} in {time.perf_counter() - t0:.1f} s")
gm = np.array([r.gm for r in one_goal])
for lo in range(0, len(gm), 200):
    print(f"trials {lo + 1:>4}-{lo + 200}: success {gm[lo:lo + 200].mean():.0%}, "
          f"mean steps {np.mean([r.steps for r in one_goal[lo:lo + 200]]):.0f}")
only = learner.known_goals[0].contexts[()]
print("expert selector values (left, right arm):", np.round(only.expert_values, 3),
      "| noise state d:", [None if e is None else round(e.noise_decrease, 3) for e in only.experts])

colour = plots.GOAL_COLOURS[discovered.target]
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
axes[0].plot(np.arange(50, gm.size + 1), analysis.moving_mean(gm, 50)[49:], color=colour)
axes[0].set_ylim(0, 1.02)
axes[0].set_ylabel("success (last 50 trials)")
axes[0].set_title("success, from the first full window of 50", fontsize=10)
axes[1].plot(np.arange(1, gm.size + 1), [r.steps for r in one_goal], ".", ms=2, color=colour)
axes[1].set_yscale("log")
axes[1].set_ylabel("steps in the trial")
axes[1].set_title("trial length (a time-out: 700 steps)", fontsize=10)
for ax in axes:
    ax.set_xlabel("trial")
    ax.grid(alpha=0.3)
fig.suptitle(f"one expert learns {goal_label(discovered.target)}, no boxes")
fig.tight_layout()
show(fig, "05_one_expert.png")

# %% [markdown]
# ### The update, in a dozen lines of numpy
#
# The paper's equations (Appendix) for one transition from posture q (command o^n sent)
# to q': RBF features y, critic V = u.y + b_V, actor o = logistic(u^a y + b), TD error
# delta = r + gamma V(q') - V(q) (V(q') = 0 at a trial's last step), then
# u += eta_c delta y and u^a_j += eta_a delta (o^n_j - o_j) o_j (1 - o_j) y.
# This is a deliberate copy, to compare with the library's two versions:
# `actor_critic.td_update` (the plain reference) and the compiled kernel of the step loop,
# `compiled.step_loop._td_update_and_act` (which also computes the next step's V and o).

# %%
def plain_td_update(w, q, q_next, command, r, last, centres, inv_two_sigma2, c):
    """One TD(0) step on weights w (dict of arrays, updated in place); returns delta."""
    def y_of(q):   # 5^4 Gaussian RBFs: a product of one factor per joint
        a = np.exp(-(q[:, None] - centres) ** 2 * inv_two_sigma2[:, None])
        return np.einsum("i,j,k,l->ijkl", *a).ravel()
    y = y_of(q)
    v = w["critic_w"] @ y + w["critic_b"][0]
    v_next = 0.0 if last else w["critic_w"] @ y_of(q_next) + w["critic_b"][0]
    o = 1.0 / (1.0 + np.exp(-(w["actor_w"] @ y + w["actor_b"])))
    delta = r + c.gamma * v_next - v
    w["critic_w"] += c.lr_critic * delta * y
    w["critic_b"] += c.lr_critic * delta
    step = c.lr_actor * delta * (command - o) * o * (1.0 - o)
    w["actor_w"] += step[:, None] * y
    w["actor_b"] += step
    return delta


# %% [markdown]
# Two real transitions of the trained expert: one in the middle of a trial (r = 0) and the
# trial's last one (the reward from goal matching, V' = 0). The same weights go into all
# three versions.

# %%
c = learner.config
goal = learner.known_goals[0]
no_boxes = np.zeros(N_OBSTACLES, np.uint8)
trained = learner.best_expert(goal, no_boxes, learner.rng)
centres, inv_two_sigma2 = learner.rbf[trained.arm]
attempt = learner.act(trained, no_boxes, learn=False)         # one more trial, learning off
gm_last = GM(learner.camera_event(attempt), goal.goal_map)
q_path = attempt.q_trajectory
WEIGHTS = ("actor_w", "actor_b", "critic_w", "critic_b")

mid = attempt.steps // 2
for name, t, r, last in (("mid-trial", mid, 0.0, False),
                         ("last step", attempt.steps - 1,
                          cgrail.trial_reward(c, attempt.touched, gm_last), True)):
    q, q_next, command = q_path[t], q_path[t + 1], attempt.commands[t]
    # 1. the tutorial's plain copy
    plain = {k: getattr(trained, k).copy() for k in WEIGHTS}
    d_plain = plain_td_update(plain, q, q_next, command, r, last, centres, inv_two_sigma2, c)
    # 2. actor_critic.td_update on the Transition the step loop hands over
    y, y_next = ac.features(q, centres, inv_two_sigma2), ac.features(q_next, centres, inv_two_sigma2)
    step = ac.Transition(y, ac.critic_value(y, trained.critic_w, trained.critic_b),
                         ac.actor_output(y, trained.actor_w, trained.actor_b), command)
    if last:                  # the loop's own last transition is this one
        np.testing.assert_allclose(attempt.last_step.y, step.y, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(attempt.last_step.v, step.v, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(attempt.last_step.o, step.o, rtol=1e-12, atol=1e-12)
    v_next = 0.0 if last else ac.critic_value(y_next, trained.critic_w, trained.critic_b)
    reference = Expert(trained.arm, -1)
    reference.copy_policy_from(trained)
    d_reference = ac.td_update(reference, step, r, v_next, c.gamma, c.lr_critic, c.lr_actor)
    # 3. the compiled kernel: the same update, then V and o at y_next in the same pass
    kernel = Expert(trained.arm, -1)
    kernel.copy_policy_from(trained)
    v_after = ek._td_update_and_act(y, y_next, step.o.copy(), command, step.v, v_next, r,
                                    c.gamma, c.lr_critic, c.lr_actor,
                                    *(getattr(kernel, k) for k in WEIGHTS))
    for k in WEIGHTS:
        np.testing.assert_allclose(plain[k], getattr(reference, k), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(getattr(kernel, k), getattr(reference, k), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v_after, ac.critic_value(y_next, reference.critic_w,
                                                        reference.critic_b), rtol=1e-12)
    change = max(np.abs(getattr(reference, k) - getattr(trained, k)).max() for k in WEIGHTS)
    gap = max(max(np.abs(plain[k] - getattr(reference, k)).max(),
                  np.abs(getattr(kernel, k) - getattr(reference, k)).max()) for k in WEIGHTS)
    print(f"{name:>9} (step {t + 1} of {attempt.steps}): r = {r:+.1f}, delta = {d_plain:+.6f} "
          f"(td_update {d_reference:+.6f}); largest weight change {change:.2e}, "
          f"largest difference between the three versions {gap:.1e}")

# %% [markdown]
# ### The whole time-step loop, plain
#
# `actor_critic.run_steps` is the trial's loop in these equations, step by step in the
# paper's order: the noise n and the command o^n = clip(o + n) (L22), the action (L23: the
# commands as joint velocities, integrated within the limits, and the scoop's path tested
# for contact), the next state (L24) and its TD update with r = 0 (L26), until a contact or
# the time-out. Its last transition waits for goal matching (L25). A trial that ends early
# still draws the rest of its noise, so the next trial's draws do not depend on where this
# one ended. It is what an `Agent` runs by default; the tutorial's agents (`ENGINE`) run
# the same loop compiled (`compiled.step_loop._run_steps`). Here one learning trial of
# each, from copies of the trained expert and the same random draws:

# %%
twins = [copy.deepcopy(trained) for _ in range(2)]
fast = learner.act(twins[0], no_boxes, learn=True, rng=np.random.default_rng(7))
plain_attempt = ac.run_steps(twins[1], learner.rbf[trained.arm], learner.scene, no_boxes,
                             learner.scene.home.copy(), learner.step_constants(twins[1], True),
                             np.random.default_rng(7))
gap = max(np.abs(getattr(twins[0], k) - getattr(twins[1], k)).max() for k in WEIGHTS)
print(f"compiled: {fast.steps} steps, touched {fast.touched}; plain: {plain_attempt.steps} "
      f"steps, touched {plain_attempt.touched}; largest weight difference {gap:.1e}")
assert (plain_attempt.steps, plain_attempt.touched) == (fast.steps, fast.touched) and gap < 1e-9

# %% [markdown]
# ## 5. Competence and the goal selector (Alg.1 L5, L19-L20, L33-L35; IV-B.4, IV-B.9)
#
# Now the full agent: C-GRAIL in the main scene, all three targets, the boxes drawn at
# the scene's p, for `TRIALS` trials. Sections 5-8 read this one run.
#
# For each goal g in its context phi_g, a `ContextRecord` keeps:
# - **chi(g|phi_g)** (L20, L33): the success rate of the last 20 attempts, attempts not yet
#   made counting as failures (`cgrail.chi`). The paper gives chi no window; 20
#   (`Config.chi_window`) is ours, PT's length. `prior_prob` is chi before a trial (L20),
#   `posterior_prob` chi after it (L34).
# - **Delta C**, the Appendix's CB-IM equation (9): the mean of the last PT = 20
#   predictions of chi (CP) minus the mean of the PT before them
#   (`cgrail.competence_improvement`, `Config.delta_c_window`). PT is Delta C's window.
# - **Q(g|phi_g)** (`ContextRecord.goal_value`; the TrialRecord and the log call it
#   `motivation`): what the goal selector reads. Algorithm 1 names Delta C the intrinsic
#   motivation (L5) and selects on it (L19); the Appendix's softmax reads Q, which follows
#   Delta C by the Appendix's EMA (8), Q += 0.3 (|Delta C| - Q): not a line of
#   Algorithm 1.
#
# Here the code departs from Algorithm 1 at L35. Algorithm 1 sets Delta C =
# posterior_prob - prior_prob, one trial's change of chi; the code takes the Appendix's
# Delta C equation (9), the change between two windows of predictions. And Q averages
# |Delta C|, not Delta C: with the signed change, a goal whose competence fell would never
# be chosen again (`Config.motivation_signal`, docs/deviations.md). The Appendix prints
# the two windows the other way round, which the code reads as a typo (docs/design.md);
# with Q on |Delta C| that reading changes nothing the agent does, since |recent - older|
# = |older - recent|: only the logged `delta_c` and the signed variant carry its sign.
#
# The goal selector (L19) draws g by the Appendix's softmax (7) of Q / tau,
# tau = 0.01, over the known goals, each in its current context (`Agent.select_goal`,
# `cgrail.softmax`).

# %%
cfg = Config.preset("c_grail")
agent = Agent(cfg, np.random.default_rng(SEED), Scene(), ENGINE)


def worth_keeping(r):
    """The trials section 6 draws: an obstacle hit while competent (L27's condition)."""
    return r.outcome.startswith("obstacle") and r.prior > cfg.competence_threshold


t0 = time.perf_counter()
records, hits = run_trials(agent, TRIALS, keep=worth_keeping)
seconds = time.perf_counter() - t0
print(f"C-GRAIL, seed {SEED}: {TRIALS:,} trials in {seconds:.1f} s "
      f"({1000 * seconds / TRIALS:.2f} ms per trial)")
for g in agent.known_goals:
    print(f"{goal_label(g.target)}: ucf_g = {g.ucf}, "
          f"{len(g.contexts)} contexts")

# %% [markdown]
# Goals are named as the paper names them, goals 1, 2, 3 for the left, centre and right
# targets (`analysis.PAPER_GOAL_NAMES`); the agent's own index of a goal (`Goal.index`, the
# log's `goal` column) is the order of discovery, and its `goal_target` column the sphere.
#
# The paper's goal 1 (the left target) in two of its live contexts (those of the final
# `ucf_g`): the most practised one, and the one with the largest Q now (both CP windows
# full).
# For each, the record's numbers, recomputed from its fields and, for Q, replayed from the
# log.

# %%
left = next(g for g in agent.known_goals if g.target == 0)
CHI_WINDOW, PT = cfg.chi_window, cfg.delta_c_window     # chi's window (ours), Delta C's PT
attempts_at = {}                       # phi_g string -> the TrialRecords of goal 1 there
for r in records:
    if r.goal == left.index:
        attempts_at.setdefault(r.phi_g, []).append(r)
live = [text for text in attempts_at if dict(phi_of(text)).keys() == set(left.ucf)]
practised = max(live, key=lambda text: len(attempts_at[text]))
interesting = max((text for text in live if len(left.contexts[phi_of(text)].cp_history) == 2 * PT),
                  key=lambda text: left.contexts[phi_of(text)].goal_value)
for text in (practised, interesting):
    rec = left.contexts[phi_of(text)]
    older, recent, delta_c = cgrail.competence_improvement(rec.cp_history, cfg.delta_c_window)
    q_replayed = 0.0
    for r in attempts_at[text]:    # equation (8) on the logged Delta C, attempt by attempt
        q_replayed += cfg.goal_value_smoothing * (abs(r.delta_c) - q_replayed)
    print(f"{goal_label(left.target)}, {context_in_words(text, left.target)} "
          f"(phi_g = {text}; {len(attempts_at[text])} attempts)")
    print(f"  chi's window, the last {CHI_WINDOW} outcomes (GM): {''.join(map(str, rec.outcomes))}")
    print(f"  chi = {sum(rec.outcomes)}/{CHI_WINDOW} = {cgrail.chi(rec.outcomes, CHI_WINDOW):.2f} "
          f"(stored {rec.chi:.2f})")
    print(f"  CP windows of PT = {PT}: older mean {older:.3f}, recent mean {recent:.3f} "
          f"-> Delta C = {delta_c:+.3f}")
    print(f"  Q = {rec.goal_value:.4f}; replayed from the log: {q_replayed:.4f}")

fig, axes = plt.subplots(2, 2, figsize=(12, 6.6), sharex="row")
for row, text, which in zip(axes, (practised, interesting), ("most practised", "largest Q now")):
    here = attempts_at[text]
    n = np.arange(1, len(here) + 1)
    words = context_in_words(text, left.target)
    row[0].plot(n, [r.posterior for r in here], color="0.2",
                label="chi after the attempt (posterior_prob)")
    full = n[49:]                                  # from the first full window of 50
    row[0].plot(full, analysis.moving_mean(np.array([r.gm for r in here]), 50)[49:],
                color=plots.SUCCESS_COLOUR, label="success, last 50 attempts")
    row[0].set_ylim(0, 1.02)
    row[0].set_ylabel("chi, success")
    row[0].set_title(f"competence, {which}: {words}", fontsize=9)
    row[1].plot(n, [r.delta_c for r in here], lw=0.8, color="0.45", label="Delta C")
    row[1].plot(n, [r.goal_value for r in here], color=plots.Q_COLOUR,   # the log's name of Q
                label="Q (goal selector)")
    row[1].axhline(0, color="k", lw=0.5)
    row[1].set_ylabel("Delta C, Q")
    row[1].set_title(f"motivation, {which}: {words}", fontsize=9)
    for ax in row:
        ax.set_xlabel(f"attempt at {goal_label(left.target)} in this context")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
fig.tight_layout()
show(fig, "06_competence.png")

# %% [markdown]
# The goal selector in one real context (the last trial's phi): each goal's Q in its own
# phi_g, and the softmax. With tau = 0.01 a gap of 0.01 in Q is a factor e in probability.

# %%
phi = bits(records[-1].context)
qs = [g.contexts[CM(phi, g.ucf)].goal_value for g in agent.known_goals]
print("phi =", records[-1].context)
print("goal             (index)  its context phi_g        Q        p(tau=0.01)  p(tau=1)")
for g, q, p1, p2 in zip(agent.known_goals, qs, softmax(qs, cfg.goal_tau), softmax(qs, 1.0)):
    print(f"{goal_label(g.target):<16} ({g.index})      "
          f"{context_in_words(cgrail.phi_to_str(CM(phi, g.ucf)), g.target):<24} {q:.4f}   "
          f"{p1:.3f}        {p2:.3f}")
print("(index: the agent's own number of the goal, its order of discovery)")
last = np.array([r.goal for r in records[-500:]])
print("goals the selector chose in the last 500 trials:",
      {goal_label(g.target): int((last == g.index).sum()) for g in agent.known_goals})

# %% [markdown]
# ## 6. The smart context detector fires (Alg.1 L27-L31; IV-B.3, section III)
#
# A trial for g that ends on a box (before T), while `prior_prob > 0.4` (L27), names the box
# at the scoop's final position, f_fail (L28-L29); if it is not yet in `ucf_g` (L30) it is
# added (L31). One rule is ours, from section III ("a contacted object in proximity of the
# target"): the hit must lie within D = `Config.detector_proximity_px` pixels of the goal
# map's centroid in the camera image (`Agent.smart_context_detector`,
# `Scene.image_distance`). The hit's place in the image is not seen by the camera: it is
# the scoop point from the arm's forward kinematics, projected by the camera model
# (`Scene.image_position`); the centroid is where the camera saw the target change.
# The TrialRecord logs `feature_added` and `hit_px`.

# %%
D = cfg.detector_proximity_px
fired = [r for r in records if r.feature_added >= 0]
far = [r for r in records if worth_keeping(r) and r.hit_px > D]
print(f"D = {D} px; features added in this run: {len(fired)}; "
      f"competent box hits: {sum(map(worth_keeping, records))}, of which beyond D: {len(far)}")
for r in fired:
    print(f"  trial {r.trial:>4}: {goal_label(r.goal_target)}, {box_name(r.feature_added)}, "
          f"prior {r.prior:.2f}, hit at {r.hit_px:.2f} px")
own = sum(r.feature_added // 3 == r.goal_target for r in fired)
print(f"boxes of the goal's own target among them: {own} of {len(fired)} (which box a hit "
      "names, f_fail, is the simulator's contact id; the agent checks only how far from the "
      "goal's centroid the scoop's projected position lies)")


def box_outline(ax, k, **style):
    """Box k's outline in the camera image, drawn over everything (an arm may hide the box)."""
    (row0, col0), (row1, col1) = (scene.image_position(corner)
                                  for corner in (scene.box_lo[k], scene.box_hi[k]))
    ax.add_patch(plt.Rectangle((col0, row0), col1 - col0, row1 - row0, fill=False, **style))


def hit_picture(ax, r):
    """The camera at the trial's last step, the hit box outlined over the arm, the hit
    point, the goal's centroid and D."""
    attempt, goal = hits[r.trial], agent.known_goals[r.goal]
    arm = kin.ARMS.index(r.arm)
    scoop = kin.scoop_point(r.arm, attempt.q_trajectory[-1])
    hit = scene.image_position(scoop)
    assert round(scene.image_distance(scoop, goal.centroid), 3) == r.hit_px
    ax.imshow(scene.render(bits(r.context), [False] * 3,
                           kin.both_arms_points(arm, attempt.q_trajectory[-1])))
    k_hit = int(r.outcome.split(":")[1])                   # the box the scoop touched
    verdict = "added to ucf_g" if r.feature_added >= 0 else "not added"
    box_outline(ax, k_hit, color="yellow", lw=2, label=f"box {k_hit} (hit, {verdict})")
    ax.plot(hit[1], hit[0], "y*", ms=14, mec="k", label="hit")
    ax.plot(goal.centroid[1], goal.centroid[0], "wX", ms=11, mec="k", label="goal centroid")
    ax.add_patch(plt.Circle((goal.centroid[1], goal.centroid[0]), D, fill=False, color="w", ls="--"))
    ax.set_title(f"trial {r.trial}, {goal_label(r.goal_target)}: box {k_hit} hit "
                 f"{r.hit_px:.1f} px away, {verdict}", fontsize=10)
    ax.set_xlabel("image column (px)")
    ax.set_ylabel("image row (px)")
    ax.legend(fontsize=7, loc="lower right")


fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
hit_picture(axes[0], fired[0])
if far:
    hit_picture(axes[1], far[0])
else:
    axes[1].set_title("no competent hit beyond D in this run")
competent = [r for r in records if worth_keeping(r)]
for is_own, colour in ((True, "0.15"), (False, "0.65")):
    axes[2].hist([r.hit_px for r in competent if (int(r.outcome.split(":")[1]) // 3
                                                   == r.goal_target) == is_own],
                 bins=np.arange(0, 50, 1.0), color=colour, alpha=0.7,
                 label="the goal's own boxes" if is_own else "other targets' boxes")
axes[2].axvline(D, color="k", ls="--", label=f"D = {D} px")
axes[2].set_xlabel("hit's distance to the goal centroid (px)")
axes[2].set_ylabel("competent box hits")
axes[2].set_title("every competent box hit of the run", fontsize=10)
axes[2].legend(fontsize=8)
fig.tight_layout()
show(fig, "07_detector.png")

# %% [markdown]
# ## 7. A split and the parent copy (Alg.1 L11-L15, and a copy of ours)
#
# Adding a feature to `ucf_g` splits the goal's contexts: phi_g = CM(phi, ucf_g) (L12) now
# also reads that bit, so the next trials meet contexts never seen (L13) and create their
# records (L14). In C-GRAIL a context born from a split starts from copies of its
# **parent**'s experts, the context without the newest feature (`Agent.new_context`,
# `cgrail.parent_context`); Smart C-Bandit starts them from zero. The copy is ours, not the
# paper's: Algorithm 1 L16-L17, read literally, copy only a policy already above the
# transfer threshold, which a context just split off almost never has, and the paper says
# nothing else of how a new context's policy starts (section III's "the context σ most
# similar to the current context φ" is where the detector reads the competence that gates
# it: "trigger the context-detection mechanisms only when the competence ... is higher than
# a given threshold"; `Config.inherit_at_split`, docs/deviations.md).
#
# The paper's claim for C-GRAIL (section VI, its Fig. 8: goal 1's performance averaged
# over all its contexts) is that "thanks to transfer learning, the system has no drop in
# performance when new contexts are identified", where Smart C-Bandit drops. So we look at
# every split of this run at the level of its goal (all its attempts, whatever the
# context), and at each child of the split parent: the context where the new box is
# absent and the one where it is present. Then we draw the run's last split, where the
# goal is competent by then, so that a drop would show.

# %%
def children(split):
    """The attempts after ``split`` in each child of its parent context: the contexts that
    agree with the parent on its bits, grouped by their bits of the features known right
    after the split (later features refine a child further; they are counted in it)."""
    parent = dict(phi_of(split.phi_g))
    known = set(parent) | {split.feature_added}               # ucf_g right after the split
    out = {}
    for r in records:
        bits_now = dict(phi_of(r.phi_g))
        if (r.goal == split.goal and r.trial > split.trial
                and all(bits_now.get(k) == b for k, b in parent.items())):
            child = cgrail.phi_to_str(tuple((k, b) for k, b in phi_of(r.phi_g) if k in known))
            out.setdefault(child, []).append(r)
    return out


def success(group, n=50):
    return np.mean([r.gm for r in group[:n]]) if group else math.nan


print("the run's splits; success of the goal's 50 attempts before / after it (all contexts),\n"
      "of the parent's last 50 and of each child's first 50 (new box absent / present):")
for s_ in fired:
    goal_attempts = [r for r in records if r.goal == s_.goal]
    before_goal = [r for r in goal_attempts if r.trial <= s_.trial][-50:]
    after_goal = [r for r in goal_attempts if r.trial > s_.trial]
    parent_before = [r for r in goal_attempts if r.trial <= s_.trial and r.phi_g == s_.phi_g]
    kids = children(s_)
    absent, present = ([r for child, group in kids.items()
                        if dict(phi_of(child))[s_.feature_added] == bit for r in group]
                       for bit in (0, 1))
    absent.sort(key=lambda r: r.trial)
    present.sort(key=lambda r: r.trial)
    print(f"  trial {s_.trial:>4}, {goal_label(s_.goal_target)}, box {s_.feature_added} "
          f"({SIDES[s_.feature_added % 3]}): goal {success(before_goal):.0%} -> "
          f"{success(after_goal):.0%}; parent {success(parent_before[-50:]):.0%} "
          f"({len(parent_before)} attempts) -> children {success(absent):.0%} / "
          f"{success(present):.0%} (first {min(50, len(present))} with the box)")

split = fired[-1]                                      # the run's last split
k_new = split.feature_added
attempts = [r for r in records if r.goal == split.goal]
before = [r for r in attempts if r.trial <= split.trial and r.phi_g == split.phi_g]
after = children(split)
print(f"\ndrawn: trial {split.trial}, {box_name(k_new)} added to the ucf of "
      f"{goal_label(split.goal_target)}; parent context: "
      f"{context_in_words(split.phi_g, split.goal_target)}")


def from_full_window(group, n=20):
    """(trials, success of the last n attempts), from the n-th attempt on."""
    return ([r.trial for r in group][n - 1:],
            analysis.moving_mean(np.array([r.gm for r in group]), n)[n - 1:])


fig, ax = plt.subplots(figsize=(11, 3.8))
ax.plot(*from_full_window(attempts, 50), color=plots.GOAL_COLOURS[split.goal_target], lw=2.5,
        label=f"{goal_label(split.goal_target)}, all contexts (last 50 attempts)")
ax.plot(*from_full_window(before), color="k",
        label=f"parent: {context_in_words(split.phi_g, split.goal_target)}")
for (child, group), style in zip(sorted(after.items()), ("--", "-.", ":", (0, (1, 3)))):
    ax.plot(*from_full_window(group), color="0.35", ls=style,
            label=f"child: {context_in_words(child, split.goal_target)}")
ax.axvline(split.trial, color="0.3", ls=":", label=f"box {k_new} added to ucf_g")
ax.set_xlim(max(0, split.trial - 800), min(TRIALS, split.trial + 800))
ax.set_ylim(0, 1.02)
ax.set_xlabel("trial")
ax.set_ylabel("success (a context: last 20\nattempts; the goal: last 50)", fontsize=9)
ax.set_title(f"{goal_label(split.goal_target)} around its split at trial {split.trial}: "
             f"the {SIDES[k_new % 3]} box ({BOX_PLACES[k_new]}) becomes part of its context",
             fontsize=10)
ax.legend(fontsize=7, loc="lower right")
ax.grid(alpha=0.3)
fig.tight_layout()
show(fig, "08_split.png")

# %% [markdown]
# **What the table and the figure show** (the lines above give this run's numbers): at the
# level of the goal, as the paper's claim reads it (its Fig. 8), success does not drop at
# a split: in 6 of this run's 7 splits the goal's 50 attempts after it succeed more often
# than the 50 before (the other, trial 449, is two points lower). Per child it is not the
# same. The child where the new box is absent starts at its parent's level or above (in 6
# of 7), but the child where the box is present starts below its parent in 5 of 7 (level
# in one). That box is the one that made the parent's expert fail, and the child starts
# from a copy of that expert, which has learnt a path the box may block; it has to learn
# a new route, or get one by transfer (section 8). The drawn split, the run's last, is the
# exception: the child with the box (the centre target's left box, over the part only the
# left arm reaches) starts at 80%, its parent's level.
#
# So the claim, measured where it happens, is this: a child starts where its parent was
# *in the same contexts* (the parent's attempts with the new box absent, resp. present),
# not above the parent's whole success. The box-present child's parent was failing there
# (that box made it fail), so a child that starts there starts low, and "no drop" does not
# say it starts high. The full protocol's lines below (read from `measures.json`:
# `analysis.context_splits`, each child's first 20 attempts against its parent's last 20 in
# the same contexts, the change with its 95% interval over seeds) show that this measure
# can fail: Smart C-Bandit, whose children start from scratch, drops, and so does C-GRAIL
# with our three additions off; C-GRAIL as committed does not, and it is the parent copy
# (ours) that makes the difference. The goal-level reading (all contexts pooled, the
# paper's Fig. 8) cannot tell them apart.
#
# The copy itself, on a copy of the agent (so that the run above stays as it is): what
# `Agent.new_context` makes, now, for a context of the left target's goal that refines its
# newest feature. Its experts are its parent's, weight for weight; chi, CP and Q start empty.

# %%
probe = copy.deepcopy(agent)
goal = probe.known_goals[left.index]
child = next(phi for phi in goal.contexts if len(phi) == len(goal.ucf))   # a live context
parent = cgrail.parent_context(goal, child)
assert parent is not None, "the child's parent context was never met"
parent_key = next(phi for phi, record in goal.contexts.items() if record is parent)
fresh = probe.new_context(goal, child)
print(f"child: {context_in_words(cgrail.phi_to_str(child), goal.target)} -> parent: "
      f"{context_in_words(cgrail.phi_to_str(parent_key), goal.target)}")
for arm, (a, b) in enumerate(zip(parent.experts, fresh.experts)):
    if a is not None:
        print(f"  {kin.ARMS[arm]} arm: same weights as the parent's:",
              all(np.array_equal(getattr(a, w), getattr(b, w)) for w in WEIGHTS),
              f"| d {b.noise_decrease:.3f} (parent {a.noise_decrease:.3f})")
print(f"  chi {fresh.chi}, outcomes {list(fresh.outcomes)}, Q {fresh.goal_value}")

print(f"\nFull protocol (read from {COMMITTED_MEASURES} and {PAPER_TEXT_MEASURES}: "
      f"{len(summary['seeds'])} seeds x {summary['trials']:,} trials), per split context, "
      "goal 1 (left), parent's last 20 -> child's first 20 (pairs):")
for label, m, system in (("Smart C-Bandit", measures, "smart_c_bandit"),
                         ("C-GRAIL", measures, "c_grail"),
                         ("C-GRAIL, our three additions off", paper_text_measures, "c_grail")):
    print(f"  {label:<33} {analysis.split_text(analysis.split_verdict(m, system, 0))}")

# %% [markdown]
# ## 8. Transfer (Alg.1 L16-L17, moved; section IV-B.7)
#
# Algorithm 1 transfers once, when a context is created (L16-L17); section IV-B.7, which
# the code follows, at every trial of a goal whose competence is low, so the tags say
# "moved".
# When chi(g|phi_g) < 0.4 and another live context phi_k of g has chi > 0.7, then with
# probability 0.5 phi_k's best expert acts in phi_g, learning off (`Agent.transfer_source`).
# With the transfer test (`Config.transfer_test`, ours) a candidate acts 5 times; it is
# copied into phi_g if it reached the goal in at least 70% of them (`Agent.transfer`). The
# TrialRecord logs `transfer_attempted`, `transfer_done` and `transfer_from` (phi_k).

# %%
tried = [r for r in records if r.transfer_attempted]
done = [r for r in records if r.transfer_done]
print(f"transfer trials: {len(tried)}; copies made: {len(done)}")
assert done, "no copy in this run: choose another seed or more trials"
shown = done[0]
goal, phi_g = agent.known_goals[shown.goal], phi_of(shown.phi_g)
target = shown.goal_target
print(f"trial {shown.trial}: {goal_label(target)}, in phi_g = "
      f"{context_in_words(shown.phi_g, target)}; copied from phi_k = "
      f"{context_in_words(shown.transfer_from, target)}")
print("the transfer test in phi_g (by the run's end), per source context drawn: "
      "its GM in each of its trials there")
for phi_k, outcomes in goal.contexts[phi_g].source_tests.items():
    if len(outcomes) < cfg.transfer_tests:
        verdict = f"still under test ({len(outcomes)} of {cfg.transfer_tests})"
    elif sum(outcomes) >= cfg.transfer_threshold * len(outcomes):
        verdict = "copied"
    else:
        verdict = "not copied, and not drawn again here"
    print(f"  from {context_in_words(cgrail.phi_to_str(phi_k), target)}: "
          f"{' '.join(map(str, outcomes))} = {sum(outcomes)} of {len(outcomes)}: {verdict}")
parent_copies = sum(len(g.contexts) - 1 for g in agent.known_goals)   # every context but the blank one
print(f"this run: {len(done)} transfer copies, {parent_copies} contexts started from a parent's "
      "experts at a split (section 7)")
for label, source in (("C-Transfer", summary["systems"]["c_transfer"]),
                      ("C-GRAIL", summary["systems"]["c_grail"]),
                      ("C-GRAIL, our three additions off", paper_text["systems"]["c_grail"])):
    goals = list(source["goals"].values())
    copies = " / ".join(f"{np.mean(g['transfers_per_seed']):.1f}" for g in goals)
    splits = " / ".join(f"{np.mean(g['contexts_per_seed']) - 1:.1f}" for g in goals)
    print(f"full protocol, {label}: transfer copies per goal and run {copies}"
          + (f"; split contexts per goal and run (each started from its parent's experts as "
             f"committed) {splits}" if label == "C-GRAIL" else ""))

# %% [markdown]
# **Transfer is not the workhorse here.** The lines above count it: C-GRAIL as committed
# makes a few transfer copies per goal in a whole 50,000-trial run, because the transfer
# test (ours) lets few sources through, while every context a split creates starts from
# its parent's experts (section 7): that copy, not transfer, is what carries C-GRAIL's new
# contexts. The paper's transfer alone (our three additions off) copies hundreds of times
# per side goal, each after a source's first success, and overwrites experts that had
# learnt (section 9). In the paper, transfer does this work; here, the parent copy does.
#
# What the copy does: it overwrites phi_g's expert of the source's arm with the source's
# actor, critic and noise state d (`Expert.copy_policy_from`). To see it, we run the same
# seed again up to the trial before the copy (the same TrialRecords, asserted: one seed,
# one log), keep a copy of that agent, and run the copy trial. Then phi_g's expert of that
# arm, before and after, acts 20 times in the copy trial's context, learning off, on the
# same 20 noise streams.

# %%
replay = Agent(cfg, np.random.default_rng(SEED), Scene(), ENGINE)
assert [replay.run_trial() for _ in range(shown.trial - 1)] == records[:shown.trial - 1]
at_the_copy = copy.deepcopy(replay)                   # the agent before the copy trial
assert replay.run_trial() == shown                    # the copy trial, again
arm = kin.ARMS.index(shown.arm)                       # the arm that acted: the source's
source = replay.known_goals[shown.goal].contexts[phi_of(shown.transfer_from)]
copied = replay.known_goals[shown.goal].contexts[phi_g].experts[arm]
old = at_the_copy.known_goals[shown.goal].contexts[phi_g].experts[arm]
print(f"phi_g's {shown.arm}-arm expert before the copy: "
      + ("none yet (an untrained one acts)" if old is None else
         f"trained there, d {old.noise_decrease:.3f}"))
if old is None:
    old = Expert(arm, -1)
print(f"after: the source's {shown.arm}-arm expert, weight for weight:",
      all(np.array_equal(getattr(copied, w), getattr(source.experts[arm], w)) for w in WEIGHTS),
      f"| d {copied.noise_decrease:.3f} (the source's {source.experts[arm].noise_decrease:.3f})")
phi = bits(shown.context)
tries = {}
for label, expert in (("before the copy", old), ("after the copy", copied)):
    tries[label] = [replay.act(expert, phi, learn=False, rng=np.random.default_rng([SEED, i]))
                    for i in range(20)]
    gms = [GM(replay.camera_event(a), goal.goal_map) for a in tries[label]]
    print(f"{label}: the goal reached in {sum(gms)} of 20 attempts (learning off)")
here = [r for r in records if r.goal == shown.goal and r.phi_g == shown.phi_g]
before_gm = [r.gm for r in here if r.trial < shown.trial]
after_gm = [r.gm for r in here if r.trial > shown.trial][:50]
print(f"in the run: success in phi_g {np.mean(before_gm):.0%} of its {len(before_gm)} attempts "
      f"before the copy trial (tests included), {np.mean(after_gm):.0%} of the {len(after_gm)} "
      "after it")

fig, axes = plt.subplots(1, 3, figsize=(15, 3.8), gridspec_kw={"width_ratios": [1, 1, 1.6]})
home = kin.both_arms_points(0, kin.HOME_ANGLES)
for ax, (label, attempts_made) in zip(axes[:2], tries.items()):
    ax.imshow(scene.render(phi, [False] * 3, home))
    for a in attempts_made:
        gm_a = GM(replay.camera_event(a), goal.goal_map)
        path_px = np.array([scene.image_position(kin.scoop_point(shown.arm, q))
                            for q in a.q_trajectory])
        ax.plot(path_px[:, 1], path_px[:, 0], color="limegreen" if gm_a else "yellow",
                lw=0.8, alpha=0.8)
    ax.set_xlim(-0.5, 79.5)
    ax.set_ylim(59.5, -0.5)
    n_ok = sum(GM(replay.camera_event(a), goal.goal_map) for a in attempts_made)
    ax.set_title(f"{shown.arm}-arm expert of phi_g, {label}:\n{n_ok} of 20 reach the goal "
                 "(green), learning off", fontsize=9)
    ax.set_xlabel("image column (px)")
    ax.set_ylabel("image row (px)")
trials = np.array([r.trial for r in here])
gms = np.array([r.gm for r in here])
borrowed = np.array([r.transfer_attempted for r in here])
ax = axes[2]
ax.plot(*from_full_window(here), color=plots.GOAL_COLOURS[target], label="success, last 20 attempts")
ax.plot(trials[~borrowed], gms[~borrowed] * 1.04 - 0.02, "|", color="0.6", label="own expert (GM)")
ax.plot(trials[borrowed], gms[borrowed] * 1.04 - 0.02, "|", color="tab:purple", ms=12,
        label="a source under test (GM)")
ax.axvline(shown.trial, color="tab:purple", ls=":", label="copied")
ax.set_ylim(-0.05, 1.05)
ax.set_xlabel("trial")
ax.set_ylabel("success, GM")
ax.set_title(f"every attempt in phi_g", fontsize=9)
ax.legend(fontsize=7, loc="center right")
ax.grid(alpha=0.3)
fig.suptitle(f"{goal_label(target)} in phi_g = {context_in_words(shown.phi_g, target)}: "
             f"a copy from {context_in_words(shown.transfer_from, target)}", fontsize=10)
fig.tight_layout()
show(fig, "09_transfer.png")

# %% [markdown]
# **What the figure shows** (numbers above): before the copy, phi_g's own expert of that
# arm mostly misses (4 of 20), its paths (yellow) wandering; after it, the same slot
# holds the source's policy and noise state, and most of its paths (green, 15 of 20) go to
# the target. In the run, the context's success climbs after the copy (right panel), from
# the copied expert's start rather than from scratch. The candidate that failed its test
# was not copied and is not drawn again in this context.

# %% [markdown]
# ## 9. The four systems (section V-B)
#
# One agent, four presets (`cgrail.PRESETS`): Bandit (one context per goal, no transfer),
# C-Transfer (all 9 bits from the start, transfer), Smart C-Bandit (the smart detector,
# no transfer), C-GRAIL (the detector and transfer, plus three additions of ours: the
# parent copy at a split, `inherit_at_split`; the transfer test, `transfer_test`; the
# copied noise state, `transfer_noise`; docs/deviations.md). First a quick look, one seed
# and `TRIALS` trials each (C-GRAIL's is the run above), computed here: the training
# performance, as the paper's Fig. 3 plots it (success of the last 50 attempts at a goal,
# `analysis.performance_curve`; the window of 50 is ours, the paper gives none) and a
# held-out test of the final agent (`experiment.held_out_evaluation`: 100 attempts per
# goal in random contexts, learning off, from its own stream).

# %%
quick = {}
for system in SYSTEMS:
    if system == "c_grail":
        quick[system] = (agent, records)      # the run of sections 5-8
        continue
    t0 = time.perf_counter()
    a = Agent(Config.preset(system), np.random.default_rng(SEED), Scene(), ENGINE)
    quick[system] = (a, [a.run_trial() for _ in range(TRIALS)])
    print(f"{SYSTEM_TITLES[system]}: {TRIALS:,} trials in {time.perf_counter() - t0:.1f} s")


def final_numbers(a, recs, attempts=100):
    """Per target: the final training performance (mean of the last tenth of the curve) and
    the held-out success of the final agent."""
    run, out = as_run(recs), {}
    rates = ex.held_out_evaluation(a, np.random.default_rng([SEED, a.trial, 2]), attempts)
    for goal, rate in zip(a.known_goals, rates):
        curve = analysis.performance_curve(run, goal.target, len(recs))
        out[goal.target] = (curve[-max(1, curve.size // 10):].mean(), rate)
    return out


quick_numbers = {system: final_numbers(a, recs) for system, (a, recs) in quick.items()}
print("\nsystem          " + "".join(f"{goal_label(t):^17}" for t in range(3)) + "   (training / held-out)")
for system, numbers in quick_numbers.items():
    print(f"{SYSTEM_TITLES[system]:<16}" + "".join(
        f"{numbers[t][0]:>10.0%} / {numbers[t][1]:<4.0%}" for t in range(3)))
last_split = max(r.trial for r in records if r.feature_added >= 0)
print(f"C-GRAIL's last feature was added at trial {last_split:,}")
own_box = lambda r: "1" in r.context[3 * r.goal_target:3 * r.goal_target + 3]  # noqa: E731
for span, (lo, hi) in (("first", (0, TRIALS // 3)), ("last", (2 * TRIALS // 3, TRIALS))):
    mine = [r for r in records if r.goal >= 0 and lo < r.trial <= hi]
    print(f"C-GRAIL, the {span} third of its trials: {np.mean([own_box(r) for r in mine]):.0%} of its "
          f"attempts with at least one of the goal's own boxes present (the scene draws "
          f"{1 - (1 - Scene().config.obstacle_prob) ** 3:.0%})")
ahead = [t for t in range(3) if quick_numbers["c_grail"][t][1] > quick_numbers["bandit"][t][1]]
print(f"\nafter {TRIALS:,} trials, C-GRAIL's held-out success is above the Bandit's on "
      f"{len(ahead)} of 3 goals" + (f" ({', '.join(goal_label(t) for t in ahead)})" if ahead else ""))

fig, axes = plt.subplots(1, 4, figsize=(15, 3.3), sharey=True)
for ax, (system, (a, recs)) in zip(axes, quick.items()):
    performance_panel(ax, recs, f"{SYSTEM_TITLES[system]} (seed {SEED})")
axes[0].set_ylabel("performance (last 50 attempts)")
axes[0].legend(fontsize=7, loc="lower right")
fig.tight_layout()
show(fig, "10_quick_comparison.png")

# %% [markdown]
# **What this figure shows** (the lines printed above say it for this run): after a few
# thousand trials of one seed, the context-blind Bandit is level with C-GRAIL or ahead of
# it. C-GRAIL's contexts stopped splitting early (its last feature: the trial printed
# above); its curves fall later because they are not its competence. A curve is the
# success of the goal's last 50 attempts, whatever their contexts, so it weighs each
# context by how often the agent practises there. Per context, Q follows |Delta C|: a
# context whose competence is settled (the box-free one, mastered) is chosen less, one
# whose competence still moves (a box-present context being learnt) more. So later in the
# run a larger share of C-GRAIL's attempts falls in the hard, box-present contexts (the two
# shares printed above), and its curve falls while its experts do not get worse
# (docs/deviations.md, "Measuring"). The Bandit has one context per goal: its attempts keep
# the scene's mix of boxes, and a box that blocks its one path costs it only the trials
# where that box is present.
# The paper's picture, C-GRAIL above the Bandit on every goal, needs longer runs here
# (quoted, not computed here): in the committed protocol below, C-GRAIL's held-out
# success, averaged over five evaluations, stays above the Bandit's on every goal from
# trial 26,000 (docs/experiments.md, section 7). `python run_paper.py --quick` runs just
# those two systems, 4 seeds x 30,000 trials in under a minute, and shows it (the README):
# held-out 87 / 97 / 88% against the Bandit's 85 / 86 / 85%.
#
# A few thousand trials are the start of a run. The rest of this section is read, not
# computed: the committed full protocol, `results/sealed/summary.json`, 4 systems x 10
# seeds x 50,000 trials (`python run_paper.py`). Per system and goal it holds the performance curve
# (`performance_mean`, `performance_ci95`), its final value (`final_performance`, the
# mean of the last tenth), the final agents' held-out test (`held_out_final`: mean, 95%
# bootstrap interval over seeds, by box combination), contexts, transfers and the splits;
# `ceilings` gives what one context-blind path, and a context-aware learner, can reach
# (`reachability.py`). Beside it, `results/sealed-paper-text/summary.json` (same protocol,
# C-GRAIL only): C-GRAIL with our three additions off, which differs from Smart C-Bandit by
# the paper's transfer alone. It is not the paper's text to the letter: it keeps two more
# departures of ours, the detector's proximity rule and Q's average of |Delta C|.

# %%
print("summary.json:", list(summary), "| per goal:", list(summary["systems"]["c_grail"]["goals"]["goal 1 (left)"]))
print(f"\nfull protocol (read from {COMMITTED_SUMMARY}): {summary['trials']:,} trials x "
      f"{len(summary['seeds'])} seeds; training / held-out [95%]")
print(" " * 16 + "".join(f"  {name:<30}" for name in analysis.PAPER_GOAL_NAMES))
for system, entry in summary["systems"].items():
    print(f"{SYSTEM_TITLES[system]:<16}" + "".join(
        f"  {g['final_performance']:.1%} / {g['held_out_final']['mean']:.1%} "
        f"[{g['held_out_final']['ci95'][0]:.1%}, {g['held_out_final']['ci95'][1]:.1%}]"
        for g in entry["goals"].values()))
paper_goals = list(paper_text["systems"]["c_grail"]["goals"].values())
print(f"C-GRAIL with our three additions off (read from {PAPER_TEXT_SUMMARY}): training "
      + " / ".join(f"{g['final_performance']:.1%}" for g in paper_goals) + ", held-out "
      + " / ".join(f"{g['held_out_final']['mean']:.1%}" for g in paper_goals))
print("ceilings, context-blind / context-aware:",
      [f"{c['context_blind']:.1%} / {c['context_aware']:.1%}" for c in summary["ceilings"]])

fig, axes = plt.subplots(1, 2, figsize=(13, 4.4), sharey=True)
width = 0.16
for panel, (ax, what) in enumerate(zip(axes, ("training performance (final)", "held-out, final agents"))):
    for i, system in enumerate(summary["systems"]):
        goals = list(summary["systems"][system]["goals"].values())
        x = np.arange(3) + (i - 2) * width
        if panel == 0:
            ax.bar(x, [g["final_performance"] for g in goals], width, label=SYSTEM_TITLES[system],
                   color=plots.SYSTEM_COLOURS[system])
        else:
            mean = np.array([g["held_out_final"]["mean"] for g in goals])
            ci = np.array([g["held_out_final"]["ci95"] for g in goals])
            ax.bar(x, mean, width, yerr=[mean - ci[:, 0], ci[:, 1] - mean], capsize=3,
                   label=SYSTEM_TITLES[system], color=plots.SYSTEM_COLOURS[system])
    ax.bar(np.arange(3) + 2 * width, [g["final_performance"] if panel == 0 else g["held_out_final"]["mean"]
                                      for g in paper_goals], width,
           color="white", edgecolor=plots.SYSTEM_COLOURS["c_grail"], hatch="///",
           label="C-GRAIL, our three additions off (results/sealed-paper-text)")
    for t, ceiling in enumerate(summary["ceilings"]):
        ax.hlines(ceiling["context_blind"], t - 0.45, t + 0.45, colors="k", linestyles=":")
        ax.hlines(ceiling["context_aware"], t - 0.45, t + 0.45, colors="k", linestyles="--")
    ax.set_xticks(range(3), analysis.PAPER_GOAL_NAMES)
    ax.set_xlabel("goal")
    ax.set_ylim(0.5, 1.02)                   # the axis starts at 50%
    ax.set_title(f"{what}; dotted: context-blind ceiling, dashed: context-aware", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
axes[0].set_ylabel(f"success, from 50% ({len(summary['seeds'])} seeds x {summary['trials']:,} trials)")
fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=5, fontsize=8)
fig.tight_layout(rect=(0, 0.07, 1, 1))
show(fig, "11_full_protocol.png")
with_paper_text = {**summary, "systems": {**summary["systems"],
                                          "paper_text": paper_text["systems"]["c_grail"]}}
print("C-GRAIL against each, per goal: 'above'/'below' only where the 95% bootstrap interval "
      "over seeds of the difference (points) excludes 0 (analysis.compare):")
for mine, label in (("c_grail", "as committed"), ("paper_text", "our additions off")):
    for other in ("bandit", "smart_c_bandit"):
        print(f"  {label:<18} vs {SYSTEM_TITLES[other]:<15} "
              + analysis.verdict_words(analysis.goal_verdicts(with_paper_text, mine, other)))

# %% [markdown]
# **What this figure shows** (the lines above give the verdicts): over whole runs,
# C-GRAIL as committed is above the Bandit and Smart C-Bandit on the centre goal and goal 3,
# on both measures, and level with both on goal 1, where the seeds spread widely (some
# two-box contexts stay closed: docs/diagnosis.md). The lead is largest on the centre goal,
# whose contexts C-GRAIL masters (close to the dashed context-aware ceiling). C-Transfer,
# which splits every combination of the nine boxes, is last: its goals' contexts are too
# many to practise (its preset keeps two additions of ours on, `transfer_test` and
# `transfer_noise`). The Bandit's held-out bars (right) sit at the dotted 85% ceiling; its
# training bars (left) stand above it, because the windowed reading weighs an attempt by
# how many readings find it among the last 50, fewer where the goal is practised densely,
# which is where it fails (docs/results.md, "The Bandit above its ceiling").
#
# **That verdict rests on our three additions.** The hatched bars are C-GRAIL with all
# three off (the proximity rule and Q's |Delta C| kept): on the centre goal it still leads, but on both side
# goals its training performance is below Smart C-Bandit's and the Bandit's, and its
# held-out success is level with Smart C-Bandit's on the side goals (the "our additions
# off" lines above). Its split contexts drop below their parents (section 7's last lines),
# where the parent copy keeps them at or above their parents' level. docs/results.md, "Ablations", says what each
# addition is worth.

# %% [markdown]
# ## 10. Exercises
#
# ### Exercise 1: the proximity rule
#
# *Turn off the proximity rule (`detector_proximity_px=math.inf`): which boxes does the
# detector add now, and how many contexts does each goal get? Compare with the default run
# (same seed, same number of trials). Why would the number of contexts matter for learning?*
#
# Hint: `experiment.goal_summaries(agent)` counts each goal's contexts; "live" ones are those
# seen through the final `ucf_g` (at most 2^|ucf_g|).
#
# **Measured answer** (the default is the run of sections 5-8):

# %%
t0 = time.perf_counter()
no_rule = Agent(Config.preset("c_grail", detector_proximity_px=math.inf),
                np.random.default_rng(SEED), Scene(), ENGINE)
no_rule_records = [no_rule.run_trial() for _ in range(TRIALS)]
print(f"C-GRAIL without the proximity rule: {TRIALS:,} trials in {time.perf_counter() - t0:.1f} s\n")
print("goal            rule   ucf_g            boxes of other targets  live contexts  all contexts")
for label, a in ((f"D={D}", agent), ("D=inf", no_rule)):
    for g in sorted(ex.goal_summaries(a), key=lambda g: g["target"]):
        others = [k for k in g["ucf"] if k // 3 != g["target"]]
        print(f"{goal_label(g['target']):<15} {label:<6} {str(g['ucf']):<16} {str(others):<23} "
              f"{g['live_contexts']:>13}  {g['contexts']:>12}")
for label, a in ((f"with the rule (D = {D} px)", agent), ("without it (D = inf)", no_rule)):
    summaries = ex.goal_summaries(a)
    print(f"{label}: {sum(g['live_contexts'] for g in summaries)} live contexts in all; "
          f"boxes of other targets in some ucf_g: "
          f"{sum(k // 3 != g['target'] for g in summaries for k in g['ucf'])}")

# %% [markdown]
# What to read in it: every box of another target in a goal's `ucf_g` doubles that goal's
# live contexts, each with its own experts to train, for a box the goal's reaches meet only
# when they go astray.

# %% [markdown]
# ### Exercise 2: no boxes
#
# *Set the presence probability of the boxes to 0 (`SceneConfig(obstacle_prob=0.0)`): how
# well does the context-blind Bandit do now, against the main scene's p and its ceiling
# there, 1 - p (one path for every context fails whenever its box is present)?*
#
# **Measured answer** (the quick Bandit run of section 9 is the main-scene baseline):

# %%
t0 = time.perf_counter()
bare = Agent(Config.preset("bandit"), np.random.default_rng(SEED), Scene(SceneConfig(obstacle_prob=0.0)),
             ENGINE)
bare_records = [bare.run_trial() for _ in range(TRIALS)]
print(f"Bandit, no boxes: {TRIALS:,} trials in {time.perf_counter() - t0:.1f} s\n")
bare_numbers = final_numbers(bare, bare_records)
print(f"goal             p = {sc.obstacle_prob} (training / held-out)   p = 0 (training / held-out)   "
      f"context-blind ceiling at p = {sc.obstacle_prob} (read from summary.json)")
for t in range(3):
    print(f"{goal_label(t):<16} {quick_numbers['bandit'][t][0]:>4.0%} / {quick_numbers['bandit'][t][1]:<18.0%}"
          f"{bare_numbers[t][0]:>8.0%} / {bare_numbers[t][1]:<18.0%}"
          f"{summary['ceilings'][t]['context_blind']:.0%}")

fig, axes = plt.subplots(1, 2, figsize=(11, 3.3), sharey=True)
for ax, (p, recs) in zip(axes, ((sc.obstacle_prob, quick["bandit"][1]), (0.0, bare_records))):
    performance_panel(ax, recs, f"Bandit, p = {p} (dotted: 1 - p)")
    ax.axhline(1 - p, color="k", ls=":", lw=1)
axes[0].set_ylabel("performance (last 50 attempts)")
axes[0].legend(fontsize=7, loc="lower right")
fig.tight_layout()
show(fig, "12_exercise_no_boxes.png")

# %%
print(f"tutorial run in {time.perf_counter() - STARTED:.0f} s; "
      f"figures in {os.path.relpath(FIG_DIR, Path.cwd())}")
