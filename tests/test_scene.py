"""Scene: contexts, swept contact, the camera and its events."""
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import compiled
import kinematics as kin
from actor_critic import Expert
from compiled import world
from harness import planning
from scene import (ARM_BLUE, FIRST_OBSTACLE_ID, IMAGE_HEIGHT, IMAGE_WIDTH, N_OBSTACLES, N_TARGETS,
                   NO_CONTACT, OBSTACLE_COLOUR, OPEN_TARGETS, SCENES, Scene, SceneConfig,
                   boxes_beside, change_map, check_context, is_blue)

SCENE = Scene(SceneConfig.preset("open"))   # the facts below are the open scene's geometry
ALL = np.ones(N_OBSTACLES, dtype=np.uint8)
NONE = np.zeros(N_OBSTACLES, dtype=np.uint8)


def test_contexts_are_9_bits_drawn_from_the_run_generator():
    a = [SCENE.sample_context(np.random.default_rng(3)) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])
    rng = np.random.default_rng(4)
    p = SCENE.config.obstacle_prob
    draws = np.array([SCENE.sample_context(rng) for _ in range(6000)])
    assert draws.shape == (6000, 9) and set(np.unique(draws)) <= {0, 1}
    np.testing.assert_allclose(draws.mean(0), p, atol=0.03)
    half = Scene(SceneConfig(obstacle_prob=0.5))
    draws = np.array([half.sample_context(rng) for _ in range(4000)])
    np.testing.assert_allclose(draws.mean(0), 0.5, atol=0.04)
    assert len({d.tobytes() for d in draws}) > 480      # nearly all 512 contexts appear


