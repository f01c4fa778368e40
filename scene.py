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
top-down orthographic rasteriser producing an 80x60 RGB image, the arms drawn in blue.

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
  obstacle), or after ``max_steps`` (700) steps.

Geometry (positions in metres, robot frame: z up, -x in front, +y to the robot's right)
is set in :class:`SceneConfig`; docs/deviations.md says why these values.
"""
from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

import kinematics as kin
from harness import checks as check
from kinematics import STEP_KERNEL, _arm_points, _integrate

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
        chain = kin.arm_chain(kin.ARMS[0])          # both arms have the same limits
        if np.any(home < chain.lower) or np.any(home > chain.upper):
            raise ValueError(f"home_angles {self.home_angles!r} must lie within the joint "
                             f"limits {np.round(chain.lower, 3).tolist()} .. "
                             f"{np.round(chain.upper, 3).tolist()}")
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


# The objects as the compiled step loop reads them: one named bundle (the context's presence
# bits travel apart, as they change every trial).
ObjectArrays = namedtuple("ObjectArrays", "centres radius box_lo box_hi")
# The camera as the step loop of one arm's trials reads it, for its touch events: the pixel
# centres (world x of each row, y of each column), the painter's order (object ids, lowest
# top first), the targets' squared radius, and the other arm's (5, 3) points at rest.
CameraArrays = namedtuple("CameraArrays", "pixel_rows pixel_cols painter_order radius2 idle_arm")


class Scene:
    """Objects of the scene as arrays the compiled step loop reads, plus the camera."""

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
        self.objects = ObjectArrays(self.target_centres, self.target_radius, self.box_lo,
                                    self.box_hi)
        self._pixel_xy = _pixel_centres(c.camera_x_range, c.camera_y_range)
        # Painter's order: the top-down camera sees the highest surface.
        tops = [(self.box_hi[k, 2], "box", k) for k in range(N_OBSTACLES)]
        tops += [(self.target_centres[t, 2] + self.target_radius, "target", t)
                 for t in range(N_TARGETS)]
        self._painter_order = np.array([k + (FIRST_OBSTACLE_ID if kind == "box" else 0)
                                        for _, kind, k in sorted(tops)])   # object ids
        self._set_home()

    def __getstate__(self):         # the start posture's arrays are derived from the config
        return {k: v for k, v in self.__dict__.items()
                if k not in ("home", "_rest_points", "cameras")}

    def __setstate__(self, state):
        """Derived again from the config: a scene pickled by earlier code (a checkpoint from
        before the start posture was a setting) starts at its config's, the default one."""
        self.__dict__.update(state)
        self._set_home()

    def _set_home(self) -> None:
        self.home = np.array(self.config.home_angles, dtype=float)   # each trial's start posture
        self.home.setflags(write=False)
        # each arm's points at rest there: the idle arm of every touch event
        self._rest_points = [kin.home_points(arm, self.home) for arm in kin.ARMS]
        xs, ys = self._pixel_xy
        self.cameras = [CameraArrays(xs, ys, self._painter_order, self.target_radius ** 2,
                                     self._rest_points[1 - arm]) for arm in range(len(kin.ARMS))]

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
        """Id of the first object the scoop touches moving p_from -> p_to (-1 if none)."""
        return int(_first_contact(check.array("p_from", p_from, (3,), "x, y, z in metres"),
                                  check.array("p_to", p_to, (3,), "x, y, z in metres"),
                                  self.target_centres, self.target_radius,
                                  self.box_lo, self.box_hi, check_context(context)))

    # -- camera ---------------------------------------------------------------------------
    def render(self, context, targets_on, arm_points_list) -> np.ndarray:
        """The 60x80 RGB camera frame: present obstacles, targets, then the blue arms.

        ``arm_points_list``: for each arm, its (5, 3) points from ``kinematics._arm_points``
        (4 joint origins and the scoop), drawn as thick blue segments and a scoop disc.
        """
        context = check_context(context)
        targets_on = check_targets_on(targets_on)
        arms = check_arm_points("arm_points_list", arm_points_list)
        image = np.empty((IMAGE_HEIGHT, IMAGE_WIDTH, 3), dtype=np.uint8)
        xs, ys = self._pixel_xy
        _rasterise(image, xs, ys, self._painter_order, context, targets_on, self.box_lo,
                   self.box_hi, self.target_centres, self.target_radius ** 2, arms)
        return image


    def touch_event(self, context, touched: int, arms_before, arms_after) -> np.ndarray:
        """Change map of the step in which target ``touched`` switches on.

        Frames are rendered only where the scene's object state changes: between any other
        two consecutive frames only the arms move, and blue pixels are excluded from change
        detection, so their change maps are empty (tests/test_scene.py checks this against
        rendering every step). Between the two frames of the touch only the touched disc
        changes colour, so the map is computed on that disc alone: its pixels not covered by
        a higher object nor blue in either frame (equal to ``change_map`` of the two
        rendered frames, tested).
        """
        context = check_context(context)
        touched = check.index("touched", touched, N_TARGETS, "a target id")
        out = np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH), dtype=bool)
        xs, ys = self._pixel_xy
        _touch_change(xs, ys, self._painter_order, context, self.box_lo, self.box_hi,
                      self.target_centres, self.target_radius ** 2, touched,
                      check_arm_points("arms_before", arms_before),
                      check_arm_points("arms_after", arms_after), out)
        return out

    def arm_touch_event(self, context, touched: int, arm: int, q_before, q_after) -> np.ndarray:
        """:meth:`touch_event` of the step in which ``arm`` (0 left, 1 right), moving from
        the joint angles ``q_before`` to ``q_after``, touched target ``touched``, the other
        arm at rest in the scene's start posture: the agent's call, once per touch, with both
        arms' points computed in the compiled kernel (the same map as ``touch_event`` given
        ``kinematics.both_arms_points`` of each posture, tested). The agent's step loop
        computes its touches' maps with the same kernel (``expert._run_steps``)."""
        context = check_context(context)
        touched = check.index("touched", touched, N_TARGETS, "a target id")
        arm = check.index("arm", arm, len(kin.ARMS), *kin.ARM_INDEX)
        out = np.empty((IMAGE_HEIGHT, IMAGE_WIDTH), dtype=bool)
        _arm_touch_change(self.objects, self.cameras[arm], context, touched,
                          kin.arm_chain(kin.ARMS[arm]).arrays(), kin.check_q(q_before, "q_before"),
                          kin.check_q(q_after, "q_after"), out)
        return out


