"""The iCub's two 4-DoF arms: Pinocchio model, fast forward kinematics, velocity control.

What is modelled (paper, section IV-B.1 "The robot and the sensory input"): the simulated
iCub uses two arms with 4 degrees of freedom each (shoulder pitch, roll, yaw and the elbow);
the wrists are kept fixed and the hands carry a "scoop" whose centre is the only point that
touches objects (link collisions are ignored, as in the paper). The actor's 4 outputs in
[0, 1] are joint-velocity commands; joint angles are integrated and clipped to the limits.

The model is the iCub URDF shipped by example-robot-data, reduced with
``pin.buildReducedModel`` to the 8 arm joints; every other joint is locked at the SRDF's
``half_sitting`` posture (torso straight, see docs/deviations.md).
Frame axes of this URDF: z up, the robot faces -x, +y is the robot's right.

Pinocchio is the oracle; the hot loop uses :func:`_arm_points`, a numba-compiled chain of the
same joint placements and axes, checked against ``pin.forwardKinematics`` in the tests.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import math
import os
from collections import namedtuple
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
from numba import njit

from harness import checks as check

# numba keys a cached kernel by its own file only, so a kernel that inlines another module's
# (the step loop inlines this module's and the scene's) would outlive a change there and run
# stale code. The cache lives instead in a folder named by the hash of every compiled module
# (docs/performance.md); a NUMBA_CACHE_DIR that the caller sets is left as it is.
COMPILED_MODULES = ("kinematics.py", "scene.py", "expert.py", os.path.join("harness", "reachability.py"),
                    "actor_critic.py")


def compiled_cache_dir(here: str = os.path.dirname(os.path.abspath(__file__))) -> str:
    """``__pycache__/numba-<hash of the compiled modules' sources>`` beside them."""
    digest = hashlib.sha256()
    for name in COMPILED_MODULES:
        with open(os.path.join(here, name), "rb") as f:
            digest.update(f.read())
    return os.path.join(here, "__pycache__", f"numba-{digest.hexdigest()[:16]}")


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = compiled_cache_dir()

# What the step loop calls every step is compiled into it (numba's inlining): a compiled call
# takes a reference on each array it is passed, an atomic update of a counter on the way in
# and another on the way out, and the world step's 17 references a call made these a fifth of
# the loop's time (docs/performance.md).
STEP_KERNEL = {"cache": True, "inline": "always"}

ARMS = ("left", "right")
ARM_INDEX = ("an arm index", " (0 left, 1 right)")     # an arm's number in messages
JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")
N_JOINTS = len(JOINTS)
# SRDF half_sitting arm angles (shoulder pitch, roll, yaw, elbow): a valid home posture
# (all-zeros violates the elbow's lower limit of 0.096 rad).
HOME_ANGLES = np.array([0.0, 0.35, 0.5, 0.5])
HOME = tuple(HOME_ANGLES.tolist())     # the same, as a scene setting holds it (scene.SceneConfig)
# Joints locked away from half_sitting: the torso faces straight ahead, so that the scene
# can be left/right symmetric (half_sitting turns it by -0.052 rad).
LOCKED_OVERRIDES = {"torso_yaw": 0.0}

# Control (docs/deviations.md): 0.05 rad per step at full command.
DT = 0.05                 # s, integration step
MAX_JOINT_SPEED = 1.0     # rad/s, command 0 -> -1 rad/s, 0.5 -> 0, 1 -> +1 rad/s


def robots_dir() -> str:
    """The ``robots`` folder of the installed example-robot-data (no hard-coded path)."""
    dist = importlib.metadata.distribution("example-robot-data")
    return str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))


def icub_paths() -> tuple[str, str, str]:
    """(urdf, srdf, package dir for meshes) of the iCub in example-robot-data."""
    root = robots_dir()
    urdf = os.path.join(root, "icub_description", "robots", "icub.urdf")
    srdf = os.path.join(root, "icub_description", "srdf", "icub.srdf")
    return urdf, srdf, os.path.dirname(os.path.dirname(root))   # holds example-robot-data/


def check_arm(arm: str) -> int:
    """Index of ``arm`` in :data:`ARMS`; a clear ValueError for anything else."""
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
    return ARMS.index(arm)


def check_q(q, name: str = "q") -> np.ndarray:
    """A float array of the 4 joint angles of one arm; ValueError naming ``name`` otherwise."""
    return check.array(name, q, (N_JOINTS,), "one arm's joint angles")


def check_arm_angles(arm_q) -> dict:
    """``{arm: 4 joint angles}`` for some of the arms, each checked."""
    if not isinstance(arm_q, dict):
        raise ValueError(f"arm_q must be a dict {{arm: 4 joint angles}}, got {arm_q!r}")
    checked = {}
    for arm, angles in arm_q.items():
        check_arm(arm)
        checked[arm] = check_q(angles, f"arm_q[{arm!r}]")
    return checked


def joint_name(arm: str, joint: str) -> str:
    check_arm(arm)
    if joint not in JOINTS:
        raise ValueError(f"joint must be one of {JOINTS}, got {joint!r}")
    return f"{arm[0]}_{joint}"