def test_bad_context_and_config_raise_clear_errors():
    with pytest.raises(ValueError, match="context must have 9 bits"):
        check_context([0, 1, 0])
    with pytest.raises(ValueError, match="context bits must be 0 or 1"):
        check_context([0, 2, 0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="obstacle_prob"):
        SceneConfig(obstacle_prob=1.5)
    for radius in (0.0, -0.04):
        with pytest.raises(ValueError, match="target_radius must be a finite number > 0"):
            SceneConfig(target_radius=radius)
    with pytest.raises(ValueError, match="context must have 9 bits"):
        SCENE.render([1] * 8, np.zeros(3, bool), [])
    home = kin.both_arms_points(0, kin.HOME_ANGLES)
    for touched in (NO_CONTACT, FIRST_OBSTACLE_ID, FIRST_OBSTACLE_ID + 2):
        with pytest.raises(ValueError, match="touched must be a target id"):
            SCENE.touch_event(ALL, touched, home, home)


def test_objects_are_disjoint():
    c, r = SCENE.target_centres, SCENE.target_radius
    for i in range(N_TARGETS):
        for j in range(i + 1, N_TARGETS):
            assert np.linalg.norm(c[i] - c[j]) > 2 * r
        for k in range(N_OBSTACLES):
            nearest = np.clip(c[i], SCENE.box_lo[k], SCENE.box_hi[k])
            assert np.linalg.norm(nearest - c[i]) > r     # no wall touches a sphere
    for k in range(N_OBSTACLES):
        for m in range(k + 1, N_OBSTACLES):
            overlap = np.minimum(SCENE.box_hi[k], SCENE.box_hi[m]) - np.maximum(SCENE.box_lo[k], SCENE.box_lo[m])
            assert np.any(overlap < 0)


def test_swept_contact_does_not_tunnel_through_a_thin_wall():
    k = 1                               # the left target's middle wall
    lo, hi = SCENE.box_lo[k], SCENE.box_hi[k]
    mid = 0.5 * (lo + hi)
    before, after = mid + [0.2, 0, 0], mid - [0.2, 0, 0]   # both endpoints outside, 40 cm jump
    ctx = NONE.copy()
    ctx[k] = 1
    assert SCENE.contact(before, after, ctx) == FIRST_OBSTACLE_ID + k
    assert SCENE.contact(before, after, NONE) == NO_CONTACT   # absent obstacles never touch


def test_first_contact_reports_the_first_object_along_the_segment():
    centre = SCENE.target_centres[0]
    k = 1                                           # wall between the robot and target 0
    wall = 0.5 * (SCENE.box_lo[k] + SCENE.box_hi[k])
    start = wall + (wall - centre)                  # beyond the wall, on the robot's side
    ctx = NONE.copy()
    ctx[k] = 1
    assert SCENE.contact(start, centre, ctx) == FIRST_OBSTACLE_ID + k
    assert SCENE.contact(start, centre, NONE) == 0


def distance_to_objects(points, scene, present):
    """Per point, the distance to the nearest object (<= 0 inside one)."""
    d_sphere = (np.linalg.norm(points[:, None] - scene.target_centres[None], axis=2)
                - scene.target_radius).min(axis=1)
    lo, hi = scene.box_lo[present == 1], scene.box_hi[present == 1]
    gap = np.maximum(np.maximum(lo[None] - points[:, None], points[:, None] - hi[None]), 0.0)
    outside = np.linalg.norm(gap, axis=2)
    depth = np.minimum(points[:, None] - lo[None], hi[None] - points[:, None]).min(axis=2)
    d_box = np.where(outside > 0, outside, -depth).min(axis=1)
    return np.minimum(d_sphere, d_box)


OBJECTS = [(SCENE.target_centres[t], np.full(3, SCENE.target_radius)) for t in range(N_TARGETS)] + [
    (0.5 * (SCENE.box_lo[k] + SCENE.box_hi[k]), 0.5 * (SCENE.box_hi[k] - SCENE.box_lo[k]))
    for k in range(N_OBSTACLES)]


def aimed_segment(obj, offset, direction, before, after):
    """A segment through the point ``offset`` half-sizes from object ``obj``'s centre (inside
    it, or up to 0.4 half-sizes outside), ``before`` m behind and ``after`` m ahead of it."""
    centre, half = OBJECTS[obj]
    anchor = centre + np.asarray(offset) * half
    u = np.asarray(direction) / np.linalg.norm(direction)
    return anchor - before * u, anchor + after * u


SEGMENT = dict(obj=st.integers(0, len(OBJECTS) - 1),
               offset=st.lists(st.floats(-1.4, 1.4), min_size=3, max_size=3),
               direction=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
                   lambda v: np.linalg.norm(v) > 0.1),
               before=st.floats(0.0, 0.05), after=st.floats(0.001, 0.05))


@settings(max_examples=400, deadline=None)
@given(**SEGMENT)
def test_swept_contact_agrees_with_dense_sampling_both_ways(obj, offset, direction, before, after):
    """Contact is reported if and only if the densely sampled segment comes within half a
    sample spacing of some object (segments aimed at the objects, crossing or just missing)."""
    p, q = aimed_segment(obj, offset, direction, before, after)
    hit = SCENE.contact(p, q, ALL)
    n = 4001
    pts = p + np.linspace(0, 1, n)[:, None] * (q - p)
    spacing = np.linalg.norm(q - p) / (n - 1)
    d = distance_to_objects(pts, SCENE, ALL)
    if (d < -1e-12).any():                           # a sample is inside an object
        assert hit != NO_CONTACT
    if hit != NO_CONTACT:                            # the segment really reaches it
        assert d.min() <= 0.5 * spacing + 1e-12


def test_the_aimed_segments_both_cross_and_miss():
    """The property above reaches both of its assertions: segments drawn in its ranges hit
    an object, and miss all, each in a good share of the cases."""
    rng = np.random.default_rng(0)
    hits = []
    for _ in range(400):
        direction = rng.uniform(-1, 1, 3)
        p, q = aimed_segment(int(rng.integers(len(OBJECTS))), rng.uniform(-1.4, 1.4, 3),
                             direction, rng.uniform(0, 0.05), rng.uniform(0.001, 0.05))
        hits.append(SCENE.contact(p, q, ALL) != NO_CONTACT)
    assert 0.25 < np.mean(hits) < 0.9


