"""Series elastic actuators on the single-joint bench, and StarlETH balancing on them."""

import math

import numpy as np
import pytest

from hosc.actuators.response_analysis import Bandwidth, StepFigures
from hosc.actuators.sea import DesignLqg, DesignModel, SeaActuatorBank, SeaParameters
from hosc.diagrams.sea_bench import RunSeaBench, SineGainOnBench
from hosc.scenario import SeaConfig, load_scenario

BENCH_INERTIA = 0.05  # kg m^2, a leg about the hip on the ScarlETH bench
FREQUENCIES = np.array([2.0, 4.0, 6.0, 8.0, 9.0, 10.0, 11.0, 12.0, 14.0, 17.0, 20.0])


def _torque_gain(frequency, amplitude=2.0):
    return SineGainOnBench(
        mode="torque", parameters=SeaParameters(), link_inertia=BENCH_INERTIA, frequency=frequency, amplitude=amplitude
    )


def _position_gain(frequency, amplitude):
    return SineGainOnBench(
        mode="position",
        parameters=SeaParameters(),
        link_inertia=BENCH_INERTIA,
        frequency=frequency,
        amplitude=amplitude,
    )


def test_torque_loop_with_the_output_locked_has_about_11_hz_bandwidth():
    gains = np.array([_torque_gain(f) for f in FREQUENCIES])
    assert 9.0 <= Bandwidth(FREQUENCIES, gains) <= 13.0


@pytest.mark.parametrize("amplitude, low, high", [(0.05, 8.0, 12.0), (0.6, 3.0, 6.0)])
def test_lqg_position_bandwidth_drops_with_amplitude_as_in_fig_6b(amplitude, low, high):
    # Small signals: about 9 Hz; at 0.6 rad the drive's torque and speed limits cut it to a few Hz.
    gains = np.array([_position_gain(f, amplitude) for f in FREQUENCIES])
    assert low <= Bandwidth(FREQUENCIES, gains) <= high


@pytest.fixture(scope="module")
def steps():
    out = {}
    for mode in ("position", "cascaded"):
        run = RunSeaBench(
            mode=mode,
            parameters=SeaParameters(),
            link_inertia=BENCH_INERTIA,
            duration=1.5,
            q_des=lambda t: 0.1 if t >= 0.1 else 0.0,
        )
        out[mode] = (run, StepFigures(run.t, run.q, 0.1, 0.1))
    return out


def test_lqg_step_is_damped_and_settles_faster_than_the_cascade_as_in_fig_6a(steps):
    lqg, cascade = steps["position"][1], steps["cascaded"][1]
    assert lqg["overshoot"] < 0.10
    assert lqg["settling_time_s"] <= 0.5 * cascade["settling_time_s"]
    assert abs(lqg["rise_time_s"] - cascade["rise_time_s"]) <= 0.3 * cascade["rise_time_s"]
    # At the same rise time the cascade leaves the spring-link mode lightly damped (measured: 14 %).
    assert cascade["overshoot"] > 0.1


def test_saturations_hold_at_every_step(steps):
    parameters = SeaParameters()
    run = RunSeaBench(
        mode="position",
        parameters=parameters,
        link_inertia=BENCH_INERTIA,
        duration=1.0,
        q_des=lambda t: 0.6 if t >= 0.1 else 0.0,
    )
    for candidate in (run, steps["position"][0], steps["cascaded"][0]):
        assert np.all(np.abs(candidate.gear_command) <= parameters.max_gear_speed + 1e-12)
        assert np.all(np.abs(candidate.gear_speed) <= parameters.max_gear_speed + 1e-9)
        assert np.all(np.abs(candidate.motor_torque) <= parameters.max_gear_torque + 1e-9)
    # The large step really runs into the limits.
    assert np.abs(run.gear_command).max() == pytest.approx(parameters.max_gear_speed)


@pytest.mark.parametrize("joint_type", ["HAA", "HFE", "KFE"])
def test_lqr_loop_is_stable_and_kalman_filter_converges_for_each_joint_type(joint_type):
    parameters = getattr(SeaConfig(), joint_type)
    A, B, C = DesignModel(parameters, 0.001)
    K, L = DesignLqg(parameters, 0.001)
    assert np.abs(np.linalg.eigvals(A - B @ K)).max() < 1.0
    # Predict-correct estimator error dynamics e+ = (I - L C) A e: stable, so an initial error decays.
    error_map = (np.eye(4) - L @ C) @ A
    assert np.abs(np.linalg.eigvals(error_map)).max() < 1.0
    error = np.array([0.05, 0.5, -0.05, 1.0])
    for _ in range(2000):
        error = error_map @ error
    assert np.linalg.norm(error) < 1e-6
    assert np.all(np.isfinite(L))


