"""The state estimator on the simulated robot: noisy sensors, and the controller running on the estimate."""

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.estimation.sensors import SensorModel, SensorParameters
from hosc.metrics.estimator_metrics import EstimatorMetrics
from hosc.model.starleth import FOOT_RADIUS
from hosc.scenario import load_scenario

PERIOD = 0.0025


def _simulate_with_covariance(scenario_name, text, duration, sample_period=0.05):
    scenario = load_scenario(scenario_name=scenario_name, scenario_text=text)
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.Initialize()
    context = simulator.get_mutable_context()
    estimator_context = simulation.estimator.GetMyContextFromRoot(context)
    yaw_variance, xy_variance = [], []
    t = 0.0
    while t < duration - 1e-9:
        t += sample_period
        simulator.AdvanceTo(t)
        ekf = simulation.estimator.Filter(estimator_context)
        # The variance of an unobservable direction n is 1 / (n^T P^-1 n): an update adds H^T R^-1 H to the
        # information P^-1, which H n = 0 leaves unchanged along n; a prediction only adds noise.
        information = np.linalg.inv(ekf.P)
        null = ekf.UnobservableDirections()
        yaw_variance.append(1.0 / (null[:, 3] @ information @ null[:, 3]))
        xy_variance.append(
            1.0 / (null[:, 0] @ information @ null[:, 0]) + 1.0 / (null[:, 1] @ information @ null[:, 1])
        )
    return simulation, simulator.get_context(), np.array(yaw_variance), np.array(xy_variance)


@pytest.mark.slow
def test_standing_ten_seconds_on_noisy_sensors_the_estimate_holds():
    simulation, context, yaw_variance, xy_variance = _simulate_with_covariance(
        "Stand", "{estimator: ekf, simulation_duration: 10.0}", 10.0
    )
    truth = simulation.state_log.FindLog(context)
    estimate = simulation.estimate_log.FindLog(context)
    metrics = EstimatorMetrics(truth.data(), estimate.data())
    assert metrics["est_velocity_rmse_mps"] < 0.005
    after_two_seconds = truth.sample_times() >= 2.0
    # Standing still, the horizontal accelerometer bias is indistinguishable from a tilt (it is observable only
    # as the body rotates), so the estimate tilts by |b_xy| / g; on top of that, fusing gyro and accelerometer
    # leaves a tilt noise of about sqrt(sigma_omega sigma_f / g) per axis (the two noise densities balanced by
    # the filter's time constant). The largest tilt error after 2 s stays within that bias plus 5 of those.
    parameters = load_scenario(scenario_name="Stand").sensors
    b_f, _ = simulation.sensors.biases(simulation.sensors.GetMyContextFromRoot(context))
    bias_tilt = np.degrees(np.hypot(b_f[0], b_f[1]) / 9.81)
    noise_tilt = np.degrees(np.sqrt(parameters.gyro_noise_density * parameters.accelerometer_noise_density / 9.81))
    tilt_max = _max_tilt_error_deg(truth.data()[:, after_two_seconds], estimate.data()[:, after_two_seconds])
    assert tilt_max <= bias_tilt + 5.0 * noise_tilt
    # Position and yaw are unobservable: their variances never decrease (to rounding).
    assert np.all(np.diff(yaw_variance) >= -1e-9 * yaw_variance[1:])
    assert np.all(np.diff(xy_variance) >= -1e-9 * xy_variance[1:])
    assert yaw_variance[-1] > yaw_variance[0] and xy_variance[-1] > xy_variance[0]


def _max_tilt_error_deg(truth, estimate):
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RollPitchYaw, RotationMatrix

    worst = 0.0
    for k in range(truth.shape[1]):
        R_true = RotationMatrix(Quaternion(truth[:4, k] / np.linalg.norm(truth[:4, k])))
        R_estimate = RotationMatrix(Quaternion(estimate[:4, k] / np.linalg.norm(estimate[:4, k])))
        rpy = RollPitchYaw(R_estimate.multiply(R_true.inverse())).vector()
        worst = max(worst, np.degrees(np.hypot(rpy[0], rpy[1])))
    return worst


def _sensor_samples(parameters, generator_seed: int, samples: int) -> np.ndarray:
    """The gyro and encoder readings at each sample of a SensorModel on a robot at rest, seeded through Drake."""
    sensors = SensorModel(parameters, period=PERIOD)
    simulator = Simulator(sensors)
    context = simulator.get_mutable_context()
    sensors.SetRandomContext(context, RandomGenerator(generator_seed))
    state = np.zeros(37)
    state[0] = 1.0
    sensors.GetInputPort("state").FixValue(context, state)
    sensors.GetInputPort("imu_linear_acceleration").FixValue(context, [0.0, 0.0, 9.81])
    sensors.GetInputPort("imu_angular_velocity").FixValue(context, np.zeros(3))
    sensors.GetInputPort("foot_contact").FixValue(context, np.ones(4))
    sensors.GetInputPort("planned_support").FixValue(context, np.ones(4))
    simulator.Initialize()
    readings = []
    for k in range(samples):
        # Half a period past each sample instant (the samples are at multiples of PERIOD).
        simulator.AdvanceTo((k + 0.5) * PERIOD)
        readings.append(
            np.concatenate(
                [
                    sensors.GetOutputPort("imu_angular_rate").Eval(context),
                    sensors.GetOutputPort("q_joint_measured").Eval(context),
                ]
            )
        )
    return np.array(readings)