def target_map(scene, target):
    """The pixels of a target's disc: its switch-on seen with no arm in the picture."""
    off = np.zeros(N_TARGETS, bool)
    on = off.copy()
    on[target] = True
    return change_map(scene.render(NONE, off, []), scene.render(NONE, on, []))


def test_camera_frame_shape_and_blue_arms():
    image = SCENE.render(ALL, np.zeros(3, bool), kin.both_arms_points(0, kin.HOME_ANGLES))
    assert image.shape == (60, 80, 3) and image.dtype == np.uint8
    assert is_blue(image).sum() > 20                    # the arms are drawn, in blue
    for t in range(N_TARGETS):
        assert target_map(SCENE, t).sum() > 30          # each target is visible


def reach_paths():
    """For each target, a planner path (all obstacles present) and the arm that follows it."""
    rng = np.random.default_rng(0)
    out = {}
    for t in range(N_TARGETS):
        # the arm on the target's side first (+y is the robot's right): a failed search
        # takes all its 4,000 nodes
        for arm in sorted(kin.ARMS, key=lambda a: (SCENE.target_centres[t][1] > 0) == (a == "left")):
            path = planning.plan_reach(SCENE, arm, t, ALL, rng)
            if path is not None:
                out[t] = (arm, path)
                break
    return out


def densify(path, step=0.02):
    qs = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        qs += [a + (b - a) * i / n for i in range(1, n + 1)]
    return np.array(qs)


@pytest.fixture(scope="module")
def paths():
    return reach_paths()


def events_rendering_every_step(arm, qs, context):
    """Play a trajectory frame by frame; the target switches on when the scoop touches it."""
    a = kin.ARMS.index(arm)
    on = np.zeros(N_TARGETS, bool)
    frames = [SCENE.render(context, on, kin.both_arms_points(a, qs[0]))]
    events, touched = [], NO_CONTACT
    for prev, q in zip(qs[:-1], qs[1:]):
        hit = SCENE.contact(kin.scoop_point(arm, prev), kin.scoop_point(arm, q), context)
        if 0 <= hit < N_TARGETS:
            on[hit] = True
        frames.append(SCENE.render(context, on, kin.both_arms_points(a, q)))
        change = change_map(frames[-2], frames[-1])
        if change.any():
            events.append((len(frames) - 1, change))
        if hit != NO_CONTACT:
            touched = hit
            break
    return events, touched, len(frames) - 1


def test_touching_each_target_gives_an_event_overlapping_only_its_map(paths):
    assert set(paths) == set(range(N_TARGETS))
    maps = [target_map(SCENE, t) for t in range(N_TARGETS)]
    for t, (arm, path) in paths.items():
        for context in (ALL, NONE):
            events, touched, _ = events_rendering_every_step(arm, densify(path), context)
            assert touched == t
            assert len(events) == 1
            change = events[0][1]
            assert change.sum() > 10
            overlaps = [int((change & m).sum()) for m in maps]
            assert overlaps[t] > 0 and sum(overlaps) == overlaps[t]


def test_event_maps_equal_rendering_only_on_object_state_change(paths):
    """The optimisation (render the two frames around the touch) loses no event."""
    for t, (arm, path) in paths.items():
        qs = densify(path)
        events, touched, last = events_rendering_every_step(arm, qs, ALL)
        a = kin.ARMS.index(arm)
        fast = SCENE.touch_event(ALL, touched, kin.both_arms_points(a, qs[last - 1]),
                                 kin.both_arms_points(a, qs[last]))
        assert [step for step, _ in events] == [last]
        np.testing.assert_array_equal(events[0][1], fast)
        np.testing.assert_array_equal(SCENE.arm_touch_event(ALL, touched, a, qs[last - 1], qs[last]),
                                      fast)