ARM_HALF_WIDTH = 0.012   # m, half width of the drawn arm links
SCOOP_RADIUS = 0.018     # m, radius of the drawn scoop
ARM_HALF_WIDTH2, SCOOP_RADIUS2 = ARM_HALF_WIDTH ** 2, SCOOP_RADIUS ** 2
ARM_REACH = max(ARM_HALF_WIDTH, SCOOP_RADIUS) + 0.01   # m, beyond the arm's points: generous,
                                                       # so that rounding cannot matter


def _pixel_centres(x_range, y_range):
    """World x of each pixel row and y of each column (the centres): rows run along -x
    (front at the top), columns along +y."""
    rows = np.linspace(x_range[0], x_range[1], IMAGE_HEIGHT, endpoint=False)
    rows += 0.5 * (x_range[1] - x_range[0]) / IMAGE_HEIGHT
    cols = np.linspace(y_range[0], y_range[1], IMAGE_WIDTH, endpoint=False)
    cols += 0.5 * (y_range[1] - y_range[0]) / IMAGE_WIDTH
    return rows, cols


# The compiled camera. The per-pixel helpers take scalars and tuples, not arrays: a numba
# call with an array argument costs a reference count update, which per pixel dominated.
@njit(cache=True)
def _rasterise(image, xs, ys, painter_order, context, targets_on, box_lo, box_hi, centres,
               radius2, arms):
    """Paint the frame: background, objects from the lowest top surface up, the arms last."""
    for r in range(image.shape[0]):
        for k in range(image.shape[1]):
            for ch in range(3):
                image[r, k, ch] = BACKGROUND[ch]
    for obj in painter_order:
        if obj >= FIRST_OBSTACLE_ID:
            b = obj - FIRST_OBSTACLE_ID
            if context[b]:
                _paint_box(image, xs, ys, box_lo[b], box_hi[b], OBSTACLE_COLOUR)
        else:
            _paint_disc(image, xs, ys, centres[obj, 0], centres[obj, 1], radius2,
                        TARGET_ON if targets_on[obj] else TARGET_OFF)
    for arm in range(arms.shape[0]):
        _paint_arm(image, xs, ys, arms[arm], ARM_BLUE)


@njit(cache=True)
def _in_box(x, y, lo0, lo1, hi0, hi1):
    """The (x, y) footprint of a box contains the point."""
    return lo0 <= x <= hi0 and lo1 <= y <= hi1


@njit(cache=True)
def _in_disc(x, y, cx, cy, radius2):
    """The disc (a sphere seen from above) contains the point."""
    dx, dy = x - cx, y - cy
    return dx * dx + dy * dy <= radius2


