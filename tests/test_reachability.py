"""The structural analysis: does a scene pose a context-dependent task at all?

The flood fill is checked against the forward kinematics (its grid), the RRT planner (an
independent search) and the two scenes' required properties.
"""
import json

import numpy as np
import pytest

import kinematics as kin
from harness import analysis, experiment, planning
from harness import reachability as R
from scene import N_OBSTACLES, SCENES, Scene, SceneConfig

OPEN, PIE = Scene(SceneConfig.preset("open")), Scene(SceneConfig.preset("pie"))
ALL = np.ones(N_OBSTACLES, np.uint8)
SIDE_TARGETS = ((0, "left"), (2, "right"))


def test_the_grid_is_home_aligned_and_its_points_are_the_forward_kinematics():
    raised = (-1.0, 0.4, 0.6, 1.0)        # another scene's start posture: its grid is its own
    values, home = R.joint_grid("left", R.GRID_STEP, raised)[:2]
    np.testing.assert_allclose([v[i] for v, i in zip(values, home)], raised, atol=1e-12)
    assert R.known_ceilings(SceneConfig(home_angles=raised)) is None   # nobody analysed it
    values, home, points = R.joint_grid("right")
    dims = [v.size for v in values]
    np.testing.assert_allclose([v[i] for v, i in zip(values, home)], kin.HOME_ANGLES, atol=1e-12)
    for v, lo, hi in zip(values, *kin.joint_limits("right")):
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
    found = R.ceilings(OPEN)
    assert all(c["context_blind"] == 1.0 for c in found)
    assert found == R.known_ceilings(OPEN.config)       # the committed store holds the same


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


@pytest.mark.long(5)
def test_pie_ceilings_at_its_presence_probability():
    p = PIE.config.obstacle_prob
    found = R.ceilings(PIE)
    assert found == R.known_ceilings(PIE.config)        # the committed store holds the same
    for c in found:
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


@pytest.mark.long(10)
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


@pytest.mark.parametrize("name", sorted(SCENES))
def test_the_store_holds_every_named_scene_as_its_preset_makes_it(name):
    """A named scene whose settings changed without ``python -m harness.reachability --scene NAME`` would
    be recomputed by every run: this test says so first."""
    assert R.known_ceilings(SceneConfig.preset(name)) is not None, \
        f"run python -m harness.reachability --scene {name} to store its ceilings"


def test_a_run_reuses_the_stored_ceilings_and_computes_those_of_an_unanalysed_scene(
        tmp_path, monkeypatch):
    computed = []
    monkeypatch.setattr(R, "ceilings", lambda scene: computed.append(scene.config) or ["new"])
    store = str(tmp_path / "ceilings.json")
    main = SceneConfig()
    rows = [R.ceiling_row(0, [(0, 0, 0), (0, 1, 0)], main.obstacle_prob)]
    R.remember_ceilings("main", main, rows, path=store)
    assert R.scene_ceilings(main, path=store) == rows and computed == []
    # The same geometry, another presence probability: the stored reachable combinations
    # at the new p, no flood fill.
    other = SceneConfig(obstacle_prob=0.3)
    assert R.scene_ceilings(other, path=store) == [R.ceiling_row(0, [(0, 0, 0), (0, 1, 0)], 0.3)]
    assert computed == []
    moved = SceneConfig(target_radius=0.05)              # another geometry: computed
    assert R.scene_ceilings(moved, path=store) == ["new"] and computed == [moved]
    assert R.known_ceilings(main, step=R.GRID_STEP / 2, path=store) is None   # the step too
    assert R.scene_ceilings(main, path=str(tmp_path / "none.json")) == ["new"]  # no store


@pytest.mark.parametrize("name", sorted(SCENES))
def test_a_stored_scene_at_its_own_probability_gives_its_stored_ceilings_from_its_combinations(name):
    """The ceilings worked out from the stored combinations are the stored ones, bit for bit."""
    entry = R.read_known_ceilings()[name]
    for row in entry["ceilings"]:
        own = [tuple(int(b) for b in combo) for combo in row["reachable_with"]]
        assert R.ceiling_row(row["target"], own, entry["scene"]["obstacle_prob"]) == row


def test_a_results_folder_keeps_its_ceilings_and_names_the_scene_they_belong_to(
        tmp_path, monkeypatch):
    exp = experiment.Experiment(systems=("bandit",), seeds=(0,), trials=1, checkpoint_every=1,
                                eval_every=1, eval_trials=1)
    monkeypatch.setattr(R, "ceilings", lambda scene: pytest.fail("the main scene is stored"))
    found = analysis.scene_ceilings(str(tmp_path), exp)
    assert found == R.known_ceilings(SceneConfig())
    held = json.loads((tmp_path / "reachability.json").read_text())
    assert held == {"scene": R.scene_key(SceneConfig()), "grid_step": R.GRID_STEP,
                    "ceilings": found}


def test_the_command_refuses_an_unknown_scene(capsys):
    assert R.main(["--scene", "nowhere"]) == 2
    assert "--scene must be one of" in capsys.readouterr().err


def test_the_flood_starts_from_the_scenes_own_start_posture():
    """A flood from kinematics.HOME instead of the scene's home_angles passed the whole suite
    and the golden log (issue 42's surviving mutant). A box walls the default posture's scoop
    in: flooded from there nothing is reached; a scene whose arm starts elsewhere, beside
    the same box, reaches the centre target."""
    scoop = kin.scoop_point("left", kin.HOME_ANGLES)
    walls = list(SceneConfig().boxes)
    walls[0] = (tuple(scoop - 0.03), tuple(scoop + 0.03))       # a 6 cm box around it
    only_it = np.zeros(N_OBSTACLES, np.uint8)
    only_it[0] = 1
    walled = R.flood_fill(Scene(SceneConfig(boxes=tuple(walls))), "left", only_it, stop_at=1)
    assert walled.free_nodes == 1 and not any(walled.touches)
    elsewhere = SceneConfig(boxes=tuple(walls), home_angles=(-0.5, 0.5, 0.5, 1.0))
    assert not np.allclose(kin.scoop_point("left", np.array(elsewhere.home_angles)), scoop, atol=0.1)
    assert R.flood_fill(Scene(elsewhere), "left", only_it, stop_at=1).reachable(1)