def scoop_frame(arm: str) -> str:
    """The frame whose origin is the scoop's contact point (the palm of the hand)."""
    check_arm(arm)
    return f"{arm[0]}_hand_dh_frame"


@lru_cache(maxsize=None)
def _full_model():
    import pinocchio as pin
    urdf, srdf, _ = icub_paths()
    model = pin.buildModelFromUrdf(urdf)
    pin.loadReferenceConfigurations(model, srdf, False)
    q_ref = model.referenceConfigurations["half_sitting"].copy()
    for name, value in LOCKED_OVERRIDES.items():
        q_ref[model.idx_qs[model.getJointId(name)]] = value
    return model, q_ref


def _locked_joint_ids(model) -> list[int]:
    kept = {joint_name(a, j) for a in ARMS for j in JOINTS}
    return [model.getJointId(n) for n in model.names[1:] if n not in kept]


@lru_cache(maxsize=None)
def reduced_model():
    """The Pinocchio model of the 8 arm joints (others locked), with its reference q."""
    import pinocchio as pin
    model, q_ref = _full_model()
    reduced = pin.buildReducedModel(model, _locked_joint_ids(model), q_ref)
    return reduced


def full_configuration(arm_q: dict[str, np.ndarray]) -> np.ndarray:
    """Full-model configuration (for meshcat): half_sitting with the given arms' angles."""
    model, q_ref = _full_model()
    return _set_arms(model, q_ref.copy(), check_arm_angles(arm_q))


def reduced_q(arm_q: dict[str, np.ndarray]) -> np.ndarray:
    """Reduced-model configuration: both arms at home except those given."""
    model = reduced_model()
    return _set_arms(model, np.empty(model.nq),
                     {**{arm: HOME_ANGLES for arm in ARMS}, **check_arm_angles(arm_q)})


def _set_arms(model, q: np.ndarray, arm_q: dict) -> np.ndarray:
    """``q`` with each given arm's joints set to its (checked) angles."""
    for arm, angles in arm_q.items():
        for joint, value in zip(JOINTS, angles):
            q[model.idx_qs[model.getJointId(joint_name(arm, joint))]] = value
    return q


# The arrays of an ArmChain that the compiled step loop reads, as one named bundle.
ChainArrays = namedtuple("ChainArrays", "rotations translations axes tip lower upper")


@dataclass(frozen=True)
class ArmChain:
    """One arm as a serial chain, the data :func:`_arm_points` needs.

    ``rotations[i]``, ``translations[i]``: placement of joint i in its parent joint's frame;
    ``axes[i]``: joint i's rotation axis in its own frame; ``tip``: the scoop point in the
    elbow's frame. ``lower``/``upper``: joint limits (rad).
    """
    arm: str
    rotations: np.ndarray     # (4, 3, 3)
    translations: np.ndarray  # (4, 3)
    axes: np.ndarray          # (4, 3)
    tip: np.ndarray           # (3,)
    lower: np.ndarray         # (4,)
    upper: np.ndarray         # (4,)

    def arrays(self) -> ChainArrays:
        """The chain as the compiled code takes it (no strings, only arrays)."""
        return ChainArrays(self.rotations, self.translations, self.axes, self.tip,
                           self.lower, self.upper)


def arm_chain(arm: str) -> ArmChain:
    """``arm``'s chain (placements, axes, scoop point, limits), extracted from Pinocchio
    once per arm."""
    return _arm_chain(ARMS[check_arm(arm)])


@lru_cache(maxsize=None)
def _arm_chain(arm: str) -> ArmChain:
    import pinocchio as pin
    model = reduced_model()
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    ids = [model.getJointId(joint_name(arm, j)) for j in JOINTS]
    for parent, child in zip([0] + ids[:-1], ids):
        if model.parents[child] != parent:
            raise RuntimeError(f"{model.names[child]} is not a child of {model.names[parent]}")
    # The angular part of a revolute joint's motion subspace is its axis (in its own frame).
    axes = np.array([np.asarray(data.joints[j].S).reshape(6, -1)[3:, 0] for j in ids])
    frame = model.frames[model.getFrameId(scoop_frame(arm))]
    if frame.parentJoint != ids[-1]:
        raise RuntimeError(f"{scoop_frame(arm)} is not attached to the elbow")
    qi = [model.idx_qs[j] for j in ids]
    return ArmChain(
        arm=arm,
        rotations=np.array([model.jointPlacements[j].rotation for j in ids]),
        translations=np.array([model.jointPlacements[j].translation for j in ids]),
        axes=axes / np.linalg.norm(axes, axis=1, keepdims=True),
        tip=np.array(frame.placement.translation),
        lower=np.array(model.lowerPositionLimit[qi]),
        upper=np.array(model.upperPositionLimit[qi]),
    )


