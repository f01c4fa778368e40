"""The three geometric properties the default scene was built with, computed."""
import itertools

import numpy as np
import pytest

import kinematics as kin
from harness import planning
from scene import N_OBSTACLES, N_TARGETS, Scene, SceneConfig

SCENE = Scene(SceneConfig.preset("open"))
EMPTY = np.zeros(N_OBSTACLES, dtype=np.uint8)
ALL = np.ones(N_OBSTACLES, dtype=np.uint8)
CONTEXTS = [np.array(bits, dtype=np.uint8) for bits in itertools.product([0, 1], repeat=9)]


def own(t):
    return [3 * t + side for side in range(3)]


def reaching_arms(t):
    """Arms with an exact IK solution of the target's centre."""
    return [arm for arm in kin.ARMS
            if planning.solve_ik(arm, SCENE.target_centres[t])[1] < 1e-4]


@pytest.mark.parametrize("t", range(N_TARGETS))
def test_1_every_target_is_reachable_in_every_context(t):
    """A planner path with all 9 obstacles present touches the target and nothing else,
    and so (obstacles only add contacts) does it in each of the 512 contexts: checked."""
    rng = np.random.default_rng(t)
    # The arm on the target's side first (+y is the robot's right), the other if it fails:
    # a search that fails takes all its 4,000 nodes.
    arms = sorted(kin.ARMS, key=lambda arm: (SCENE.target_centres[t][1] > 0) == (arm == "left"))
    for arm in arms:
        path = planning.plan_reach(SCENE, arm, t, ALL, rng)
        if path is not None:
            assert all(planning.path_contact(SCENE, arm, path, ctx) == t for ctx in CONTEXTS)
            break
    else:
        pytest.fail(f"target {t} unreachable with all obstacles present")


@pytest.mark.parametrize("t", range(N_TARGETS))
def test_2_own_obstacles_block_the_direct_reach(t):
    arms = reaching_arms(t)
    assert arms
    for arm in arms:
        _, hit = planning.straight_reach(SCENE, arm, t, EMPTY)
        assert hit == t, "the direct reach touches its target in the empty context"
        blockers = []
        for k in own(t):
            ctx = EMPTY.copy()
            ctx[k] = 1
            if planning.straight_reach(SCENE, arm, t, ctx)[1] == 3 + k:
                blockers.append(k)
        assert blockers, f"no obstacle of target {t} blocks the {arm} arm's direct reach"


@pytest.mark.parametrize("t", range(N_TARGETS))
def test_3_other_targets_obstacles_do_not_block_it(t):
    others = [k for k in range(N_OBSTACLES) if k not in own(t)]
    for arm in reaching_arms(t):
        ctx = EMPTY.copy()
        ctx[others] = 1
        assert planning.straight_reach(SCENE, arm, t, ctx)[1] == t
        for k in others:
            single = EMPTY.copy()
            single[k] = 1
            assert planning.straight_reach(SCENE, arm, t, single)[1] == t


def test_targets_need_joints_away_from_their_limits():
    for t in range(N_TARGETS):
        for arm in reaching_arms(t):
            q, _ = planning.solve_ik(arm, SCENE.target_centres[t])
            lower, upper = kin.joint_limits(arm)
            assert np.minimum(q - lower, upper - q).min() > 0.2


def test_swept_segment_follows_the_true_scoop_motion():
    """The contact test sweeps the chord between two steps; the scoop really moves along an
    arc. The arc stays within 1 mm of the chord, far below the object sizes (>= 3 cm), so
    nothing can be passed through between steps."""
    rng = np.random.default_rng(2)
    worst_step, worst_gap = 0.0, 0.0
    for arm in kin.ARMS:
        lower, upper = kin.joint_limits(arm)
        for _ in range(1500):
            q = lower + rng.random(4) * (upper - lower)
            step = rng.choice([-1.0, 1.0], 4) * kin.MAX_JOINT_SPEED * kin.DT
            nxt = np.clip(q + step, lower, upper)
            p0, p1 = kin.scoop_point(arm, q), kin.scoop_point(arm, nxt)
            chord = p1 - p0
            for s in np.linspace(0, 1, 11)[1:-1]:
                p = kin.scoop_point(arm, q + s * (nxt - q))
                u = np.clip(np.dot(p - p0, chord) / max(np.dot(chord, chord), 1e-18), 0, 1)
                worst_gap = max(worst_gap, np.linalg.norm(p - (p0 + u * chord)))
            worst_step = max(worst_step, np.linalg.norm(chord))
    assert worst_gap < 1e-3
    assert worst_step < 2 * SCENE.target_radius     # and steps stay shorter than a target
