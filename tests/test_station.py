"""Port contract of the station and of the baseline controller; static support torques."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hosc.control.joint_pd import CalcStaticSupportTorques, JointPdController
from hosc.diagrams.station import MakeStarlethStation
from hosc.model.naming import FEET
from hosc.scenario import Scenario


def test_station_ports_have_the_documented_names_and_sizes():
    station, plant, _, _ = MakeStarlethStation(Scenario())
    assert station.GetInputPort("tau_desired").size() == 12
    assert station.GetOutputPort("state").size() == 37
    assert station.GetOutputPort("imu_linear_acceleration").size() == 3
    assert station.GetOutputPort("imu_angular_velocity").size() == 3
    for name in ("contact_results", "query_object"):
        station.GetOutputPort(name)
    assert plant.num_actuators() == 12


def test_accelerometer_reads_zero_in_free_fall():
    # Proper acceleration: with no contact and no joint torque every body falls with g, so the
    # base's accelerometer reads zero, and the gyroscope reads the zero angular velocity. The
    # discrete plant's outputs are sampled, so read them after a few steps.
    station, plant, _, _ = MakeStarlethStation(Scenario())
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    station.GetInputPort("tau_desired").FixValue(context, np.zeros(12))
    plant_context = plant.GetMyMutableContextFromRoot(context)
    q = plant.GetPositions(plant_context)
    q[6] = 2.0
    plant.SetPositions(plant_context, q)
    np.testing.assert_allclose(station.GetOutputPort("imu_linear_acceleration").Eval(context), [0, 0, 9.81], atol=1e-9)
    simulator.AdvanceTo(0.01)
    np.testing.assert_allclose(station.GetOutputPort("imu_linear_acceleration").Eval(context), 0.0, atol=1e-9)
    np.testing.assert_allclose(station.GetOutputPort("imu_angular_velocity").Eval(context), 0.0, atol=1e-12)


def test_static_support_torques_balance_equation_1(robot_model, stand_positions):
    robot_model.SetState(stand_positions, np.zeros(18))
    tau, F_s = CalcStaticSupportTorques(robot_model)
    J_s = robot_model.CalcSupportJacobian(FEET)
    residual = robot_model.CalcGravityTerm() + J_s.T @ F_s - robot_model.S.T @ tau
    np.testing.assert_allclose(residual, 0.0, atol=1e-9)
    # The feet push down with the robot's weight in total.
    assert F_s.reshape(4, 3)[:, 2].sum() == pytest.approx(-robot_model.total_mass() * 9.81)


def test_controller_ports_and_bad_gains(robot_model):
    controller = JointPdController(model=robot_model, q_desired=np.zeros(12), kp=1.0, kd=0.1, period=0.0025)
    assert controller.GetInputPort("state").size() == 37
    assert controller.GetOutputPort("tau_desired").size() == 12
    assert not controller.HasDirectFeedthrough(0, 0)
    with pytest.raises(ValueError, match=r"kp=-1\.0 is out of range; allowed: kp >= 0"):
        JointPdController(model=robot_model, q_desired=np.zeros(12), kp=-1.0, kd=0.1, period=0.0025)