def test_the_step_loops_touch_event_is_the_scenes_in_every_scene():
    """The compiled step loop's touch event (both arms' points computed in its kernel, the
    idle arm at the scene's start posture) is Scene.arm_touch_event, arms over the discs,
    the idle arm in view too (a raised start posture)."""
    rng = np.random.default_rng(3)
    raised = Scene(SceneConfig(home_angles=RAISED))     # the idle arm in view, in front
    for scene in (SCENE, Scene(), raised):
        for _ in range(60):
            a, touched = int(rng.integers(2)), int(rng.integers(3))
            before, after = (rng.uniform(*kin.joint_limits(kin.ARMS[a])) for _ in range(2))
            context = (rng.random(N_OBSTACLES) < 0.5).astype(np.uint8)
            expected = scene.touch_event(context, touched, kin.both_arms_points(a, before, scene.home),
                                         kin.both_arms_points(a, after, scene.home))
            np.testing.assert_array_equal(scene.arm_touch_event(context, touched, a, before, after), expected)
            np.testing.assert_array_equal(
                world.arm_touch_event(scene, context, touched, a, before, after), expected)
    with pytest.raises(ValueError, match="arm must be an arm index"):
        SCENE.arm_touch_event(ALL, 0, 2, before, after)
    with pytest.raises(ValueError, match="q_after must have shape"):
        SCENE.arm_touch_event(ALL, 0, 1, before, after[:3])


RAISED = (-1.0, 0.4, 0.6, 1.0)     # docs/experiments.md, 8h: forearms raised in front


def test_the_start_posture_is_the_scenes_and_is_checked():
    """Each trial starts, and the idle arm rests, at SceneConfig.home_angles (the default:
    kinematics.HOME_ANGLES); a posture outside the joint limits is refused by name."""
    from cgrail import Agent, Config
    scene = Scene(SceneConfig(home_angles=RAISED))
    attempt = Agent(Config(max_steps=3), np.random.default_rng(0), scene, engine=compiled.ENGINE).act(
        Expert(1, -1), np.zeros(N_OBSTACLES, np.uint8), learn=False)
    np.testing.assert_array_equal(attempt.q_trajectory[0], RAISED)
    np.testing.assert_array_equal(Scene().home, kin.HOME_ANGLES)
    left_at_rest = kin.both_arms_points(1, kin.HOME_ANGLES, scene.home)[0]
    np.testing.assert_allclose(left_at_rest[4], kin.scoop_point("left", RAISED), atol=1e-12)
    assert not np.allclose(left_at_rest, kin.home_points("left"))
    with pytest.raises(ValueError, match="home_angles .* within the joint limits"):
        SceneConfig(home_angles=(0.0, 0.0, 0.0, 0.0))        # the elbow's lower limit is 0.096
    with pytest.raises(ValueError, match="home_angles must have shape"):
        SceneConfig(home_angles=(0.0, 0.35, 0.5))
    old = Scene.__new__(Scene)            # a checkpoint of earlier code holds no start posture
    old.__setstate__({k: v for k, v in Scene().__dict__.items() if k not in ("home", "_rest_points")})
    np.testing.assert_array_equal(old.home, kin.HOME_ANGLES)
    q = kin.HOME_ANGLES + 0.1
    np.testing.assert_array_equal(old.arm_touch_event(ALL, 1, 0, kin.HOME_ANGLES, q),
                                  Scene().arm_touch_event(ALL, 1, 0, kin.HOME_ANGLES, q))
    again = pickle.loads(pickle.dumps(scene))  # a pickle holds the config, not what derives from it
    assert "home" not in scene.__getstate__()
    np.testing.assert_array_equal(again.home, RAISED)
    np.testing.assert_array_equal(again.painter_order, scene.painter_order)


