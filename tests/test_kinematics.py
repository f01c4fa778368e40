"""The arms' model: Pinocchio's forward kinematics of the reduced iCub, joint limits,
velocity integration and input checks (the compiled chain against it: tests/test_compiled.py)."""
import itertools
import os

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as kin


def pinocchio_points(arm, q):
    """Joint origins and scoop point of ``arm`` by pin.forwardKinematics (the oracle)."""
    model = kin.reduced_model()
    data = model.createData()
    pin.forwardKinematics(model, data, kin.reduced_q({arm: q}))
    pin.updateFramePlacements(model, data)
    joints = [data.oMi[model.getJointId(kin.joint_name(arm, j))].translation for j in kin.JOINTS]
    scoop = data.oMf[model.getFrameId(kin.scoop_frame(arm))].translation
    return np.array(joints + [scoop])


def configurations(arm, n, rng):
    """Random configurations within the limits, every limit corner, and limit/random mixes."""
    lower, upper = kin.joint_limits(arm)
    qs = list(lower + rng.random((n, 4)) * (upper - lower))
    qs += [np.where(np.array(bits), upper, lower) for bits in itertools.product([0, 1], repeat=4)]
    for _ in range(50):
        q = lower + rng.random(4) * (upper - lower)
        at_limit = rng.random(4) < 0.5
        qs.append(np.where(at_limit, np.where(rng.random(4) < 0.5, lower, upper), q))
    return qs


@pytest.mark.parametrize("arm", kin.ARMS)
def test_arm_points_are_the_joints_and_the_scoop_frame_of_pinocchios_model(arm):
    """The model's forward kinematics picks the arm's 4 joints and its scoop's frame out of
    Pinocchio's whole-model computation, the other arm anywhere."""
    rng = np.random.default_rng(7)
    qs = configurations(arm, 200, rng)
    for q in qs:
        np.testing.assert_array_equal(kin.arm_points(arm, q), pinocchio_points(arm, q))
        np.testing.assert_array_equal(kin.scoop_point(arm, q), pinocchio_points(arm, q)[4])
    assert len(qs) > 250


def test_model_comes_from_installed_example_robot_data():
    urdf, srdf, _ = kin.icub_paths()
    assert os.path.isfile(urdf) and os.path.isfile(srdf)
    assert "example-robot-data" in urdf or "example_robot_data" in urdf
    model = kin.reduced_model()
    assert model.nq == 8
    assert [model.names[i] for i in range(1, 9)] == [
        kin.joint_name(a, j) for a in kin.ARMS for j in kin.JOINTS]


def test_home_posture_is_valid_and_symmetric():
    for arm in kin.ARMS:
        lower, upper = kin.joint_limits(arm)
        assert np.all(kin.HOME_ANGLES >= lower) and np.all(kin.HOME_ANGLES <= upper)
    left = kin.scoop_point("left", kin.HOME_ANGLES)
    right = kin.scoop_point("right", kin.HOME_ANGLES)
    # Torso straight: the two hands mirror each other across the y = 0 plane.
    np.testing.assert_allclose(left * [1, -1, 1], right, atol=1e-6)
    assert left[0] < 0 and left[1] < 0 < right[1]   # in front (-x), left hand at -y


@settings(max_examples=200, deadline=None)
@given(start=st.lists(st.floats(0, 1), min_size=4, max_size=4),
       commands=st.lists(st.lists(st.floats(0, 1), min_size=4, max_size=4),
                         min_size=1, max_size=60),
       arm=st.sampled_from(kin.ARMS))
def test_integration_never_leaves_the_limits(start, commands, arm):
    lower, upper = kin.joint_limits(arm)
    q = lower + np.array(start) * (upper - lower)
    for command in commands:
        before = q
        q = kin.integrate(q, np.array(command), kin.MAX_JOINT_SPEED, kin.DT, lower, upper)
        assert np.all(q >= lower) and np.all(q <= upper)
        assert np.all(np.abs(q - before) <= kin.MAX_JOINT_SPEED * kin.DT + 1e-12)


def test_command_mapping_spans_the_velocity_range():
    assert kin.command_to_velocity(0.0, 1.5) == -1.5
    assert kin.command_to_velocity(0.5, 1.5) == 0.0
    assert kin.command_to_velocity(1.0, 1.5) == 1.5


def test_bad_arm_and_bad_configuration_raise_clear_errors():
    with pytest.raises(ValueError, match="arm"):
        kin.scoop_point("middle", kin.HOME_ANGLES)
    with pytest.raises(ValueError, match=r"q must have shape \(4,\)"):
        kin.scoop_point("left", np.zeros(3))
    with pytest.raises(ValueError, match="q must be finite"):
        kin.scoop_point("left", [0.0, np.nan, 0.0, 0.5])
    with pytest.raises(ValueError, match="arm"):
        kin.full_configuration({"third": kin.HOME_ANGLES})


def test_both_arms_points_checks_the_arm_index_and_the_angles():
    for bad in (5, -1, "left", True):
        with pytest.raises(ValueError, match="acting_arm must be an arm index"):
            kin.both_arms_points(bad, kin.HOME_ANGLES)
    with pytest.raises(ValueError, match="q must be finite"):
        kin.both_arms_points(0, [np.nan, 0, 0, 0.5])
    assert len(kin.both_arms_points(1, kin.HOME_ANGLES)) == 2