@njit(cache=True)
def _arm_outline(points):
    """The arm's 5 points seen from above, as two tuples (x's, y's)."""
    return ((points[0, 0], points[1, 0], points[2, 0], points[3, 0], points[4, 0]),
            (points[0, 1], points[1, 1], points[2, 1], points[3, 1], points[4, 1]))


@njit(cache=True)
def _on_arm(x, y, px, py):
    """The arm covers the point: its scoop disc, or one of its 4 links drawn thick."""
    if _in_disc(x, y, px[4], py[4], SCOOP_RADIUS2):
        return True
    for s in range(4):
        ax, ay = px[s], py[s]
        d0, d1 = px[s + 1] - ax, py[s + 1] - ay
        length2 = d0 * d0 + d1 * d1
        t = 0.0 if length2 == 0.0 else min(max(((x - ax) * d0 + (y - ay) * d1) / length2,
                                               0.0), 1.0)
        ex, ey = x - ax - t * d0, y - ay - t * d1    # the point to its nearest link point
        if ex * ex + ey * ey <= ARM_HALF_WIDTH2:
            return True
    return False


@njit(cache=True)
def _paint_box(image, xs, ys, lo, hi, colour):
    for r in range(xs.shape[0]):
        if not lo[0] <= xs[r] <= hi[0]:          # the whole row is outside
            continue
        for k in range(ys.shape[0]):
            if _in_box(xs[r], ys[k], lo[0], lo[1], hi[0], hi[1]):
                for ch in range(3):
                    image[r, k, ch] = colour[ch]


@njit(cache=True)
def _paint_disc(image, xs, ys, cx, cy, radius2, colour):
    for r in range(xs.shape[0]):
        if (xs[r] - cx) * (xs[r] - cx) > radius2:  # the whole row is outside
            continue
        for k in range(ys.shape[0]):
            if _in_disc(xs[r], ys[k], cx, cy, radius2):
                for ch in range(3):
                    image[r, k, ch] = colour[ch]


@njit(cache=True)
def _paint_arm(image, xs, ys, points, colour):
    px, py = _arm_outline(points)
    x_lo, x_hi = min(px) - ARM_REACH, max(px) + ARM_REACH
    y_lo, y_hi = min(py) - ARM_REACH, max(py) + ARM_REACH
    for r in range(xs.shape[0]):
        if not x_lo <= xs[r] <= x_hi:
            continue
        for k in range(ys.shape[0]):
            if y_lo <= ys[k] <= y_hi and _on_arm(xs[r], ys[k], px, py):
                for ch in range(3):
                    image[r, k, ch] = colour[ch]


@njit(cache=True)
def _touch_change(xs, ys, painter_order, context, box_lo, box_hi, centres, radius2, touched,
                  arms_before, arms_after, out):
    """The touch's change map: the touched disc where it is the top object and no arm is.
    An arm is tested pixel by pixel only if its box, widened as in :func:`_paint_arm`, meets
    the disc's: an arm far from the target (the idle one, at the agent's touches) is
    skipped, the same map."""
    cx, cy = centres[touched, 0], centres[touched, 1]
    above = 1
    while painter_order[above - 1] != touched:
        above += 1                      # painter_order[above:] is painted over the target
    arms = np.concatenate((arms_before, arms_after))     # either frame's arms mask a pixel
    near = np.array([_box_meets_disc(arms[a], cx, cy, radius2) for a in range(arms.shape[0])])
    for r in range(xs.shape[0]):
        if (xs[r] - cx) * (xs[r] - cx) > radius2:  # the whole row is outside
            continue
        for k in range(ys.shape[0]):
            x, y = xs[r], ys[k]
            if not _in_disc(x, y, cx, cy, radius2):
                continue
            visible = True
            for obj in painter_order[above:]:
                if obj >= FIRST_OBSTACLE_ID:
                    b = obj - FIRST_OBSTACLE_ID
                    covered = context[b] != 0 and _in_box(x, y, box_lo[b, 0], box_lo[b, 1],
                                                          box_hi[b, 0], box_hi[b, 1])
                else:
                    covered = _in_disc(x, y, centres[obj, 0], centres[obj, 1], radius2)
                visible = visible and not covered
            for a in range(arms.shape[0]):
                if visible and near[a]:
                    px, py = _arm_outline(arms[a])
                    visible = not _on_arm(x, y, px, py)
            out[r, k] = visible


@njit(cache=True)
def _box_meets_disc(points, cx, cy, radius2):
    """The box of the arm's points, widened by ARM_REACH, meets the box of the disc of centre
    (cx, cy): else no pixel of the disc is on the arm."""
    px, py = _arm_outline(points)
    reach = ARM_REACH + math.sqrt(radius2)
    return (min(px) - reach <= cx <= max(px) + reach) and (min(py) - reach <= cy <= max(py) + reach)