def test_the_bank_estimator_converges_from_a_wrong_initial_estimate():
    from pydrake.systems.analysis import Simulator

    bank = SeaActuatorBank([SeaParameters()], period=0.001)
    simulator = Simulator(bank)
    context = simulator.get_mutable_context()
    bank.SetGearState(context, np.array([0.0]))
    bank.SetEstimate(context, [0.2, 1.0, -0.1, 0.0])
    for name, value in (
        ("joint_state", [0.0, 0.0]),
        ("tau_desired", [0.0]),
        ("q_desired", [0.0]),
        ("v_desired", [0.0]),
        ("joint_mode", [1.0]),
    ):
        bank.GetInputPort(name).FixValue(context, value)
    simulator.AdvanceTo(1.0)
    assert np.abs(bank.GearAndEstimate(context)[1][[0, 2]]).max() < 2e-3


@pytest.mark.slow
def test_balance_on_series_elastic_actuators():
    from pydrake.systems.analysis import Simulator

    from hosc.diagrams.simulation import MakeSimulation

    scenario = load_scenario(
        scenario_name="Balance",
        scenario_text="{actuators: sea, simulation_duration: 12.8, plan: {circle_duration: 2.5, lift_duration: 0.4}}",
    )
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(scenario.simulation_duration)
    metrics = simulation.Metrics(simulator.get_context())
    assert metrics["fell"] is False
    assert metrics["base_pos_rms_error_m"] < 0.01


@pytest.mark.parametrize(
    "field, value, message",
    [
        (
            "spring_stiffness",
            0.0,
            r"parameters\[0\]\.spring_stiffness=0\.0 is out of range; "
            r"allowed: 0\.0 < parameters\[0\]\.spring_stiffness < inf",
        ),
        # The range the message states excludes the value (it used to say `spring_stiffness > 0` of inf).
        (
            "spring_stiffness",
            math.inf,
            r"parameters\[0\]\.spring_stiffness=inf is out of range; "
            r"allowed: 0\.0 < parameters\[0\]\.spring_stiffness < inf",
        ),
        (
            "gear_inertia",
            -1.0,
            r"parameters\[0\]\.gear_inertia=-1\.0 is out of range; allowed: 0\.0 < parameters\[0\]\.gear_inertia < inf",
        ),
        (
            "gear_damping",
            math.inf,
            r"parameters\[0\]\.gear_damping=inf is out of range; "
            r"allowed: 0\.0 <= parameters\[0\]\.gear_damping < inf",
        ),
        ("max_gear_speed", 0.0, r"parameters\[0\]\.max_gear_speed=0\.0 is out of range"),
    ],
)
def test_bad_actuator_parameters_are_rejected_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        SeaActuatorBank([SeaParameters(**{field: value})])


def test_a_drive_period_that_is_not_a_multiple_of_the_plant_step_is_rejected():
    with pytest.raises(ValueError, match=r"sea\.period=0\.0015 must be a multiple of plant_config\.time_step=0\.001"):
        load_scenario(scenario_name="Balance", scenario_text="{actuators: sea, sea: {period: 0.0015}}")
    with pytest.raises(ValueError, match=r"sea\.KFE\.spring_stiffness=-5\.0 is out of range"):
        load_scenario(scenario_name="Balance", scenario_text="{actuators: sea, sea: {KFE: {spring_stiffness: -5}}}")


def test_bank_ports_have_the_documented_names_and_sizes():
    bank = SeaActuatorBank([SeaParameters()] * 12)
    assert bank.GetInputPort("joint_state").size() == 24
    for name in ("tau_desired", "q_desired", "v_desired", "joint_mode"):
        assert bank.GetInputPort(name).size() == 12
    assert bank.GetOutputPort("tau_spring").size() == 12
    assert bank.GetOutputPort("tau_measured").size() == 12
    assert bank.GetOutputPort("gear_state").size() == 48
    assert not bank.HasAnyDirectFeedthrough()