def test_moving_arm_without_contact_makes_no_event():
    rng = np.random.default_rng(1)
    for arm in kin.ARMS:
        lower, upper = kin.joint_limits(arm)
        q = kin.HOME_ANGLES.copy()
        qs = [q.copy()]
        while len(qs) < 150:                     # a random walk that touches nothing
            nxt = np.clip(q + rng.normal(0, 0.05, 4), lower, upper)
            if SCENE.contact(kin.scoop_point(arm, q), kin.scoop_point(arm, nxt), ALL) == NO_CONTACT:
                q = nxt
                qs.append(q.copy())
        events, touched, _ = events_rendering_every_step(arm, np.array(qs), ALL)
        moved = np.abs(kin.scoop_point(arm, qs[0]) - kin.scoop_point(arm, qs[-1])).max()
        assert touched == NO_CONTACT and events == [] and moved > 0.02


# -- rules the mutants of scene.py showed untested (docs/mutation.md) --------------------
def pixel_span(n: int):
    """Two different pixel indices below n, in order: a box's first and last row (column)."""
    return st.lists(st.integers(0, n - 1), min_size=2, max_size=2, unique=True).map(sorted)


@settings(max_examples=40, deadline=None)
@given(spans=st.lists(st.tuples(pixel_span(IMAGE_HEIGHT), pixel_span(IMAGE_WIDTH)),
                      min_size=N_OBSTACLES, max_size=N_OBSTACLES),
       bits=st.lists(st.integers(0, 1), min_size=9, max_size=9))
def test_a_box_is_closed_its_faces_on_pixel_centres_painted(spans, bits):
    """A box's footprint includes its faces: boxes whose faces lie exactly on pixel centres
    (anywhere in the frame, any aspect) paint those pixels, the compiled rasteriser too.
    The boxes (tops 0.2-0.28 m) lie above the targets (tops at most 0.06 m)."""
    xs, ys = SCENE.pixel_rows, SCENE.pixel_cols
    boxes = tuple(((xs[r0], ys[c0], 0.1 + 0.01 * k), (xs[r1], ys[c1], 0.2 + 0.01 * k))
                  for k, ((r0, r1), (c0, c1)) in enumerate(spans))
    scene = Scene(SceneConfig.preset("open", boxes=boxes))
    context, off = np.array(bits, np.uint8), np.zeros(N_TARGETS, bool)
    frame = scene.render(context, off, [])
    no_arm = np.empty((0, 5, 3))
    np.testing.assert_array_equal(world.render(scene, context, off, no_arm), frame)
    for touched in range(N_TARGETS):    # boxes above a target hide part of its touch event
        lit = np.arange(N_TARGETS) == touched
        expected = change_map(frame, scene.render(context, lit, []))
        np.testing.assert_array_equal(scene.touch_event(context, touched, [], []), expected)
        np.testing.assert_array_equal(world.touch_event(scene, context, touched, no_arm, no_arm),
                                      expected)
    top = max((k for k in range(N_OBSTACLES) if bits[k]), default=None,
              key=lambda k: boxes[k][1][2])
    if top is not None:                 # the highest box shows its whole closed rectangle
        (r0, r1), (c0, c1) = spans[top]
        assert np.all(frame[r0:r1 + 1, c0:c1 + 1] == OBSTACLE_COLOUR)


def test_painter_order_lists_every_object_once_lowest_top_first():
    for name in SCENES:
        scene = Scene(SceneConfig.preset(name))
        order = scene.painter_order
        assert sorted(order) == list(range(N_TARGETS + N_OBSTACLES))
        tops = [scene.box_hi[i - FIRST_OBSTACLE_ID, 2] if i >= FIRST_OBSTACLE_ID
                else scene.target_centres[i, 2] + scene.target_radius for i in order]
        assert tops == sorted(tops)


