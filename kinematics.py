"""The iCub's two 4-DoF arms: Pinocchio's model, forward kinematics and velocity control.

What is modelled (paper, section IV-B.1 "The robot and the sensory input"): the simulated
iCub uses two arms with 4 degrees of freedom each (shoulder pitch, roll, yaw and the elbow);
the wrists are kept fixed and the hands carry a "scoop" whose centre is the only point that
touches objects (link collisions are ignored, as in the paper). The actor's 4 outputs in
[0, 1] are joint-velocity commands; joint angles are integrated and clipped to the limits
(:func:`integrate`).

The model is the iCub URDF shipped by example-robot-data, reduced with
``pin.buildReducedModel`` to the 8 arm joints; every other joint is locked at the SRDF's
``half_sitting`` posture (torso straight, see docs/deviations.md). :func:`arm_points` is
Pinocchio's ``forwardKinematics`` on it. Frame axes of this URDF: z up, the robot faces -x,
+y is the robot's right.
"""
from __future__ import annotations

import importlib.metadata
import os
from functools import lru_cache

import numpy as np
import pinocchio as pin

import checks as check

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
def full_model():
    """The whole iCub (for meshcat) and its half_sitting configuration, torso straight."""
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
    """The Pinocchio model of the 8 arm joints (others locked at half_sitting)."""
    model, q_ref = full_model()
    reduced = pin.buildReducedModel(model, _locked_joint_ids(model), q_ref)
    return reduced


def full_configuration(arm_q: dict[str, np.ndarray]) -> np.ndarray:
    """Full-model configuration (for meshcat): half_sitting with the given arms' angles."""
    model, q_ref = full_model()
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


def joint_limits(arm: str) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) limits of ``arm``'s 4 joints (rad), from the URDF (read-only)."""
    return _joint_limits(ARMS[check_arm(arm)])


@lru_cache(maxsize=None)
def _joint_limits(arm: str):
    model = reduced_model()
    qi = [model.idx_qs[model.getJointId(joint_name(arm, j))] for j in JOINTS]
    limits = np.array(model.lowerPositionLimit[qi]), np.array(model.upperPositionLimit[qi])
    for a in limits:
        a.setflags(write=False)
    return limits


@lru_cache(maxsize=None)
def _arm_model(arm: str):
    """What :func:`arm_points` needs of one arm: the reduced model and its data, where the
    arm's 4 angles go in its configuration, its joints and the scoop's frame."""
    model = reduced_model()
    joints = [model.getJointId(joint_name(arm, j)) for j in JOINTS]
    return (model, model.createData(), [model.idx_qs[j] for j in joints], joints,
            model.getFrameId(scoop_frame(arm)), reduced_q({}))


def arm_points(arm: str, q) -> np.ndarray:
    """Forward kinematics: the world positions of ``arm``'s 4 joints and its scoop point at
    joint angles ``q``, a (5, 3) array (Pinocchio's ``forwardKinematics``; the other arm's
    angles do not move this one)."""
    model, data, joints, scoop = _forward_kinematics(arm, q)
    return np.array([data.oMi[j].translation for j in joints]
                    + [pin.updateFramePlacement(model, data, scoop).translation])


def scoop_point(arm: str, q) -> np.ndarray:
    """World position of ``arm``'s scoop point at joint angles ``q``: the one point that
    touches objects."""
    model, data, _, scoop = _forward_kinematics(arm, q)
    return pin.updateFramePlacement(model, data, scoop).translation.copy()


def _forward_kinematics(arm: str, q):
    """Pinocchio's forward kinematics of the reduced model with ``arm`` at ``q`` (the other
    arm at home): (model, data holding every joint's placement, the arm's joint ids, the
    scoop's frame id)."""
    model, data, slots, joints, scoop, configuration = _arm_model(ARMS[check_arm(arm)])
    configuration = configuration.copy()
    configuration[slots] = check_q(q)
    pin.forwardKinematics(model, data, configuration)
    return model, data, joints, scoop