@pytest.mark.parametrize("torque_sensor", ["deflection", "spring_and_damper", "applied"])
def test_the_compiled_drive_step_is_the_reference_step(torque_sensor):
    from hosc.actuators.sea import JOINT_MODES, SeaDriveLoops

    scenario = load_scenario(scenario_name="FlatWalk")
    parameters = [getattr(scenario.sea, joint_type) for joint_type in ("HAA", "HFE", "KFE")] * 4
    loops = SeaDriveLoops(parameters, period=scenario.sea.period, torque_sensor=torque_sensor)
    rng = np.random.default_rng(7)
    n = loops.n
    for _ in range(300):
        q, qd = rng.normal(scale=0.5, size=n), rng.normal(scale=2.0, size=n)
        tau_des, q_des, v_des = rng.normal(scale=20.0, size=n), rng.normal(scale=0.5, size=n), rng.normal(size=n)
        mode = rng.integers(0, len(JOINT_MODES), size=n)
        gear = np.concatenate([q + rng.normal(scale=0.1, size=n), rng.normal(scale=3.0, size=3 * n)])
        x_hat = rng.normal(scale=0.5, size=4 * n)
        expected = loops.StepReference(q, qd, tau_des, q_des, v_des, mode, gear, x_hat)
        for value, reference in zip(loops.Step(q, qd, tau_des, q_des, v_des, mode, gear, x_hat), expected, strict=True):
            # Per joint the same arithmetic; only the order of a few sums differs (1e-12 of values up to ~1e3).
            np.testing.assert_allclose(value, reference, rtol=0, atol=1e-12)
        # What the sensor reports, from the step's inputs and outputs.
        _, _, tau_spring, tau_measured = expected
        k, d, n = loops._k, loops._d, loops.n
        if torque_sensor == "applied":
            np.testing.assert_array_equal(tau_measured, tau_spring)
        elif torque_sensor == "spring_and_damper":
            np.testing.assert_allclose(tau_measured, k * (gear[:n] - q) + d * (gear[n : 2 * n] - qd), atol=1e-12)
        else:
            np.testing.assert_array_equal(
                tau_measured, k * (np.round(gear[:n] / loops._res_g) * loops._res_g - loops.MeasureJoints(q))
            )


def test_the_bank_reads_the_joints_where_the_state_layout_puts_them():
    # Reading the joints out of a longer state (the plant's, as the station wires it) is the same step, to the
    # bit, as reading [q; q_dot] selected from it.
    from pydrake.systems.analysis import Simulator

    parameters = [SeaParameters()] * 3
    rng = np.random.default_rng(11)
    size, q_start, v_start = 13, 4, 9
    whole = SeaActuatorBank(parameters, state_layout=(size, q_start, v_start))
    selected = SeaActuatorBank(parameters)
    state = rng.normal(size=size)
    runs = []
    for bank, joint_state in (
        (whole, state),
        (selected, np.r_[state[q_start : q_start + 3], state[v_start : v_start + 3]]),
    ):
        simulator = Simulator(bank)
        context = simulator.get_mutable_context()
        bank.SetGearState(context, np.array([0.1, -0.2, 0.3]), np.zeros(3), np.array([1.0, -2.0, 0.5]))
        bank.GetInputPort("joint_state").FixValue(context, joint_state)
        for name, value in (
            ("tau_desired", [2.0, -1.0, 0.5]),
            ("q_desired", [0.1, 0.0, -0.1]),
            ("v_desired", [0.0] * 3),
        ):
            bank.GetInputPort(name).FixValue(context, value)
        bank.GetInputPort("joint_mode").FixValue(context, [0.0, 1.0, 2.0])
        simulator.AdvanceTo(0.05)
        runs.append(
            [bank.GetOutputPort(port).Eval(context).copy() for port in ("tau_spring", "tau_measured", "gear_state")]
            + list(bank.GearAndEstimate(context))
        )
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.abs(runs[0][0]).max() > 0.1  # the springs carry load


@pytest.mark.parametrize("layout", [(13, 4, 11), (13, 4, 5), (5, 0, 3), (13, -1, 9)])
def test_a_bad_state_layout_is_rejected_naming_it(layout):
    with pytest.raises(ValueError, match=rf"state_layout=\({layout[0]}, {layout[1]}, {layout[2]}\) is out of range"):
        SeaActuatorBank([SeaParameters()] * 3, state_layout=layout)