def test_change_map_marks_every_changed_pixel_not_blue_in_either_frame():
    rng = np.random.default_rng(5)
    before = rng.integers(0, 256, (IMAGE_HEIGHT, IMAGE_WIDTH, 3), dtype=np.uint8)
    after = before.copy()
    lower, raise_, blue = (rng.random((IMAGE_HEIGHT, IMAGE_WIDTH)) < 0.2 for _ in range(3))
    after[lower] = before[lower] // 2                 # every channel darker (or 0 unchanged)
    after[raise_] = before[raise_] // 2 + 128         # brighter
    after[blue] = ARM_BLUE
    expected = np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH), bool)
    for r in range(IMAGE_HEIGHT):
        for k in range(IMAGE_WIDTH):
            expected[r, k] = (tuple(before[r, k]) != tuple(after[r, k])
                              and tuple(before[r, k]) != tuple(ARM_BLUE)
                              and tuple(after[r, k]) != tuple(ARM_BLUE))
    for a, b in ((before, after), (after, before)):   # symmetric: darker and brighter count
        np.testing.assert_array_equal(change_map(a, b), expected)
    assert expected[lower & ~raise_ & ~blue].any()
    with pytest.raises(ValueError, match="frames must be two equal"):
        change_map(before[..., :2], after[..., :2])
    four = np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH, 4), np.uint8)
    with pytest.raises(ValueError, match="frames must be two equal"):
        change_map(four, four)
    taller = np.zeros((IMAGE_HEIGHT + 1, IMAGE_WIDTH, 3), np.uint8)
    for a, b in ((before, taller), (taller, before)):
        with pytest.raises(ValueError, match="frames must be two equal"):
            change_map(a, b)


def test_check_context_rejects_a_bit_above_one_even_as_uint8():
    for bad in (np.array([0, 2, 0, 0, 0, 0, 0, 0, 0], np.uint8), np.full(9, 7, np.uint8)):
        with pytest.raises(ValueError, match="context bits must be 0 or 1"):
            check_context(bad)
    with pytest.raises(ValueError, match="context must have 9 bits"):
        check_context(np.zeros(N_OBSTACLES + 1, np.uint8))
    assert check_context(NONE) is NONE and check_context(ALL) is ALL   # the fast path


def test_each_targets_left_box_lies_left_of_its_right_box():
    """Bit 3 t + side names the side as the camera sees it (columns along +y): the mirrored
    right target of the pie gets its boxes in mirrored order."""
    for name in SCENES:
        scene = Scene(SceneConfig.preset(name))
        y = (scene.box_lo[:, 1] + scene.box_hi[:, 1]) / 2
        for t in range(N_TARGETS):
            assert y[3 * t] < y[3 * t + 2], (name, t)