def test_sensor_noise_has_the_configured_statistics_and_is_reproducible():
    parameters = SensorParameters(encoder_resolution=0.0)
    outputs = [_sensor_samples(parameters, seed, 4000) for seed in (3, 3, 4)]
    np.testing.assert_array_equal(outputs[0], outputs[1])
    assert not np.array_equal(outputs[0], outputs[2])
    gyro_white = np.diff(outputs[0][:, :3], axis=0).std(axis=0) / np.sqrt(2.0)
    np.testing.assert_allclose(gyro_white, parameters.gyro_noise_density / np.sqrt(PERIOD), rtol=0.06)
    np.testing.assert_allclose(outputs[0][:, 3:].std(axis=0), parameters.encoder_noise, rtol=0.08)


def test_quantized_encoders_read_multiples_of_their_resolution():
    parameters = SensorParameters()
    sensors = SensorModel(parameters, period=PERIOD)
    context = sensors.CreateDefaultContext()
    state = np.zeros(37)
    state[0] = 1.0
    state[7:19] = np.linspace(-1.0, 1.0, 12)
    sensors.GetInputPort("state").FixValue(context, state)
    q = sensors.GetOutputPort("q_joint_measured").Eval(context)
    np.testing.assert_allclose(
        q / parameters.encoder_resolution, np.round(q / parameters.encoder_resolution), atol=1e-9
    )
    assert np.max(np.abs(q - state[7:19])) <= parameters.encoder_resolution


@pytest.mark.parametrize(
    "text, message",
    [
        ("{estimator: kalman}", "estimator='kalman' is not allowed; allowed: ground_truth, ekf"),
        (
            "{sensors: {gyro_noise_density: -0.1}}",
            "sensors.gyro_noise_density=-0.1 is out of range; allowed: 0 <= sensors.gyro_noise_density < inf",
        ),
        (
            "{ekf: {accelerometer_noise_density: -1.0}}",
            "ekf.accelerometer_noise_density=-1.0 is out of range; allowed: 0 <= ekf.accelerometer_noise_density < inf",
        ),
        (
            "{sensors: {contact_source: psychic}}",
            "sensors.contact_source='psychic' is not allowed; allowed: force_and_plan, force, plan",
        ),
    ],
)
def test_bad_estimator_settings_name_the_field(text, message):
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="Stand", scenario_text=text)
    assert str(error.value) == message


@pytest.mark.slow
def test_flatwalk_walks_its_two_metres_on_the_estimate():
    scenario = load_scenario(scenario_name="FlatWalk", scenario_text="{estimator: ekf}")
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(simulation.plan.duration() + 0.5)
    context = simulator.get_context()
    assert not simulation.Metrics(context)["fell"]
    truth = simulation.state_log.FindLog(context)
    metrics = EstimatorMetrics(truth.data(), simulation.estimate_log.FindLog(context).data())
    assert metrics["est_horizontal_velocity_rmse_mps"] <= 0.03
    assert metrics["est_xy_drift_ratio"] <= 0.05
    assert metrics["est_z_drift_m"] <= 0.02
    assert metrics["est_roll_pitch_rmse_deg"] <= 0.5
    walk = simulation.Metrics(context)
    assert walk["distance_m"] >= 0.95 * scenario.gait.distance
    assert walk["support_margin_min_m"] > 0.0


def _walk_on_the_estimate(scenario_name, text):
    scenario = load_scenario(scenario_name=scenario_name, scenario_text=text)
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(simulation.plan.duration() + 0.5)
    return scenario, simulation, simulator.get_context()


@pytest.mark.slow
def test_stemwalk_on_the_estimate_has_no_rolling_bias():
    # The spherical feet roll on the stem's inclined surface. A rolling correction along e_z instead of the terrain's
    # normal misplaces each new foothold along the walk: the estimate drifts 1.1 % of the path (0.59 mm/s, 1.2 % of
    # the walking speed) and its touchdowns land up to 20 mm off.
    scenario, simulation, context = _walk_on_the_estimate("StemWalk", "{estimator: ekf}")
    metrics = simulation.Metrics(context)
    assert not metrics["fell"]
    assert metrics["distance_m"] >= 0.95 * scenario.gait.distance
    truth = simulation.state_log.FindLog(context)
    estimate = simulation.estimate_log.FindLog(context).data()[:, : truth.data().shape[1]]
    displacement_error = (estimate[4:6, -1] - estimate[4:6, 0]) - (truth.data()[4:6, -1] - truth.data()[4:6, 0])
    walking_time = simulation.plan.duration()
    assert np.linalg.norm(displacement_error) / walking_time < 0.01 * scenario.gait.speed
    assert metrics["est_xy_drift_ratio"] < 0.005
    # The plan is re-anchored on the estimated feet: with the e_z correction the feet landed up to 20 mm off their
    # footholds, more than a foot's own radius.
    assert metrics["touchdown_error_max_m"] < FOOT_RADIUS