@njit(cache=True)
def _rotation_about(axis, angle):
    """Rodrigues' formula: the rotation of ``angle`` about the unit ``axis``, as its 9
    entries in row order (a tuple: kept in registers by the compiled chain)."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return (t * x * x + c, t * x * y - s * z, t * x * z + s * y,
            t * x * y + s * z, t * y * y + c, t * y * z - s * x,
            t * x * z - s * y, t * y * z + s * x, t * z * z + c)


@njit(cache=True)
def _times(a, b):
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
def _entries(m):
    """A 3x3 array's 9 entries in row order."""
    return (m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], m[2, 0], m[2, 1], m[2, 2])


@njit(cache=True)
def _moved(rot, t):
    """rot t: the offset t of a frame, seen in the world through rotation ``rot``."""
    return (rot[0] * t[0] + rot[1] * t[1] + rot[2] * t[2],
            rot[3] * t[0] + rot[4] * t[1] + rot[5] * t[2],
            rot[6] * t[0] + rot[7] * t[1] + rot[8] * t[2])


@njit(**STEP_KERNEL)
def _arm_points(rotations, translations, axes, tip, q, out):
    """Forward kinematics of one arm: world positions of its 4 joints and the scoop point.

    Writes ``out[0..3]`` (joint origins) and ``out[4]`` (scoop point) in place.
    Same arithmetic as ``pin.forwardKinematics`` on the reduced model: each joint's
    placement in its parent, then the rotation about its axis. The orientation is carried
    as a 9-tuple, which the compiler keeps in registers (the hot loop runs this every
    step: 2x faster than 3x3 scratch arrays, the same numbers). Compiled and unchecked:
    Python code calls :func:`scoop_point` or :func:`both_arms_points`, which check the arm
    and the angles.
    """
    rot = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    px = py = pz = 0.0
    for k in range(4):
        dx, dy, dz = _moved(rot, translations[k])            # pos += rot @ t
        px, py, pz = px + dx, py + dy, pz + dz
        rot = _times(_times(rot, _entries(rotations[k])),      # rot = rot @ R_k @ R(axis_k, q_k)
                     _rotation_about(axes[k], q[k]))
        out[k, 0], out[k, 1], out[k, 2] = px, py, pz
    dx, dy, dz = _moved(rot, tip)
    out[4, 0], out[4, 1], out[4, 2] = out[3, 0] + dx, out[3, 1] + dy, out[3, 2] + dz


def scoop_point(arm: str, q) -> np.ndarray:
    """World position of ``arm``'s scoop point at joint angles ``q`` (checked inputs)."""
    c = arm_chain(arm)
    out = np.empty((5, 3))
    _arm_points(c.rotations, c.translations, c.axes, c.tip, check_q(q), out)
    return out[4].copy()


def both_arms_points(acting_arm: int, q, home=HOME) -> list[np.ndarray]:
    """(5, 3) FK points of each arm (for the camera): ``acting_arm`` (0 left, 1 right) at q,
    the other at rest in ``home`` (the scene's start posture)."""
    check.index("acting_arm", acting_arm, len(ARMS), *ARM_INDEX)
    out = []
    for index, arm in enumerate(ARMS):
        if index != acting_arm:
            out.append(home_points(arm, home))
            continue
        c = arm_chain(arm)
        points = np.empty((5, 3))
        _arm_points(c.rotations, c.translations, c.axes, c.tip, check_q(q), points)
        out.append(points)
    return out


def home_points(arm: str, home=HOME) -> np.ndarray:
    """(5, 3) FK points of ``arm`` at rest in the posture ``home`` (read-only, shared by
    every caller)."""
    return _rest_points(arm, tuple(float(a) for a in check_q(home, "home")))


@lru_cache(maxsize=None)
def _rest_points(arm: str, home: tuple) -> np.ndarray:
    c = arm_chain(arm)
    points = np.empty((5, 3))
    _arm_points(c.rotations, c.translations, c.axes, c.tip, np.array(home), points)
    points.setflags(write=False)                # shared by every caller
    return points


def pinocchio_scoop_point(arm: str, q) -> np.ndarray:
    """The oracle: the scoop point by ``pin.forwardKinematics`` on the reduced model."""
    import pinocchio as pin
    check_arm(arm)
    model = reduced_model()
    data = model.createData()
    pin.framesForwardKinematics(model, data, reduced_q({arm: q}))
    return np.array(data.oMf[model.getFrameId(scoop_frame(arm))].translation)


def command_to_velocity(command: float, max_speed: float) -> float:
    """Actor command in [0, 1] -> joint velocity in [-max_speed, +max_speed] (rad/s)."""
    return _command_to_velocity(check.number("command", command, 0.0, 1.0),
                                check.number("max_speed", max_speed, 0.0))


@njit(cache=True)
def _command_to_velocity(command, max_speed):
    return (2.0 * command - 1.0) * max_speed


@njit(**STEP_KERNEL)
def _integrate(q, command, max_speed, dt, lower, upper):
    """One Euler step of the joint angles under velocity commands, clipped to the limits
    (in place; compiled and unchecked: the step loop calls it)."""
    for i in range(q.shape[0]):
        v = q[i] + _command_to_velocity(command[i], max_speed) * dt
        q[i] = min(max(v, lower[i]), upper[i])