@njit(cache=True)
def _arm_touch_change(objects, camera, context, touched, chain, q_before, q_after, out):
    """:func:`_touch_change` of a touch by the arm of ``chain`` (its
    ``kinematics.ChainArrays``), its points at ``q_before`` and ``q_after``, the other arm at
    rest (``camera``: the acting arm's :data:`CameraArrays`); ``out`` is written whole."""
    before, after = np.empty((2, 5, 3)), np.empty((2, 5, 3))
    before[1], after[1] = camera.idle_arm, camera.idle_arm   # the arms' order does not matter
    _arm_points(chain.rotations, chain.translations, chain.axes, chain.tip, q_before, before[0])
    _arm_points(chain.rotations, chain.translations, chain.axes, chain.tip, q_after, after[0])
    out[:, :] = False
    _touch_change(camera.pixel_rows, camera.pixel_cols, camera.painter_order, context,
                  objects.box_lo, objects.box_hi, objects.centres, camera.radius2, touched,
                  before, after, out)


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


@njit(**STEP_KERNEL)
def _segment_hits_sphere(p, q, centre, radius):
    """Parameter in [0, 1] where segment p->q first enters the sphere, or 2.0 if never."""
    d0, d1, d2 = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    f0, f1, f2 = p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]
    c = f0 * f0 + f1 * f1 + f2 * f2 - radius * radius
    if c <= 0.0:
        return 0.0
    a = d0 * d0 + d1 * d1 + d2 * d2
    b = f0 * d0 + f1 * d1 + f2 * d2
    if a == 0.0 or b >= 0.0:
        return 2.0
    disc = b * b - a * c
    if disc < 0.0:
        return 2.0
    t = (-b - math.sqrt(disc)) / a
    return t if t <= 1.0 else 2.0


@njit(**STEP_KERNEL)
def _segment_hits_box(p, q, lo, hi):
    """Parameter in [0, 1] where segment p->q first enters the box (slab method), or 2.0."""
    t_enter, t_exit = 0.0, 1.0
    for k in range(3):
        d = q[k] - p[k]
        if d == 0.0:
            if p[k] < lo[k] or p[k] > hi[k]:
                return 2.0
        else:
            t0 = (lo[k] - p[k]) / d
            t1 = (hi[k] - p[k]) / d
            if t0 > t1:
                t0, t1 = t1, t0
            t_enter = max(t_enter, t0)
            t_exit = min(t_exit, t1)
            if t_enter > t_exit:
                return 2.0
    return t_enter


@njit(**STEP_KERNEL)
def _first_contact(p, q, centres, radius, box_lo, box_hi, present):
    """Swept contact test of the scoop point along p->q (no tunnelling through thin objects).

    Returns the id of the object entered first: a target 0..2, an obstacle 3 + k for a
    present obstacle k, or -1 (NO_CONTACT). Compiled and unchecked: Python code calls
    :meth:`Scene.contact`, which checks the context.
    """
    best_t, best = 2.0, -1
    for i in range(centres.shape[0]):
        t = _segment_hits_sphere(p, q, centres[i], radius)
        if t < best_t:
            best_t, best = t, i
    for k in range(box_lo.shape[0]):
        if present[k]:
            t = _segment_hits_box(p, q, box_lo[k], box_hi[k])
            if t < best_t:
                best_t, best = t, centres.shape[0] + k
    return best


@njit(**STEP_KERNEL)
def _move_arm(q, command, max_speed, dt, chain, objects, present, points, p_prev):
    """One control step of the world, shared by the agent's step loop and the Gymnasium env.

    Commands in [0, 1] -> joint velocities -> integrated angles (within the limits) -> the
    arm's FK ``points`` -> swept contact of the scoop from ``p_prev`` (then set to the new
    scoop point). ``chain``: ``kinematics.ChainArrays``; ``objects``: :data:`ObjectArrays`;
    ``present``: the context's 9 bits. Updates ``q``, ``points`` and ``p_prev`` in place;
    returns the id of the object touched on the way, or -1. Compiled and unchecked: the step
    loop and the Gymnasium environment (which checks its action and context) call it.
    """
    _integrate(q, command, max_speed, dt, chain.lower, chain.upper)
    _arm_points(chain.rotations, chain.translations, chain.axes, chain.tip, q, points)
    hit = _first_contact(p_prev, points[4], objects.centres, objects.radius, objects.box_lo,
                        objects.box_hi, present)
    p_prev[0], p_prev[1], p_prev[2] = points[4, 0], points[4, 1], points[4, 2]
    return hit
