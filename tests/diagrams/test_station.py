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


def _standing_station(lift: float):
    """The station with the robot standing on flat ground at its initial pose, raised by `lift` [m]."""
    from hosc.model.initial_state import MakeInitialPositions

    scenario = Scenario()
    station, plant, _, terrain = MakeStarlethStation(scenario)
    context = station.CreateDefaultContext()
    station.GetInputPort("tau_desired").FixValue(context, np.zeros(12))
    q = MakeInitialPositions(scenario.initial_state, terrain)
    q[6] += lift
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q)
    return station, plant, context


def test_the_foot_switches_see_the_feet_on_the_ground_and_not_in_the_air():
    # Resting on the ground the feet press into it (point contact at the foot spheres); raised by a centimetre
    # no foot touches it. The switch's threshold is 0.5 N; standing, each foot carries about a quarter of 224 N.
    # The discrete plant's contact results are sampled at its steps: take two (2 ms, in which a raised robot
    # falls by 0.02 mm).
    for lift, expected in ((-0.001, np.ones(4)), (0.01, np.zeros(4))):
        station, _, context = _standing_station(lift)
        Simulator(station, context).AdvanceTo(0.002)
        np.testing.assert_array_equal(station.GetOutputPort("foot_contact").Eval(context), expected)


def test_the_run_monitor_ends_the_run_at_a_fall_and_names_its_reason():
    from pydrake.common.value import AbstractValue
    from pydrake.multibody.plant import ContactResults
    from pydrake.systems.analysis import SimulatorStatus

    from hosc.metrics.run_monitor import FallConfig, RunMonitor

    station, plant, _ = _standing_station(0.0)
    fall = FallConfig(max_base_drop=0.1, max_tilt_deg=30.0)
    for q_change, reason in (
        ({6: 0.145}, "base height 0.145 m is more than 0.1 m below its initial 0.345 m"),
        ({0: np.cos(np.radians(20)), 1: np.sin(np.radians(20))}, "base tilted past 30.0 deg"),
    ):
        monitor = RunMonitor(plant=plant, fall=fall, initial_base_height=0.345)
        simulator = Simulator(monitor)
        context = simulator.get_mutable_context()
        x = np.zeros(37)
        x[0], x[6] = 1.0, 0.345
        for index, value in q_change.items():
            x[index] = value
        monitor.GetInputPort("state").FixValue(context, x)
        monitor.GetInputPort("contact_results").FixValue(context, AbstractValue.Make(ContactResults()))
        status = simulator.AdvanceTo(1.0)
        assert status.reason() == SimulatorStatus.ReturnReason.kReachedTerminationCondition
        assert context.get_time() == 0.0  # the first sample sees the fall
        metrics = monitor.Metrics(context)
        assert metrics["fell"] is True and metrics["fall_reason"].startswith(reason)
    # Upright at its initial height it runs to the end, and says it did not fall.
    monitor = RunMonitor(plant=plant, fall=fall, initial_base_height=0.345)
    simulator = Simulator(monitor)
    context = simulator.get_mutable_context()
    x = np.zeros(37)
    x[0], x[6] = 1.0, 0.345
    monitor.GetInputPort("state").FixValue(context, x)
    monitor.GetInputPort("contact_results").FixValue(context, AbstractValue.Make(ContactResults()))
    simulator.AdvanceTo(0.1)
    metrics = monitor.Metrics(context)
    assert metrics["fell"] is False and metrics["base_height_min_m"] == pytest.approx(0.345)
    assert metrics["foot_slip_max_m"] == 0.0 and "base_pos_rms_error_m" not in metrics


class _Contact:
    """A point contact between the terrain (body 0) and `body`, the force on the body and the terrain's normal."""

    def __init__(self, body, force, normal=(0.0, 0.0, 1.0), slip=0.0):
        from types import SimpleNamespace

        self._body, self._force, self._slip = body, np.array(force, dtype=float), slip
        self._pair = SimpleNamespace(nhat_BA_W=np.array(normal, dtype=float))

    def bodyA_index(self):
        return 0

    def bodyB_index(self):
        return self._body

    def contact_force(self):
        return self._force

    def point_pair(self):
        return self._pair

    def slip_speed(self):
        return self._slip


