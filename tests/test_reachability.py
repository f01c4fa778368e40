"""The structural analysis: does a scene pose a context-dependent task at all?

The flood fill is checked against the forward kinematics (its grid), the RRT planner (an
independent search) and the two scenes' required properties.
"""
import numpy as np
import pytest

import kinematics as kin
import planning
import reachability as R
from scene import N_OBSTACLES, Scene, SceneConfig

OPEN, PIE = Scene(SceneConfig.preset("open")), Scene(SceneConfig.preset("pie"))
ALL = np.ones(N_OBSTACLES, np.uint8)
SIDE_TARGETS = ((0, "left"), (2, "right"))


def test_the_grid_is_home_aligned_and_its_points_are_the_forward_kinematics():
    values, home, points = R.joint_grid("right")
    dims = [v.size for v in values]
    np.testing.assert_allclose([v[i] for v, i in zip(values, home)], kin.HOME_ANGLES, atol=1e-12)
    chain = kin.arm_chain("right")
    for v, lo, hi in zip(values, chain.lower, chain.upper):
        assert lo - 1e-12 <= v.min() < lo + R.GRID_STEP and hi - R.GRID_STEP < v.max() <= hi + 1e-12
        np.testing.assert_allclose(np.diff(v), R.GRID_STEP)
    rng = np.random.default_rng(0)
    for _ in range(500):
        idx = [int(rng.integers(d)) for d in dims]
        q = np.array([v[i] for v, i in zip(values, idx)])
        np.testing.assert_allclose(points[np.ravel_multi_index(idx, dims)],
                                   kin.scoop_point("right", q), atol=1e-12)


def test_open_scene_every_target_reachable_with_all_nine_boxes_so_bandits_ceiling_is_100():
    for t in range(3):
        assert any(R.flood_fill(OPEN, arm, ALL, stop_at=t).reachable(t) for arm in kin.ARMS)
    assert all(c["context_blind"] == 1.0 for c in R.ceilings(OPEN))


@pytest.mark.parametrize("t,arm", SIDE_TARGETS)
def test_pie_side_targets_are_sealed_by_their_own_boxes_and_open_with_any_one_absent(t, arm):
    other = kin.ARMS[1 - kin.ARMS.index(arm)]
    sealed = R.context_of(t, (1, 1, 1), 0)              # its own three, nothing else
    assert not R.flood_fill(PIE, arm, sealed).reachable(t)
    assert not R.flood_fill(PIE, other, R.context_of(t, (0, 0, 0), 0)).reachable(t)
    for absent in range(3):
        own = tuple(int(i != absent) for i in range(3))
        assert R.flood_fill(PIE, arm, R.context_of(t, own, 1), stop_at=t).reachable(t)


@pytest.mark.parametrize("t,arm", SIDE_TARGETS)
def test_pie_side_targets_are_never_blocked_by_other_targets_boxes(t, arm):
    for own in R.combinations():
        alone = R.flood_fill(PIE, arm, R.context_of(t, own, 0), stop_at=t).reachable(t)
        crowded = R.flood_fill(PIE, arm, R.context_of(t, own, 1), stop_at=t).reachable(t)
        assert alone == crowded == (own != (1, 1, 1))


def test_pie_ceilings_at_its_presence_probability():
    p = PIE.config.obstacle_prob
    for c in R.ceilings(PIE):
        if c["target"] == 1:                             # the centre: as in the default scene
            assert c["context_blind"] == pytest.approx(1.0)
            continue
        assert c["context_blind"] == pytest.approx(1 - p)          # one box must be crossed
        assert c["context_aware"] == pytest.approx(1 - p ** 3)     # all but the sealed context


def test_ceiling_values_from_reachable_combinations():
    everything = R.combinations()
    assert R.ceiling_values(everything, 0.3) == (1.0, pytest.approx(1.0))
    assert R.ceiling_values([(0, 0, 0)], 0.3) == (pytest.approx(0.7 ** 3), pytest.approx(0.7 ** 3))
    assert R.ceiling_values([], 0.3) == (0.0, 0.0)


def test_the_flood_fill_agrees_with_the_planner_on_the_pie():
    """Where the RRT finds a path, the flood fill must say reachable; it finds the open
    single-box contexts and nothing in the sealed one."""
    rng = np.random.default_rng(1)
    t, arm = 0, "left"
    for own in ((1, 1, 1), (0, 1, 1), (1, 0, 0)):
        context = R.context_of(t, own, 1)
        path = planning.plan_reach(PIE, arm, t, context, rng, max_nodes=3000)
        found = path is not None and planning.path_contact(PIE, arm, path, context) == t
        assert found == (own != (1, 1, 1))
        assert R.flood_fill(PIE, arm, context).reachable(t) == found


def test_the_command_refuses_an_unknown_scene(capsys):
    assert R.main(["--scene", "nowhere"]) == 2
    assert "--scene must be one of" in capsys.readouterr().err