def test_checked_inputs_and_shared_state_cannot_be_changed_by_mistake():
    for bad in (np.zeros(5), np.zeros((2, 2))):
        with pytest.raises(ValueError, match=r"q must have shape \(4,\)"):
            kin.scoop_point("left", bad)
    with pytest.raises(ValueError, match=r"arm index 0\.\.1"):
        kin.both_arms_points(2, kin.HOME_ANGLES)
    with pytest.raises(ValueError, match="read-only"):       # one pair per arm, shared
        kin.joint_limits("left")[0][0] = 1.0
    idle = kin.both_arms_points(0, kin.HOME_ANGLES)[1]        # the other arm's home points
    with pytest.raises(ValueError, match="read-only"):
        idle[4, 0] = 1.0


@pytest.mark.parametrize("call,message", [
    (lambda: kin.scoop_point("middle", kin.HOME_ANGLES), "arm must be one of"),
    (lambda: kin.arm_points(5, kin.HOME_ANGLES), "arm must be one of"),
    (lambda: kin.arm_points("left", [0.0, 0.3]), r"q must have shape \(4,\)"),
    (lambda: kin.reduced_q({"middle": kin.HOME_ANGLES}), "arm must be one of"),
    (lambda: kin.reduced_q([kin.HOME_ANGLES]), r"arm_q must be a dict \{arm: 4 joint angles\}"),
    (lambda: kin.full_configuration({"left": [np.inf, 0, 0, 0.5]}), r"arm_q\['left'\] must be finite"),
    (lambda: kin.joint_limits(["left"]), "arm must be one of"),
    (lambda: kin.scoop_frame("l"), "arm must be one of"),
    (lambda: kin.joint_name("left", "wrist"), "joint must be one of"),
    (lambda: kin.both_arms_points(1.0, kin.HOME_ANGLES), "acting_arm must be an arm index"),
    (lambda: kin.scoop_point("left", "0 0 0 0"), r"q must be numbers of shape \(4,\)"),
])
def test_public_functions_refuse_bad_arms_shapes_and_values_by_name(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_the_checked_doors_still_take_what_they_took():
    assert kin.joint_limits(np.str_("right")) is kin.joint_limits("right")   # one pair per arm
    np.testing.assert_array_equal(kin.scoop_point("left", list(kin.HOME_ANGLES)),
                                  kin.scoop_point("left", kin.HOME_ANGLES))
    assert kin.reduced_q({}).shape == (8,) and kin.both_arms_points(np.int64(1), kin.HOME_ANGLES)


@pytest.mark.parametrize("call, message", [
    (lambda q, lo, hi: kin.command_to_velocity(float("nan"), 1.0), r"command must be finite, got nan"),
    (lambda q, lo, hi: kin.command_to_velocity(0.5, -1.0), r"max_speed must be a finite number >= 0, got -1"),
    (lambda q, lo, hi: kin.command_to_velocity(1.5, 1.0), r"command must be actor commands in \[0, 1\]"),
    (lambda q, lo, hi: kin.integrate(q, [float("nan")] * 4, 1.0, 0.05, lo, hi), r"command must be finite"),
    (lambda q, lo, hi: kin.integrate(q, [0.5] * 4, -1.0, float("inf"), lo, hi), r"max_speed must be a finite number >= 0, got -1"),
    (lambda q, lo, hi: kin.integrate(q, [0.5] * 4, 1.0, float("inf"), lo, hi), r"dt must be a finite number >= 0, got inf"),
    (lambda q, lo, hi: kin.integrate(q, [0.5] * 3, 1.0, 0.05, lo, hi), r"command must have shape \(4,\)"),
    (lambda q, lo, hi: kin.integrate(q * np.nan, [0.5] * 4, 1.0, 0.05, lo, hi), r"q must be finite"),
    (lambda q, lo, hi: kin.integrate(q, "0.5", 1.0, 0.05, lo, hi), r"command must be real numbers"),
], ids=["velocity-nan", "velocity-speed", "velocity-1.5", "integrate-nan", "integrate-dt-inf-speed-minus-1",
        "integrate-dt-inf", "integrate-3-commands", "integrate-q-nan", "integrate-string"])
def test_the_step_of_the_joints_refuses_what_is_not_a_command_by_name(call, message):
    """command_to_velocity(nan, 1) returned NaN, integrate with a NaN command or with dt =
    inf and max_speed = -1 gave NaN angles, a list command a TypeError."""
    lower, upper = kin.joint_limits("left")
    with pytest.raises(ValueError, match=message):
        call(0.5 * (lower + upper), lower, upper)


def test_the_step_of_the_joints_takes_a_list_command_as_the_loop_takes_an_array():
    lower, upper = kin.joint_limits("right")
    q = 0.5 * (lower + upper)
    command = [0.0, 0.25, 0.5, 1.0]
    np.testing.assert_array_equal(kin.integrate(q, command, 1.2, 0.05, lower, upper),
                                  kin.euler_step(q, np.array(command), 1.2, 0.05, lower, upper))
    np.testing.assert_array_equal(kin.command_to_velocity(command, 2.0), [-2.0, -1.0, 0.0, 2.0])
