"""The reaching scene: three target spheres, nine box obstacles, contact and the camera.

What is modelled (paper, section V-A "Environment and task"): three spherical targets in
front of the iCub, left / centre / right (goal 1 of the paper is the left one), and up to
nine box obstacles, three per target, named left, middle and right as the robot sees them
(where each one is depends on the scene: in the sealed one, the parts of the target that the
arms reach, the left box the leftmost; in the open one, beside the target, the middle one
between it and the robot; in the pie, the left target's left box covers the outer third of
its cap, its middle and right boxes the inner part, low and high; the right target's right
box its outer third, its left and middle boxes the inner part, high and low; the centre
target's boxes as in the open scene). All objects are anchored. A touched target "switches on"
(turns green). A fixed camera sees the whole scene (section IV-B.2 and Appendix): here a
top-down orthographic rasteriser producing an 80x60 RGB image, the arms drawn in blue
(:meth:`Scene.render`, numpy masks in the painter's order).

Three named scenes (``SCENES``, ``SceneConfig.preset``, docs/scenes.md): ``sealed``, the
main one (``SceneConfig()``), where every target is reachable by both arms, sealed by its
three boxes together and open with any one of them absent, so no context-blind policy
succeeds everywhere; ``open``, small boxes beside each target, where one path reaches a
target in every context; and ``pie``, where the side targets are sealed but reachable by
one arm only (``harness/reachability.py`` computes these facts).

Gymnasium-style summary of one trial (the agent drives it, see ``cgrail.py``):

- **Observation.** Low-level features ``f_s``: the 4 joint angles of the acting arm.
  High-level contextual features ``f_phi``: the 9-bit obstacle presence vector (bit
  ``3 * target + side``, side 0 = left, 1 = middle, 2 = right). Vision: the 80x60 camera
  frame; its change map between two consecutive frames, outside blue (arm) pixels, is the
  event that goal discovery and goal matching read.
- **Action.** 4 commands in [0, 1], mapped to joint velocities in
  ``[-MAX_JOINT_SPEED, +MAX_JOINT_SPEED]`` and integrated over ``DT`` (``kinematics.py``).
- **Reward.** Not part of the scene: the agent's goal matching turns the event into
  +1 (selected goal achieved); an obstacle hit gives -1, a time-out -0.5, anything else 0.
- **Start.** Both arms at the scene's start posture (``home_angles``; the paper gives none),
  every target off; the context is drawn at the
  start of each trial: each obstacle present independently with ``obstacle_prob`` (0.15 in
  the sealed and pie scenes, 0.25 in the open one; docs/deviations.md says why).
- **Episode end.** As soon as the scoop point touches any object (a target or a present
  obstacle), or after ``max_steps`` (700) steps. Contact is swept: the segment the scoop
  point moved along in the step is tested against each sphere and each present box
  (:meth:`Scene.contact`), so that no step tunnels through a thin box.

Geometry (positions in metres, robot frame: z up, -x in front, +y to the robot's right)
is set in :class:`SceneConfig`; docs/deviations.md says why these values.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import checks as check
import kinematics as kin

N_TARGETS = 3
SIDES = ("left", "middle", "right")
N_OBSTACLES = N_TARGETS * len(SIDES)
TARGET_NAMES = ("left", "centre", "right")
NO_CONTACT = -1          # _first_contact(): nothing touched
# Object ids returned by _first_contact(): 0..2 targets, 3..11 obstacles (3 + obstacle index).
FIRST_OBSTACLE_ID = N_TARGETS

IMAGE_WIDTH, IMAGE_HEIGHT = 80, 60
BACKGROUND = np.array([235, 235, 228], dtype=np.uint8)
OBSTACLE_COLOUR = np.array([150, 110, 70], dtype=np.uint8)
TARGET_OFF = np.array([210, 40, 40], dtype=np.uint8)
TARGET_ON = np.array([40, 190, 60], dtype=np.uint8)
ARM_BLUE = np.array([30, 60, 230], dtype=np.uint8)


def boxes_beside(target_centres, middle_offset=(0.05, 0.02, -0.05), middle_size=(0.02, 0.05, 0.05),
                 side_offset=(0.02, 0.065, -0.03), side_size=(0.05, 0.02, 0.05)) -> tuple:
    """The open scene's 9 boxes, placed next to each target on the side the arm comes from.

    Offsets are (towards the robot +x, sideways, z) from the target's centre, sizes (x, y, z)
    extents, in metres. The middle box lies between the robot and the target (shifted
    ``middle_offset[1]`` towards the midline y = 0, not sideways for the centre target); the
    left / right boxes ``side_offset[1]`` to either side. Returns 9 (lo, hi) corner pairs in
    bit order (3 * target + side).
    """
    target_centres = check.array("target_centres", target_centres, (None, 3), "x, y, z each")
    for name, value in (("middle_offset", middle_offset), ("middle_size", middle_size),
                        ("side_offset", side_offset), ("side_size", side_size)):
        check.array(name, value, (3,), "x, y, z in metres")
    boxes = []
    for centre in target_centres:
        towards_midline = -np.sign(centre[1])            # 0 for the centre target
        dx, inner, dz = middle_offset
        mids = {"left": (centre + (side_offset[0], -side_offset[1], side_offset[2]), side_size),
                "middle": (centre + (dx, inner * towards_midline, dz), middle_size),
                "right": (centre + (side_offset[0], side_offset[1], side_offset[2]), side_size)}
        for side in SIDES:
            mid, size = mids[side]
            half = 0.5 * np.asarray(size, float)
            boxes.append((tuple(map(float, mid - half)), tuple(map(float, mid + half))))
    return tuple(boxes)


OPEN_TARGETS = ((-0.29, -0.19, 0.02),   # left: goal 1 of the paper
                   (-0.21, 0.00, -0.04),   # centre
                   (-0.29, 0.19, 0.02))    # right


def mirrored_boxes(left_boxes, centre_boxes) -> tuple:
    """9 boxes of a left/right-symmetric scene: the left target's three given, the centre
    target's, and the right target's mirrored in y (its left and right boxes swap places, so
    that "left" stays on the robot's left)."""
    mirror = lambda lo, hi: ((lo[0], -hi[1], lo[2]), (hi[0], -lo[1], hi[2]))  # noqa: E731
    return tuple(left_boxes) + tuple(centre_boxes) + tuple(mirror(*box) for box in left_boxes[::-1])


def _pie_boxes(left_boxes) -> tuple:
    """The pie's 9 boxes: the left target's three given, the centre target's as in the
    open scene, the right target's mirrored."""
    return mirrored_boxes(left_boxes, boxes_beside(OPEN_TARGETS)[3:6])


# The "pie" (docs/results.md): each side target at the edge of its arm's reachable shell,
# its three boxes each covering about a third of the reachable cap and cutting 13 mm into
# the sphere, meeting near the usual approach (y = -0.11, z = 0.205 on the left). With all
# three present the target cannot be reached; with any one or two present an opening is left.
PIE_LEFT_BOXES = (((-0.365, -0.175, 0.150), (-0.325, -0.110, 0.260)),   # "left": outer, tall
                  ((-0.365, -0.110, 0.150), (-0.325, -0.060, 0.205)),   # "middle": inner, low
                  ((-0.365, -0.110, 0.205), (-0.325, -0.060, 0.260)))   # "right": inner, high
PIE_TARGETS = ((-0.392, -0.12, 0.208), OPEN_TARGETS[1], (-0.392, 0.12, 0.208))

# The "sealed" scene (docs/scenes.md): every target reachable by both arms, as in the paper
# (section IV-B.5), and sealed by its three boxes together. Each target sits where the two
# arms reach different parts of it: the centre one just beyond both arms' reach, straight
# ahead and 25 degrees down, so that each arm reaches the cap facing its shoulder (the two
# caps share a band in the middle); the left one close to the left shoulder, where the left
# arm reaches only its far side and the right arm, across the body, only its inner side.
SEALED_TARGETS = ((-0.22, -0.14, 0.22), (-0.3373, 0.0, 0.0229), (-0.22, 0.14, 0.22))
SEALED_LEFT_BOXES = (((-0.270, -0.185, 0.175), (-0.230, -0.156, 0.259)),  # "left": far side, outer strip (left arm)
                     ((-0.270, -0.156, 0.175), (-0.230, -0.092, 0.259)),  # "middle": far side, inner part (left arm)
                     ((-0.232, -0.145, 0.175), (-0.172, -0.092, 0.259)))  # "right": inner side (right arm)
SEALED_CENTRE_BOXES = (((-0.345, -0.050, -0.010), (-0.288, -0.020, 0.0625)),  # "left": the left arm's own part
                       ((-0.345, -0.020, -0.010), (-0.288, 0.020, 0.0625)),   # "middle": reached by both arms
                       ((-0.345, 0.020, -0.010), (-0.288, 0.050, 0.0625)))    # "right": the right arm's


@dataclass(frozen=True)
class SceneConfig:
    """Free parameters of the scene (not given by the paper; see docs/deviations.md).

    ``SceneConfig()`` is the main scene, "sealed"; ``SceneConfig.preset(name)`` any of SCENES.
    """
    target_centres: tuple = SEALED_TARGETS
    target_radius: float = 0.04
    # The 9 obstacle boxes as (lo, hi) corners in bit order 3 * target + side (left, middle,
    # right), in metres.
    boxes: tuple = mirrored_boxes(SEALED_LEFT_BOXES, SEALED_CENTRE_BOXES)
    obstacle_prob: float = 0.15      # probability that an obstacle is present in a trial
    # Camera: top-down orthographic view of this rectangle (x rows, y columns).
    camera_x_range: tuple = (-0.48, 0.02)
    camera_y_range: tuple = (-0.36, 0.36)
    # Both arms' start posture, each trial (shoulder pitch, roll, yaw, elbow; rad): the
    # arms hanging by the sides (kinematics.HOME_ANGLES) unless a scene says otherwise; the
    # arm that does not act rests there (docs/experiments.md, 8h: it sets the far arm's path).
    home_angles: tuple = kin.HOME

    def __post_init__(self):
        """Every field checked where it is made: a ValueError names the field, the value and
        what is allowed."""
        check.array("target_centres", self.target_centres, (N_TARGETS, 3), "3 (x, y, z) centres")
        check.number("target_radius", self.target_radius, 0.0, low_open=True)
        corners = check.array("boxes", self.boxes, (N_OBSTACLES, 2, 3),
                              f"{N_OBSTACLES} (lo, hi) pairs of (x, y, z) corners")
        if not np.all(corners[:, 1] > corners[:, 0]):
            raise ValueError("boxes: every hi corner must exceed its lo corner in x, y and z")
        check.number("obstacle_prob", self.obstacle_prob, 0.0, 1.0)
        home = check.array("home_angles", self.home_angles, (kin.N_JOINTS,),
                           "4 joint angles (shoulder pitch, roll, yaw, elbow) in rad")
        lower, upper = kin.joint_limits(kin.ARMS[0])   # both arms have the same limits
        if np.any(home < lower) or np.any(home > upper):
            raise ValueError(f"home_angles {self.home_angles!r} must lie within the joint "
                             f"limits {np.round(lower, 3).tolist()} .. "
                             f"{np.round(upper, 3).tolist()}")
        for name in ("camera_x_range", "camera_y_range"):
            low, high = check.array(name, getattr(self, name), (2,), "low, high in metres")
            if not low < high:
                raise ValueError(f"{name} must be (low, high) with low < high, "
                                 f"got {getattr(self, name)!r}")

    @classmethod
    def preset(cls, name: str, **overrides) -> "SceneConfig":
        """A named scene (``SCENES``), optionally with some fields changed."""
        check.choice("scene", name, tuple(SCENES))
        check.known_fields(cls, overrides)
        return cls(**{**SCENES[name], **overrides})


# The named scenes (docs/scenes.md): "sealed", the main one, where every target is sealed by
# its three boxes together and a context-blind path serves at most 85% of the contexts;
# "open", where one context-blind path reaches every target in every context; "pie", where
# only the side targets are sealed, each reachable by one arm.
MAIN_SCENE = "sealed"
SCENES = {
    "sealed": {},
    "open": dict(target_centres=OPEN_TARGETS, boxes=boxes_beside(OPEN_TARGETS), obstacle_prob=0.25),
    "pie": dict(target_centres=PIE_TARGETS, boxes=_pie_boxes(PIE_LEFT_BOXES), obstacle_prob=0.15),
}


class Scene:
    """The scene's objects (target spheres, obstacle boxes) and its camera, as arrays."""

    def __init__(self, config: SceneConfig | None = None):
        if config is not None and not isinstance(config, SceneConfig):
            raise ValueError(f"config must be a SceneConfig (or None: the default scene), "
                             f"got {config!r}")
        self.config = config or SceneConfig()
        c = self.config
        self.target_centres = np.array(c.target_centres, dtype=float)
        self.target_radius = float(c.target_radius)
        boxes = np.array(c.boxes, dtype=float)
        self.box_lo = boxes[:, 0].copy()
        self.box_hi = boxes[:, 1].copy()
        self.home = np.array(c.home_angles, dtype=float)   # each trial's start posture
        self.home.setflags(write=False)
        # The camera: world x of each pixel row, y of each column (the pixels' centres), and
        # the painter's order (object ids, the lowest top surface first: the top-down camera
        # sees the highest one).
        self.pixel_rows, self.pixel_cols = _pixel_centres(c.camera_x_range, c.camera_y_range)
        tops = [(self.box_hi[k, 2], "box", k) for k in range(N_OBSTACLES)]
        tops += [(self.target_centres[t, 2] + self.target_radius, "target", t)
                 for t in range(N_TARGETS)]
        self.painter_order = np.array([k + (FIRST_OBSTACLE_ID if kind == "box" else 0)
                                       for _, kind, k in sorted(tops)])   # object ids
        # The objects as Python floats, for the contact test's scalar arithmetic.
        self._spheres = [tuple(centre) for centre in self.target_centres.tolist()]
        self._boxes = list(zip(self.box_lo.tolist(), self.box_hi.tolist()))

    def __getstate__(self):          # a checkpoint holds the settings; the arrays follow
        return {"config": self.config}

    def __setstate__(self, state):
        self.__init__(state["config"])

    # -- contexts -------------------------------------------------------------------------
    def sample_context(self, rng: np.random.Generator) -> np.ndarray:
        """The 9 presence bits of a new trial, each 1 with ``obstacle_prob``."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {rng!r}")
        return (rng.random(N_OBSTACLES) < self.config.obstacle_prob).astype(np.uint8)

    # -- where things are seen ---------------------------------------------------------
    def image_position(self, point) -> tuple[float, float]:
        """(row, column) of a world point seen by the top-down camera (pixel units)."""
        x, y, _ = check.array("point", point, (3,), "x, y, z in metres")
        (x0, x1), (y0, y1) = self.config.camera_x_range, self.config.camera_y_range
        return ((x - x0) * IMAGE_HEIGHT / (x1 - x0) - 0.5,
                (y - y0) * IMAGE_WIDTH / (y1 - y0) - 0.5)

    def image_distance(self, point, pixel: tuple[float, float]) -> float:
        """Distance in pixels between a world point, as the camera sees it, and a pixel."""
        row, col = self.image_position(point)
        pixel_row, pixel_col = check.array("pixel", pixel, (2,), "row, column")
        return math.hypot(row - pixel_row, col - pixel_col)

    # -- contact --------------------------------------------------------------------------
    def contact(self, p_from, p_to, context) -> int:
        """Id of the first object the scoop point touches moving from p_from to p_to: a
        target 0..2, an obstacle FIRST_OBSTACLE_ID + k for a present obstacle k, or
        NO_CONTACT (-1). The segment is swept, so that a step never tunnels through a box."""
        return self.first_contact(check.array("p_from", p_from, (3,), "x, y, z in metres"),
                                  check.array("p_to", p_to, (3,), "x, y, z in metres"),
                                  check_context(context))

    def first_contact(self, p_from: np.ndarray, p_to: np.ndarray, present: np.ndarray) -> int:
        """:meth:`contact` of inputs already checked (the step loop's own arrays)."""
        p, q = p_from.tolist(), p_to.tolist()
        first_t, first = 2.0, NO_CONTACT          # 2.0: beyond the segment's end
        for i, centre in enumerate(self._spheres):
            t = segment_hits_sphere(p, q, centre, self.target_radius)
            if t < first_t:
                first_t, first = t, i
        for k, (lo, hi) in enumerate(self._boxes):
            if present[k]:
                t = segment_hits_box(p, q, lo, hi)
                if t < first_t:
                    first_t, first = t, FIRST_OBSTACLE_ID + k
        return first

    # -- camera ---------------------------------------------------------------------------
    def render(self, context, targets_on, arm_points_list) -> np.ndarray:
        """The 60x80 RGB camera frame: the present obstacles and the targets in the
        painter's order, then the arms in blue.

        ``arm_points_list``: for each arm, its (5, 3) points (``kinematics.arm_points``: 4
        joint origins and the scoop), drawn as thick segments and a scoop disc.
        """
        context = check_context(context)
        targets_on = check_targets_on(targets_on)
        arms = check_arm_points("arm_points_list", arm_points_list)
        x, y = np.meshgrid(self.pixel_rows, self.pixel_cols, indexing="ij")  # each pixel's centre
        image = np.empty((IMAGE_HEIGHT, IMAGE_WIDTH, 3), dtype=np.uint8)
        image[:] = BACKGROUND
        for obj in self.painter_order:
            if obj >= FIRST_OBSTACLE_ID:
                k = obj - FIRST_OBSTACLE_ID
                if context[k]:
                    lo, hi = self.box_lo[k], self.box_hi[k]
                    image[(lo[0] <= x) & (x <= hi[0]) & (lo[1] <= y) & (y <= hi[1])] = OBSTACLE_COLOUR
            else:
                cx, cy = self.target_centres[obj, :2]
                disc = (x - cx) ** 2 + (y - cy) ** 2 <= self.target_radius ** 2
                image[disc] = TARGET_ON if targets_on[obj] else TARGET_OFF
        for points in arms:
            image[on_arm(x, y, points)] = ARM_BLUE
        return image

    def touch_event(self, context, touched: int, arms_before, arms_after) -> np.ndarray:
        """The camera's change map of the step in which target ``touched`` switches on
        (section IV-B.2): the frame before (every target off, the arms at ``arms_before``)
        against the frame after (that target on, the arms at ``arms_after``), outside the
        arms' blue. A step that touches no target changes no pixel but the arms' (the
        objects are anchored), so its map is empty and needs no frames
        (tests/test_scene.py checks this against rendering every step)."""
        touched = check.index("touched", touched, N_TARGETS, "a target id")
        arms_before = check_arm_points("arms_before", arms_before)
        arms_after = check_arm_points("arms_after", arms_after)
        lit = np.zeros(N_TARGETS, dtype=bool)
        lit[touched] = True
        return change_map(self.render(context, np.zeros(N_TARGETS, dtype=bool), arms_before),
                          self.render(context, lit, arms_after))

    def arm_touch_event(self, context, touched: int, arm: int, q_before, q_after) -> np.ndarray:
        """:meth:`touch_event` of the step in which ``arm`` (0 left, 1 right), moving from
        the joint angles ``q_before`` to ``q_after``, touched target ``touched``, the other
        arm at rest in the scene's start posture: the event the step loop observes."""
        arm = check.index("arm", arm, len(kin.ARMS), *kin.ARM_INDEX)
        q_before, q_after = kin.check_q(q_before, "q_before"), kin.check_q(q_after, "q_after")
        return self.touch_event(context, touched, kin.both_arms_points(arm, q_before, self.home),
                                kin.both_arms_points(arm, q_after, self.home))


ARM_HALF_WIDTH = 0.012   # m, half width of the drawn arm links
SCOOP_RADIUS = 0.018     # m, radius of the drawn scoop


def _pixel_centres(x_range, y_range):
    """World x of each pixel row and y of each column (the centres): rows run along -x
    (front at the top), columns along +y."""
    rows = np.linspace(x_range[0], x_range[1], IMAGE_HEIGHT, endpoint=False)
    rows += 0.5 * (x_range[1] - x_range[0]) / IMAGE_HEIGHT
    cols = np.linspace(y_range[0], y_range[1], IMAGE_WIDTH, endpoint=False)
    cols += 0.5 * (y_range[1] - y_range[0]) / IMAGE_WIDTH
    return rows, cols


def on_arm(x, y, points) -> np.ndarray:
    """Which of the pixels (x, y: their centres) the arm of ``points`` covers, seen from
    above: its scoop disc, or one of its 4 links drawn ARM_HALF_WIDTH thick (each pixel's
    distance to the nearest point of the link)."""
    covered = (x - points[4, 0]) ** 2 + (y - points[4, 1]) ** 2 <= SCOOP_RADIUS ** 2
    for a, b in zip(points[:-1], points[1:]):
        d0, d1 = b[0] - a[0], b[1] - a[1]
        length2 = d0 * d0 + d1 * d1
        t = np.zeros_like(x) if length2 == 0.0 else np.clip(
            ((x - a[0]) * d0 + (y - a[1]) * d1) / length2, 0.0, 1.0)
        covered |= (x - a[0] - t * d0) ** 2 + (y - a[1] - t * d1) ** 2 <= ARM_HALF_WIDTH ** 2
    return covered


def check_arm_points(name: str, arm_points) -> np.ndarray:
    """Some arms' (5, 3) points (a list from ``kinematics.both_arms_points``, or [] for no
    arm) as one (arms, 5, 3) array."""
    if isinstance(arm_points, (list, tuple)) and not arm_points:
        return np.empty((0, 5, 3))
    return check.array(name, arm_points, (None, 5, 3), "per arm, its 4 joints and its scoop")


def is_blue(image: np.ndarray) -> np.ndarray:
    """Pixels of the arms' colour (the Appendix's blue, used by no other element)."""
    image = np.asarray(image)
    if image.ndim < 1 or image.shape[-1] != 3:
        raise ValueError(f"image must be RGB, of shape (..., 3), got shape {image.shape}")
    return np.all(image == ARM_BLUE, axis=-1)


def change_map(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Binary difference of two consecutive frames, ignoring pixels blue in either."""
    before, after = np.asarray(before), np.asarray(after)
    if before.shape != after.shape or before.ndim != 3 or before.shape[2] != 3:
        raise ValueError(f"frames must be two equal (H, W, 3) images, got {before.shape} "
                         f"and {after.shape}")
    changed = np.any(before != after, axis=-1)
    return changed & ~is_blue(before) & ~is_blue(after)


def check_targets_on(targets_on) -> np.ndarray:
    """Which targets are lit, one switch per target (booleans, or 0 and 1) as a bool array;
    a ValueError naming ``targets_on`` for anything else (2, 0.5 or nan would otherwise be
    cast to True silently)."""
    arr = np.asarray(targets_on)
    if arr.shape != (N_TARGETS,):
        raise ValueError(f"targets_on must have {N_TARGETS} entries (one per target), "
                         f"got shape {arr.shape}")
    if arr.dtype != bool and not (np.issubdtype(arr.dtype, np.number)
                                  and np.all((arr == 0) | (arr == 1))):
        raise ValueError(f"targets_on must be {N_TARGETS} switches (True/False or 0/1), "
                         f"got {arr.tolist()}")
    return arr.astype(bool)


def check_context(context) -> np.ndarray:
    """The 9 presence bits as uint8; ValueError naming ``context`` for anything else."""
    if isinstance(context, np.ndarray) and context.dtype == np.uint8 and context.shape == (
            N_OBSTACLES,) and context.max() <= 1:
        return context                  # already checked (the per-trial fast path)
    arr = np.asarray(context)
    if arr.shape != (N_OBSTACLES,):
        raise ValueError(f"context must have {N_OBSTACLES} bits (one per obstacle), "
                         f"got shape {arr.shape}")
    if not np.all((arr == 0) | (arr == 1)):
        raise ValueError(f"context bits must be 0 or 1, got {arr}")
    return arr.astype(np.uint8)


def segment_hits_sphere(p, q, centre, radius: float) -> float:
    """Where the segment p -> q first enters the sphere, as a fraction in [0, 1] of the way
    (0 if p is inside already), or 2.0 if it never does (p, q, centre: 3 floats each)."""
    d0, d1, d2 = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    f0, f1, f2 = p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]
    c = f0 * f0 + f1 * f1 + f2 * f2 - radius * radius
    if c <= 0.0:
        return 0.0
    a = d0 * d0 + d1 * d1 + d2 * d2
    b = f0 * d0 + f1 * d1 + f2 * d2
    if a == 0.0 or b >= 0.0:                # not moving, or moving away
        return 2.0
    disc = b * b - a * c
    if disc < 0.0:                          # the line misses the sphere
        return 2.0
    t = (-b - math.sqrt(disc)) / a          # the nearer root of |p + t d - centre| = radius
    return t if t <= 1.0 else 2.0


def segment_hits_box(p, q, lo, hi) -> float:
    """Where the segment p -> q first enters the box [lo, hi], as a fraction in [0, 1] of
    the way, or 2.0 if it never does: the slab method, the segment clipped to each axis's
    slab in turn."""
    t_enter, t_exit = 0.0, 1.0
    for k in range(3):
        d = q[k] - p[k]
        if d == 0.0:                        # parallel to this slab: inside it or never
            if p[k] < lo[k] or p[k] > hi[k]:
                return 2.0
        else:
            t0, t1 = (lo[k] - p[k]) / d, (hi[k] - p[k]) / d
            if t0 > t1:
                t0, t1 = t1, t0
            t_enter, t_exit = max(t_enter, t0), min(t_exit, t1)
            if t_enter > t_exit:
                return 2.0
    return t_enter
