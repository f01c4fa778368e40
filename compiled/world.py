"""The scene compiled: the scoop's swept contact with spheres and boxes, and the camera's
rasteriser and touch events, as numba kernels over the scene's arrays.

``scene.py`` is the model (plain Python and numpy); tests/test_compiled.py holds these
kernels equal to it: the same object touched, the same pixels. The per-pixel helpers take
scalars and tuples, not arrays: a numba call with an array argument costs a reference count
update, which per pixel dominated.
"""
from __future__ import annotations

import math
import weakref
from collections import namedtuple

import numpy as np
from numba import njit

import kinematics as kin
from compiled.chain import STEP_KERNEL, arm_points_into, chain_arrays, integrate
from scene import (ARM_BLUE, ARM_HALF_WIDTH, BACKGROUND, FIRST_OBSTACLE_ID, IMAGE_HEIGHT,
                   IMAGE_WIDTH, OBSTACLE_COLOUR, SCOOP_RADIUS, TARGET_OFF, TARGET_ON, Scene)

ARM_HALF_WIDTH2, SCOOP_RADIUS2 = ARM_HALF_WIDTH ** 2, SCOOP_RADIUS ** 2
ARM_REACH = max(ARM_HALF_WIDTH, SCOOP_RADIUS) + 0.01   # m, beyond the arm's points: generous,
                                                       # so that rounding cannot matter

# The objects as the compiled step loop reads them: one named bundle (the context's presence
# bits travel apart, as they change every trial).
ObjectArrays = namedtuple("ObjectArrays", "centres radius box_lo box_hi")
# The camera as the step loop of one arm's trials reads it, for its touch events: the pixel
# centres (world x of each row, y of each column), the painter's order (object ids, lowest
# top first), the targets' squared radius, and the other arm's (5, 3) points at rest.
CameraArrays = namedtuple("CameraArrays", "pixel_rows pixel_cols painter_order radius2 idle_arm")
# A scene's arrays for the compiled code: its objects, and each arm's camera.
World = namedtuple("World", "objects cameras")
_WORLDS: "weakref.WeakKeyDictionary[Scene, World]" = weakref.WeakKeyDictionary()


def world_of(scene: Scene) -> World:
    """The compiled code's arrays of ``scene``, made once per scene object."""
    world = _WORLDS.get(scene)
    if world is None:
        objects = ObjectArrays(scene.target_centres, scene.target_radius, scene.box_lo,
                               scene.box_hi)
        rest = [kin.home_points(arm, scene.home) for arm in kin.ARMS]
        cameras = [CameraArrays(scene.pixel_rows, scene.pixel_cols, scene.painter_order,
                                scene.target_radius ** 2, rest[1 - arm])
                   for arm in range(len(kin.ARMS))]
        world = _WORLDS[scene] = World(objects, cameras)
    return world


def render(scene: Scene, context, targets_on, arms: np.ndarray) -> np.ndarray:
    """``Scene.render`` compiled; ``arms``: (N, 5, 3) points (unchecked)."""
    image = np.empty((IMAGE_HEIGHT, IMAGE_WIDTH, 3), dtype=np.uint8)
    _rasterise(image, scene.pixel_rows, scene.pixel_cols, scene.painter_order,
               np.asarray(context, np.uint8), np.asarray(targets_on, bool), scene.box_lo,
               scene.box_hi, scene.target_centres, scene.target_radius ** 2, arms)
    return image


def touch_event(scene: Scene, context, touched: int, arms_before, arms_after) -> np.ndarray:
    """``Scene.touch_event`` compiled: the change map on the touched disc alone
    (``arms_*``: (N, 5, 3) points, unchecked)."""
    out = np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH), dtype=bool)
    _touch_change(scene.pixel_rows, scene.pixel_cols, scene.painter_order,
                  np.asarray(context, np.uint8), scene.box_lo, scene.box_hi,
                  scene.target_centres, scene.target_radius ** 2, touched,
                  np.asarray(arms_before, float), np.asarray(arms_after, float), out)
    return out


def arm_touch_event(scene: Scene, context, touched: int, arm: int, q_before, q_after) -> np.ndarray:
    """``Scene.arm_touch_event`` compiled, both arms' points computed in the kernel (the
    step loop's own call, at a touch)."""
    out = np.empty((IMAGE_HEIGHT, IMAGE_WIDTH), dtype=bool)
    world = world_of(scene)
    _arm_touch_change(world.objects, world.cameras[arm], np.asarray(context, np.uint8),
                      touched, chain_arrays(arm), np.asarray(q_before, float),
                      np.asarray(q_after, float), out)
    return out


def contact(scene: Scene, p_from, p_to, context) -> int:
    """``Scene.contact`` compiled (unchecked)."""
    return int(_first_contact(np.asarray(p_from, float), np.asarray(p_to, float),
                              scene.target_centres, scene.target_radius, scene.box_lo,
                              scene.box_hi, np.asarray(context, np.uint8)))


# -- the camera ------------------------------------------------------------------------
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
    ``compiled.chain.ChainArrays``), its points at ``q_before`` and ``q_after``, the other arm at
    rest (``camera``: the acting arm's :data:`CameraArrays`); ``out`` is written whole."""
    before, after = np.empty((2, 5, 3)), np.empty((2, 5, 3))
    before[1], after[1] = camera.idle_arm, camera.idle_arm   # the arms' order does not matter
    arm_points_into(chain.rotations, chain.translations, chain.axes, chain.tip, q_before, before[0])
    arm_points_into(chain.rotations, chain.translations, chain.axes, chain.tip, q_after, after[0])
    out[:, :] = False
    _touch_change(camera.pixel_rows, camera.pixel_cols, camera.painter_order, context,
                  objects.box_lo, objects.box_hi, objects.centres, camera.radius2, touched,
                  before, after, out)



# -- contact --------------------------------------------------------------------------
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
    present obstacle k, or -1 (NO_CONTACT): :meth:`scene.Scene.contact`, compiled and
    unchecked.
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
    scoop point). ``chain``: ``compiled.chain.ChainArrays``; ``objects``: :data:`ObjectArrays`;
    ``present``: the context's 9 bits. Updates ``q``, ``points`` and ``p_prev`` in place;
    returns the id of the object touched on the way, or -1. Unchecked: the step loop calls it.
    """
    integrate(q, command, max_speed, dt, chain.lower, chain.upper)
    arm_points_into(chain.rotations, chain.translations, chain.axes, chain.tip, q, points)
    hit = _first_contact(p_prev, points[4], objects.centres, objects.radius, objects.box_lo,
                        objects.box_hi, present)
    p_prev[0], p_prev[1], p_prev[2] = points[4, 0], points[4, 1], points[4, 2]
    return hit