class _Contacts:
    def __init__(self, contacts):
        self._contacts = contacts

    def num_point_pair_contacts(self):
        return len(self._contacts)

    def point_pair_contact_info(self, i):
        return self._contacts[i]


def test_the_run_monitor_reads_the_friction_ratio_of_every_pressing_contact_and_apart_of_the_loaded_ones():
    # A touchdown's impact (5 N pressing, 4 N sideways: 0.8) counts in friction_ratio_max only; a loaded foot
    # (60 N, 18 N sideways: 0.3) in both; a grazing one (1 N, 1 N sideways) in neither. On a tilted terrain normal
    # the ratio is taken along it.
    from hosc.metrics.run_monitor import LOADED_NORMAL_FORCE, MIN_NORMAL_FORCE_FOR_RATIO, FallConfig, RunMonitor

    _, plant, _ = _standing_station(0.0)
    monitor = RunMonitor(plant=plant, fall=FallConfig(), initial_base_height=0.345)
    feet = [int(plant.GetFrameByName(foot).body().index()) for foot in FEET]
    assert MIN_NORMAL_FORCE_FOR_RATIO < 5.0 < LOADED_NORMAL_FORCE < 60.0
    c, s = np.cos(0.2), np.sin(0.2)
    tilted = (s, 0.0, c)  # a normal tilted 0.2 rad about y; a force of 60 N along it and 18 N across it
    contacts = [
        _Contact(feet[0], (4.0, 0.0, 5.0), slip=0.01),
        _Contact(feet[1], (60 * s + 18 * c, 0.0, 60 * c - 18 * s), normal=tilted),
        _Contact(feet[2], (1.0, 0.0, 1.0)),
    ]
    speeds, ratio_max, loaded_max = monitor._foot_contacts(_Contacts(contacts))
    assert ratio_max == pytest.approx(0.8) and loaded_max == pytest.approx(0.3)
    assert speeds == {0: 0.01, 1: 0.0, 2: 0.0}
    assert monitor._foot_contacts(_Contacts(contacts[2:])) == ({2: 0.0}, 0.0, 0.0)


def test_the_run_monitors_roll_and_pitch_are_drakes():
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RollPitchYaw

    from hosc.metrics.run_monitor import RollPitchDegrees

    rng = np.random.default_rng(3)
    for k in range(2000):
        # Random attitudes, near-level ones (the walks') and pitches near +-90 degrees; quaternions of any norm.
        if k % 3 == 0:
            wxyz = rng.normal(size=4)
        else:
            rpy = rng.uniform(-np.pi, np.pi, 3)
            rpy[1] = rng.choice([rng.uniform(-0.3, 0.3), np.sign(rng.normal()) * rng.uniform(1.5, np.pi / 2)])
            wxyz = RollPitchYaw(rpy).ToQuaternion().wxyz()
            if k % 3 == 1:
                rpy[:2] *= 0.05
                wxyz = RollPitchYaw(rpy).ToQuaternion().wxyz()
        scale = rng.uniform(0.5, 2.0)
        expected = np.degrees(RollPitchYaw(Quaternion(wxyz / np.linalg.norm(wxyz))).vector()[:2])
        np.testing.assert_allclose(RollPitchDegrees(*(scale * wxyz)), expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("actuators", ["ideal", "sea"])
def test_the_station_is_named_station_whatever_its_actuators(actuators):
    # The diagram's name labels it in --graphviz and in every connection map.
    station, _, _, _ = MakeStarlethStation(Scenario(actuators=actuators))
    assert station.get_name() == "station"


def test_the_sea_bank_reads_each_joint_where_the_plant_keeps_it():
    # The bank takes the plant's state as it is: its layout must be where Drake puts each joint's angle and
    # rate, in hosc.model.naming.JOINTS order.
    from hosc.actuators.sea import SeaActuatorBank
    from hosc.model.naming import JOINTS

    station, plant, _, _ = MakeStarlethStation(Scenario(actuators="sea"))
    bank = next(system for system in station.GetSystems() if isinstance(system, SeaActuatorBank))
    positions, velocities = [], []
    for name in JOINTS:
        joint = plant.GetJointByName(name)
        positions.append(joint.position_start())
        velocities.append(plant.num_positions() + joint.velocity_start())
    np.testing.assert_array_equal(bank._layout, [positions, velocities])
    assert bank.GetInputPort("joint_state").size() == plant.num_positions() + plant.num_velocities()