def both_arms_points(acting_arm: int, q, home=HOME) -> list[np.ndarray]:
    """(5, 3) FK points of each arm (for the camera): ``acting_arm`` (0 left, 1 right) at q,
    the other at rest in ``home`` (the scene's start posture)."""
    check.index("acting_arm", acting_arm, len(ARMS), *ARM_INDEX)
    return [arm_points(arm, q) if index == acting_arm else home_points(arm, home)
            for index, arm in enumerate(ARMS)]


def home_points(arm: str, home=HOME) -> np.ndarray:
    """(5, 3) FK points of ``arm`` at rest in the posture ``home`` (read-only, shared by
    every caller)."""
    return _rest_points(ARMS[check_arm(arm)], tuple(float(a) for a in check_q(home, "home")))


@lru_cache(maxsize=None)
def _rest_points(arm: str, home: tuple) -> np.ndarray:
    points = arm_points(arm, np.array(home))
    points.setflags(write=False)                # shared by every caller
    return points


def command_to_velocity(command, max_speed: float):
    """Actor command in [0, 1] -> joint velocity in [-max_speed, +max_speed] (rad/s):
    0 -> -max_speed, 0.5 -> 0, 1 -> +max_speed (docs/deviations.md). ``command`` is one
    number or a list or array of them, each in [0, 1]; ``max_speed`` a finite number >= 0.
    Anything else is refused by name (a NaN gave NaN)."""
    c = check_commands("command", command, np.ndim(command) if _flat(command) else 1)
    return _velocity(c if c.ndim else float(c), check.number("max_speed", max_speed, 0.0))


def integrate(q, command, max_speed: float, dt: float, lower, upper) -> np.ndarray:
    """One Euler step of the joint angles under velocity commands, clipped to the limits:
    the new angles (Alg.1 L23). Checked: ``q``, ``lower`` and ``upper`` finite angles of one
    shape, ``command`` as many commands in [0, 1] (a list too), ``max_speed`` and ``dt``
    finite numbers >= 0; anything else refused by name (a NaN command, or dt = inf with
    max_speed = -1, gave NaN angles). The plain step loop calls :func:`euler_step`, its
    commands made and clipped there."""
    q = check.real_array("q", q, (None,), "joint angles in rad")
    shape = q.shape
    command = check_commands("command", command, 1, shape)
    lower = check.real_array("lower", lower, shape, "the joints' lower limits in rad")
    upper = check.real_array("upper", upper, shape, "the joints' upper limits in rad")
    return euler_step(q, command, check.number("max_speed", max_speed, 0.0),
                      check.number("dt", dt, 0.0), lower, upper)


def euler_step(q, command, max_speed: float, dt: float, lower, upper) -> np.ndarray:
    """:func:`integrate` unchecked: for the step loop, whose inputs are made checked."""
    return np.minimum(np.maximum(q + _velocity(command, max_speed) * dt, lower), upper)


def _velocity(command, max_speed: float):
    return (2.0 * command - 1.0) * max_speed


def _flat(value) -> bool:
    """Whether ``value`` has a shape numpy can tell (a ragged list has none)."""
    try:
        np.shape(value)
        return True
    except ValueError:
        return False


def check_commands(name: str, command, ndim: int, shape: tuple | None = None) -> np.ndarray:
    """``command`` as an array of finite commands in [0, 1] of ``shape`` (any, of ``ndim``
    axes, when None), or a ValueError naming it."""
    arr = check.real_array(name, command, shape or (None,) * ndim,
                           "actor commands in [0, 1], 0.5 = rest")
    if np.count_nonzero((arr >= 0.0) & (arr <= 1.0)) != arr.size:
        raise ValueError(f"{name} must be actor commands in [0, 1] (0.5 = rest), got "
                         f"{check.brief(arr.tolist())}")
    return arr