def test_every_box_lies_beside_its_own_target_in_every_scene():
    """Boxes 3 t .. 3 t + 2 belong to target t: all their corners within 12 cm of its centre."""
    for name in SCENES:
        scene = Scene(SceneConfig.preset(name))
        for k in range(N_OBSTACLES):
            lo, hi = scene.box_lo[k], scene.box_hi[k]
            corners = np.array([[(lo, hi)[(i >> d) & 1][d] for d in range(3)] for i in range(8)])
            far = np.linalg.norm(corners - scene.target_centres[k // 3], axis=1).max()
            assert far < 0.12, (name, k, far)


def test_a_segment_starting_inside_a_target_touches_it_first():
    """Inside a sphere at the start is a contact at t = 0, before any box it then enters."""
    for k in range(N_OBSTACLES):
        target = SCENE.target_centres[k // 3]
        box_centre = (SCENE.box_lo[k] + SCENE.box_hi[k]) / 2
        assert SCENE.contact(target, box_centre, ALL) == k // 3
        assert SCENE.contact(box_centre, target, ALL) == FIRST_OBSTACLE_ID + k


@pytest.mark.parametrize("call,message", [
    (lambda: SCENE.contact(np.zeros(2), np.zeros(3), NONE), r"p_from must have shape \(3,\)"),
    (lambda: SCENE.contact(np.zeros(3), np.zeros(5), NONE), r"p_to must have shape \(3,\)"),
    (lambda: SCENE.contact(np.zeros(1), np.zeros(3), NONE), r"p_from must have shape \(3,\)"),
    (lambda: SCENE.contact([0, np.nan, 0], np.zeros(3), NONE), "p_from must be finite"),
    (lambda: SCENE.contact("abc", np.zeros(3), NONE), "p_from must be numbers of shape"),
    (lambda: SCENE.render(NONE, np.zeros(3, bool), [np.zeros((4, 3))]),
     r"arm_points_list must have shape \(N, 5, 3\)"),
    (lambda: SCENE.render(NONE, np.zeros(3, bool), [np.full((5, 3), np.inf)]),
     "arm_points_list must be finite"),
    (lambda: SCENE.render(NONE, [2, 0.5, np.nan], []),
     r"targets_on must be 3 switches \(True/False or 0/1\), got \[2.0, 0.5, nan\]"),
    (lambda: SCENE.render(NONE, ["yes", "no", ""], []), "targets_on must be 3 switches"),
    (lambda: SCENE.render(NONE, [True, False], []), r"targets_on must have 3 entries"),
    (lambda: SCENE.touch_event(NONE, 1.5, [], []), "touched must be a target id"),
    (lambda: SCENE.touch_event(NONE, 0, np.zeros((5, 2)), []), "arms_before must have shape"),
    (lambda: SCENE.image_position(np.zeros(2)), r"point must have shape \(3,\)"),
    (lambda: SCENE.image_distance(np.zeros(3), (1.0, np.nan)), "pixel must be finite"),
    (lambda: SCENE.sample_context(3), "rng must be a numpy.random.Generator"),
    (lambda: Scene("pie"), "config must be a SceneConfig"),
    (lambda: is_blue(np.zeros((4, 4))), r"image must be RGB, of shape \(\.\.\., 3\)"),
    (lambda: change_map(np.zeros((4, 4, 3)), np.zeros((4, 5, 3))), "frames must be two equal"),
    (lambda: boxes_beside(np.zeros((3, 2))), r"target_centres must have shape \(N, 3\)"),
    (lambda: boxes_beside(OPEN_TARGETS, side_size=(0.05, np.nan, 0.05)), "side_size must be finite"),
    (lambda: SceneConfig(obstacle_prob=np.nan), r"obstacle_prob must be a number in \[0, 1\], got nan"),
    (lambda: SceneConfig(obstacle_prob="0.2"), r"obstacle_prob must be a number in \[0, 1\], got '0.2'"),
    (lambda: SceneConfig(target_radius=np.inf), "target_radius must be a finite number > 0"),
    (lambda: SceneConfig(target_centres=((0, 0, np.nan),) * 3), "target_centres must be finite"),
    (lambda: SceneConfig(camera_x_range=(0.1, -0.1)), "camera_x_range must be .low, high. with low < high"),
    (lambda: SceneConfig.preset("pie", radius=1), r"unknown field\(s\) of SceneConfig: \['radius'\]"),
    (lambda: SceneConfig.preset("moon"), "scene must be one of"),
])
def test_public_functions_refuse_bad_shapes_and_values_by_name(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_the_checked_doors_still_take_what_they_took():
    assert SCENE.contact((0.0, 0.0, 0.0), [0.0, 0.0, 0.0], [0] * 9) == NO_CONTACT
    home = kin.both_arms_points(0, kin.HOME_ANGLES)
    assert SCENE.render(NONE, [False] * 3, home).shape == (IMAGE_HEIGHT, IMAGE_WIDTH, 3)
    assert SCENE.render(NONE, [False] * 3, np.stack(home)).shape == (IMAGE_HEIGHT, IMAGE_WIDTH, 3)
    lit = SCENE.render(NONE, [0, 1, 0], home)               # 0/1 read as switches
    np.testing.assert_array_equal(lit, SCENE.render(NONE, np.array([False, True, False]), home))
    assert SCENE.touch_event(NONE, np.int64(1), home, home).any()
    assert len(boxes_beside([list(c) for c in OPEN_TARGETS])) == N_OBSTACLES
