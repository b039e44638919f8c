"""The trot: Trot on the SEAs and the OC-EKF walks its 10 m at the commanded speed, level, its feet holding."""

import pytest
from conftest import walk as _walk

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow


def test_trot_walks_its_ten_metres_at_half_a_metre_per_second_on_the_estimate():
    scenario, simulation, metrics = _walk("Trot", "{}")
    assert scenario.estimator == "ekf" and scenario.actuators == "sea" and scenario.controller.mode == "hybrid"
    assert metrics["fell"] is False
    # It covers the commanded distance: its reference travels it, leading or lagging the base by at most
    # gait.trot.max_position_error ...
    assert metrics["trot_distance_m"] == pytest.approx(
        scenario.gait.distance, abs=scenario.gait.trot.max_position_error
    )
    # ... trotting steadily for most of it, at the commanded speed: over whole gait cycles within 0.05 m/s RMS and
    # its heading within 0.05 rad per 10 m of the commanded one (StarlETH's trot, a dynamic gait's usual bounds).
    assert metrics["trot_steady_s"] > 0.8 * scenario.gait.distance / scenario.gait.speed
    assert metrics["trot_velocity_rms_error_mps"] <= 0.05
    assert metrics["trot_yaw_drift_rad_per_10m"] <= 0.05
    # The stance feet hold: under 1 cm of slip in any stance, the body within a few degrees of level.
    assert metrics["foot_slip_max_m"] < 0.01
    assert metrics["roll_max_deg"] < 5.0 and metrics["pitch_max_deg"] < 5.0
    assert metrics["torque_saturated_ticks"] == 0
    assert metrics["hqp_relaxed_ticks"] == 0
    # Its feet keep the schedule: every planned swing ends in a timed touchdown, and a foot's realized cycle lies
    # between the plan's at the commanded speed and standing (its touchdowns follow the plan's, early or late by
    # about the same each cycle).
    trot = scenario.gait.trot
    assert metrics["touchdowns_timed"] >= metrics["stances_completed"] > 0
    assert trot.cycle_at(scenario.gait.speed) <= metrics["gait_cycle_mean_s"] <= trot.cycle_time


def test_trot_fast_walks_its_ten_metres_at_seven_tenths_of_a_metre_per_second():
    scenario, _, metrics = _walk("TrotFast", "{}")
    assert scenario.gait.speed == 0.7
    assert metrics["fell"] is False
    assert metrics["trot_distance_m"] == pytest.approx(
        scenario.gait.distance, abs=scenario.gait.trot.max_position_error
    )
    assert metrics["trot_velocity_rms_error_mps"] <= 0.05
    assert metrics["trot_yaw_drift_rad_per_10m"] <= 0.05
    assert metrics["torque_saturated_ticks"] == 0


def test_trot_turn_goes_once_round_its_circle():
    scenario, _, metrics = _walk("TrotTurn", "{}")
    assert metrics["fell"] is False
    # Once round: the base turned through the commanded distance over the commanded radius (2 pi), within 5 %
    # (the ramps up and down turn less than the speed's share of them would).
    radius = scenario.gait.speed / scenario.gait.yaw_rate
    assert metrics["trot_turned_rad"] == pytest.approx(scenario.gait.distance / radius, rel=0.05)
    assert metrics["trot_velocity_rms_error_mps"] <= 0.05
    assert metrics["foot_slip_max_m"] < 0.01


def test_trot_rough_crosses_its_field_of_boxes():
    # Box tops within +-2 cm of the ground, 4 cm at most between neighbours: the trot crosses the 2.5 m field on
    # the estimate and walks on to its 5 m at the commanded speed (the bound of the flat trot's tracking).
    scenario, _, metrics = _walk("TrotRough", "{}")
    assert scenario.terrain.kind == "rough" and scenario.terrain.rough_height == 0.02
    assert metrics["fell"] is False
    assert metrics["trot_distance_m"] == pytest.approx(
        scenario.gait.distance, abs=scenario.gait.trot.max_position_error
    )
    assert metrics["trot_velocity_rms_error_mps"] <= 0.05


def test_trot_recovers_from_a_lateral_push_of_40_n_for_a_fifth_of_a_second():
    # The push (8 N s, 0.35 m/s sideways for the robot's 22.8 kg) comes during steady
    # trotting at 0.5 m/s; the capture-point footholds catch it and the trot goes on at the commanded speed.
    text = "{simulation_duration: 14.0, push: {force: [0.0, 40.0, 0.0], start: 8.0, duration: 0.2}}"
    scenario, _, metrics = _walk("Trot", text)
    assert metrics["fell"] is False
    assert metrics["trot_velocity_rms_error_mps"] <= 0.05
    assert metrics["foot_slip_max_m"] < 0.01
