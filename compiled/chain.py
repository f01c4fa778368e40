"""The arms' forward kinematics compiled: each arm as a serial chain of Pinocchio's joint
placements and axes, walked by a numba kernel (``kinematics.arm_points`` is the model,
Pinocchio's ``forwardKinematics``; tests/test_compiled.py holds the two equal to 1e-12).
"""
from __future__ import annotations

import math
from collections import namedtuple
from functools import lru_cache

import numpy as np
import pinocchio as pin
from numba import njit

import checks as check
import kinematics as kin
from compiled import cache  # noqa: F401  (numba's cache folder, set before any kernel)

# What the step loop calls every step is compiled into it (numba's inlining): a compiled call
# takes a reference on each array it is passed, an atomic update of a counter on the way in
# and another on the way out, and the world step's 17 references a call made these a fifth of
# the loop's time (docs/performance.md).
STEP_KERNEL = {"cache": True, "inline": "always"}

# One arm as the compiled code takes it: ``rotations[i]``, ``translations[i]``: placement of
# joint i in its parent joint's frame; ``axes[i]``: joint i's rotation axis in its own
# frame; ``tip``: the scoop point in the elbow's frame; ``lower``/``upper``: joint limits.
ChainArrays = namedtuple("ChainArrays", "rotations translations axes tip lower upper")


def chain_arrays(arm: int) -> ChainArrays:
    """Arm ``arm``'s (0 left, 1 right) chain, extracted from Pinocchio's reduced model once."""
    return _chain_arrays(kin.ARMS[arm])


@lru_cache(maxsize=None)
def _chain_arrays(arm: str) -> ChainArrays:
    model = kin.reduced_model()
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    ids = [model.getJointId(kin.joint_name(arm, j)) for j in kin.JOINTS]
    for parent, child in zip([0] + ids[:-1], ids):
        if model.parents[child] != parent:
            raise RuntimeError(f"{model.names[child]} is not a child of {model.names[parent]}")
    # The angular part of a revolute joint's motion subspace is its axis (in its own frame).
    axes = np.array([np.asarray(data.joints[j].S).reshape(6, -1)[3:, 0] for j in ids])
    frame = model.frames[model.getFrameId(kin.scoop_frame(arm))]
    if frame.parentJoint != ids[-1]:
        raise RuntimeError(f"{kin.scoop_frame(arm)} is not attached to the elbow")
    lower, upper = kin.joint_limits(arm)
    return ChainArrays(
        rotations=np.array([model.jointPlacements[j].rotation for j in ids]),
        translations=np.array([model.jointPlacements[j].translation for j in ids]),
        axes=axes / np.linalg.norm(axes, axis=1, keepdims=True),
        tip=np.array(frame.placement.translation), lower=lower, upper=upper)


@njit(cache=True)
def rotation_about(axis, angle):
    """Rodrigues' formula: the rotation of ``angle`` about the unit ``axis``, as its 9
    entries in row order (a tuple: kept in registers by the compiled chain)."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return (t * x * x + c, t * x * y - s * z, t * x * z + s * y,
            t * x * y + s * z, t * y * y + c, t * y * z - s * x,
            t * x * z - s * y, t * y * z + s * x, t * z * z + c)


@njit(cache=True)
def times(a, b):
    """The product a b of two rotations given as 9-tuples in row order, written out: no
    BLAS, so jitted and plain Python round alike."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = a
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = b
    return (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21,
            a00 * b02 + a01 * b12 + a02 * b22,
            a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21,
            a10 * b02 + a11 * b12 + a12 * b22,
            a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21,
            a20 * b02 + a21 * b12 + a22 * b22)


@njit(cache=True)
def entries(m):
    """A 3x3 array's 9 entries in row order."""
    return (m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], m[2, 0], m[2, 1], m[2, 2])


@njit(cache=True)
def moved(rot, t):
    """rot t: the offset t of a frame, seen in the world through rotation ``rot``."""
    return (rot[0] * t[0] + rot[1] * t[1] + rot[2] * t[2],
            rot[3] * t[0] + rot[4] * t[1] + rot[5] * t[2],
            rot[6] * t[0] + rot[7] * t[1] + rot[8] * t[2])


@njit(**STEP_KERNEL)
def arm_points_into(rotations, translations, axes, tip, q, out):
    """Forward kinematics of one arm: world positions of its 4 joints and the scoop point.

    Writes ``out[0..3]`` (joint origins) and ``out[4]`` (scoop point) in place: each joint's
    placement in its parent, then the rotation about its axis, as ``pin.forwardKinematics``
    composes them. The orientation is carried as a 9-tuple, which the compiler keeps in
    registers (2x faster than 3x3 scratch arrays, the same numbers). Unchecked: the step
    loop and :func:`arm_points` call it.
    """
    rot = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    px = py = pz = 0.0
    for k in range(4):
        dx, dy, dz = moved(rot, translations[k])             # pos += rot @ t
        px, py, pz = px + dx, py + dy, pz + dz
        rot = times(times(rot, entries(rotations[k])),       # rot = rot @ R_k @ R(axis_k, q_k)
                    rotation_about(axes[k], q[k]))
        out[k, 0], out[k, 1], out[k, 2] = px, py, pz
    dx, dy, dz = moved(rot, tip)
    out[4, 0], out[4, 1], out[4, 2] = out[3, 0] + dx, out[3, 1] + dy, out[3, 2] + dz


def arm_points(arm: str, q) -> np.ndarray:
    """``kinematics.arm_points`` compiled: (5, 3) joint origins and scoop (checked inputs)."""
    c = _chain_arrays(kin.ARMS[kin.check_arm(arm)])
    out = np.empty((5, 3))
    arm_points_into(c.rotations, c.translations, c.axes, c.tip, kin.check_q(q), out)
    return out


def scoop_point(arm: str, q) -> np.ndarray:
    """``kinematics.scoop_point`` compiled (for the harness's many-posture searches)."""
    return arm_points(arm, q)[4].copy()


def scoop_points(arm: str, postures) -> np.ndarray:
    """:func:`scoop_point` at each of ``postures`` (n, 4), as an (n, 3) array: the arm and
    the postures checked once (a search's edge and its IK's Jacobian ask for many)."""
    c = _chain_arrays(kin.ARMS[kin.check_arm(arm)])
    postures = check.array("postures", postures, (None, kin.N_JOINTS), "joint angles per row")
    points, scoops = np.empty((5, 3)), np.empty((len(postures), 3))
    for i, q in enumerate(postures):
        arm_points_into(c.rotations, c.translations, c.axes, c.tip, q, points)
        scoops[i] = points[4]
    return scoops


@njit(cache=True)
def command_to_velocity(command, max_speed):
    """``kinematics.command_to_velocity``: command in [0, 1] -> (2 command - 1) max_speed."""
    return (2.0 * command - 1.0) * max_speed


@njit(**STEP_KERNEL)
def integrate(q, command, max_speed, dt, lower, upper):
    """``kinematics.integrate`` in place: one Euler step of the joint angles, clipped to
    the limits (unchecked: the step loop calls it)."""
    for i in range(q.shape[0]):
        v = q[i] + command_to_velocity(command[i], max_speed) * dt
        q[i] = min(max(v, lower[i]), upper[i])
