"""Closed-form leg kinematics against Drake's forward kinematics of the robot file."""

import numpy as np
import pytest

from hosc.model.leg_kinematics import foot_position_in_base, leg_inverse_kinematics
from hosc.model.naming import LEGS, is_front, leg_joint_names


@pytest.mark.parametrize("leg", LEGS)
def test_forward_kinematics_matches_the_robot_file(robot_model, leg):
    plant, context = robot_model.plant, robot_model.plant.CreateDefaultContext()
    rng = np.random.default_rng(1)
    for _ in range(5):
        angles = rng.uniform(-0.6, 0.6, 3)
        for name, angle in zip(leg_joint_names(leg), angles, strict=True):
            plant.GetJointByName(name).set_angle(context, angle)
        p_BF = plant.CalcPointsPositions(
            context, plant.GetFrameByName(f"{leg}_FOOT"), np.zeros(3), plant.GetFrameByName("base")
        ).ravel()
        np.testing.assert_allclose(foot_position_in_base(leg, angles), p_BF, atol=1e-12)


@pytest.mark.parametrize("leg", LEGS)
def test_inverse_kinematics_recovers_the_joint_angles_on_the_x_branch(leg):
    rng = np.random.default_rng(2)
    sign = 1.0 if is_front(leg) else -1.0
    tested = 0
    while tested < 20:
        angles = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1.0, 1.0), sign * rng.uniform(0.3, 2.0)])
        p = foot_position_in_base(leg, angles)
        if p[2] >= 0.0:  # the solution branch is the one with the foot below the hip
            continue
        tested += 1
        np.testing.assert_allclose(leg_inverse_kinematics(leg, p), angles, atol=1e-9)


def test_inverse_kinematics_rejects_a_point_out_of_reach():
    with pytest.raises(
        ValueError,
        match=r"foot target of LF at distance 0\.500 m from the hip is "
        r"out of reach; allowed: 0\.000 to 0\.400 m",
    ):
        leg_inverse_kinematics("LF", np.array([0.25, 0.185, -0.5]))


def test_unknown_leg_is_named():
    with pytest.raises(ValueError, match=r"leg='XX' is not a leg; allowed: LF, RF, LH, RH"):
        foot_position_in_base("XX", np.zeros(3))
