"""Walking: the static walk on flat ground with hybrid control, and along the tree stem; turning and walking
sideways."""

import math

import pytest
from conftest import walk as _walk
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def flat_walk():
    # FlatWalk as shipped (SEAs, hybrid mode, predicted compensation), over 1 m instead of 2 m.
    return _walk("FlatWalk", "{gait: {distance: 1.0}}")


def test_flat_walk_reaches_its_goal_at_the_commanded_speed(flat_walk):
    scenario, simulation, metrics = flat_walk
    assert metrics["fell"] is False
    assert metrics["distance_m"] > 0.9
    assert metrics["mean_speed_mps"] == pytest.approx(scenario.gait.speed, rel=0.15)


def test_flat_walk_keeps_the_body_level_and_the_cog_inside_the_support_triangles(flat_walk):
    _, _, metrics = flat_walk
    assert metrics["roll_max_deg"] < 3.0 and metrics["pitch_max_deg"] < 3.0
    assert metrics["support_margin_min_m"] > 0.0
    assert metrics["touchdown_error_max_m"] < 0.01


def test_flat_walk_at_a_tenth_of_a_metre_per_second_walks_its_two_metres():
    # The README's fast walk: 0.3 s swings and shifts, 0.15 m steps, the continuous base.
    text = "{gait: {speed: 0.1, swing_duration: 0.3, shift_duration: 0.3, base_motion: continuous}}"
    scenario, _, metrics = _walk("FlatWalk", text)
    assert metrics["fell"] is False
    assert metrics["distance_m"] >= scenario.gait.distance
    # Within 15 % of the commanded speed (what the planner promises), and the feet hold: under 1 cm of slip in any
    # stance, a quarter of the support margin the base way-points keep from the triangles' edges.
    assert metrics["mean_speed_mps"] == pytest.approx(0.1, rel=0.15)
    assert metrics["foot_slip_max_m"] < 0.25 * scenario.gait.support_margin
    assert metrics["torque_saturated_ticks"] == 0


def test_fig4_shape_fast_swings_need_compensation(tmp_path):
    # A subset of the Fig. 4 sweep (the full one is `hosc-experiment fig4`): 0.4 m walks, the fastest and the
    # slowest swing, without compensation and with the prediction of Eq. (19).
    from hosc.experiments.common import Sweep
    from hosc.experiments.fig4 import RunFig4

    results = RunFig4(
        str(tmp_path),
        Sweep(workers=2),
        durations=(0.2, 1.0),
        methods=("none", "predicted"),
        distance=0.4,
        diagnosis=(),
    )
    claims = {claim["id"]: claim for claim in results["claims"]}
    # Without compensation the base error during swing grows at least twofold from 1.0 s to 0.2 s swings ...
    assert claims["fig4_none_grows"]["holds"], claims["fig4_none_grows"]
    # ... and the prediction of the swing legs' accelerations cuts it by at least a third at 0.2 s.
    assert claims["fig4_predicted_beats_none"]["holds"], claims["fig4_predicted_beats_none"]
    assert (tmp_path / "fig4_compensation.png").stat().st_size > 1000
    assert len(list((tmp_path / "trials").glob("*.json"))) == 4


def test_fig4_slow_swing_floor_is_the_compensations_torque_reading(tmp_path):
    # The diagnosis of `hosc-experiment fig4` at the slowest swing (1.0 s), on its 0.5 m walks.
    from hosc.experiments.common import Sweep
    from hosc.experiments.fig4 import RunFig4

    variants = (
        "none",
        "predicted",
        "predicted_exact_encoders",
        "predicted_sensor_applied",
        "none_no_damper",
        "predicted_no_damper",
    )
    results = RunFig4(
        str(tmp_path), Sweep(workers=2), durations=(1.0,), methods=(), diagnosis=variants, diagnosis_durations=(1.0,)
    )
    table = {variant: entry["1.0"] for variant, entry in results["metrics"]["diagnosis"].items()}
    assert not any(table[v]["fell"] for v in variants if v != "predicted_no_damper")
    error = {variant: entry["base_error_m"] for variant, entry in table.items()}
    # The prediction's q_dd_k misses the swing joints' accelerations by more than they are (zero would miss by
    # less), and the compensation adds that to the base's error: the floor.
    predicted = table["predicted"]
    assert predicted["swing_qdd_error_rms_radps2"] > predicted["swing_qdd_rms_radps2"]
    assert error["predicted"] > 1.5 * error["none"]
    # Not the encoders' quantization ...
    assert error["predicted_exact_encoders"] > 0.8 * error["predicted"]
    # ... but the torque the prediction reads: the torque the legs feel until the next drive step removes it.
    assert error["predicted_sensor_applied"] <= error["none"]
    # The loop through the compensation needs the springs' damping; without compensation the walk needs none.
    assert table["predicted_no_damper"]["fell"] or error["predicted_no_damper"] > 10 * error["none_no_damper"]
    assert any(note.startswith("Set by the torque reading:") for note in results["notes"])
    assert any(note.startswith("Not set by the encoders' quantization (") for note in results["notes"])
    assert (tmp_path / "fig4_diagnosis.png").stat().st_size > 1000


def test_stem_walk_goes_a_metre_along_the_stem_without_slipping():
    scenario, _, metrics = _walk("StemWalk", "{gait: {distance: 1.0}}")
    assert scenario.terrain.friction == 0.7
    assert metrics["fell"] is False
    assert metrics["distance_m"] > 0.95
    assert metrics["foot_slip_max_m"] < 0.01


def test_stem_walk_with_min_friction_walks_a_metre_on_a_stem_of_friction_0_6():
    # Eq. (30) needs less friction than (29) on the stem (docs/results.md, Fig. 5a); at 0.6 the
    # shipped (29) slips off in the first step, (30) within the torque limits walks on.
    scenario, simulation, metrics = _walk(
        "StemWalk", "{terrain: {friction: 0.6}, controller: {force_method: min_friction}, gait: {distance: 1.0}}"
    )
    assert metrics["fell"] is False
    assert metrics["distance_m"] > 0.95
    assert metrics["foot_slip_max_m"] < 0.01
    # SNOPT converges on nearly every tick (about 13 000 solves with Eq. 33's); when it runs out of iterations
    # at an infeasible point the tick falls back to (29) within the torque limits, counted: 16 times here.
    ticks = simulation.plan.duration() / scenario.controller.period
    assert metrics["allocator_fallbacks"] < 5e-3 * ticks


def test_stem_walk_under_the_flat_ground_assumption_slips_off():
    # The paper's Fig. 9: without the true surface normals the robot does not get far along the stem.
    _, _, metrics = _walk("StemWalk", "{simulation_duration: 6.0, controller: {normals: flat}}")
    assert metrics["fell"] or metrics["foot_slip_max_m"] > 0.05


def test_turn_in_place_turns_ninety_degrees_without_a_fall():
    # 16 steps at 0.0982 rad/s: the commanded heading reaches pi / 2 at the last touchdown.
    scenario, _, metrics = _walk("TurnInPlace", "{}")
    assert metrics["fell"] is False
    assert metrics["heading_change_rad"] == pytest.approx(math.pi / 2, abs=math.radians(10))
    # In place: the base stays within the home stance's half-width (0.185 m) of where it started.
    assert math.hypot(metrics["distance_m"], metrics["lateral_distance_m"]) < 0.185


def test_side_step_walks_its_thirty_centimetres_sideways():
    scenario, _, metrics = _walk("SideStep", "{}")
    assert metrics["fell"] is False
    # The plan's distance (its centroid's travel, along y here) within 15 %, and no turn or drift forward beyond
    # a tenth of it.
    assert metrics["lateral_distance_m"] == pytest.approx(metrics["distance_planned_m"], rel=0.15)
    assert metrics["distance_planned_m"] >= scenario.gait.distance
    assert abs(metrics["distance_m"]) < 0.1 * scenario.gait.distance
    assert abs(metrics["heading_change_rad"]) < math.radians(2)
    assert metrics["foot_slip_max_m"] < 0.25 * scenario.gait.support_margin


def test_a_live_command_through_the_velocity_command_port_turns_the_walk():
    # Straight ahead for 6 steps, then the port commands a left turn: the heading changes only after.
    scenario = load_scenario(scenario_name="FlatWalk", scenario_text="{gait: {speed: 0.03, steps: 12}}")
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    context = simulator.get_mutable_context()
    simulation.SetInitialState(context)
    port = simulation.diagram.GetInputPort("velocity_command")
    port.FixValue(context, [0.03, 0.0, 0.0])
    simulator.AdvanceTo(scenario.gait.settle_duration + 6.0)
    straight = simulation.Metrics(context)
    port.FixValue(context, [0.03, 0.0, 0.08])
    simulator.AdvanceTo(simulation.plan.duration() + 0.5)
    turned = simulation.Metrics(context)
    assert turned["fell"] is False
    assert abs(straight["heading_change_rad"]) < math.radians(1)
    # Six steps of 1 s at 0.08 rad/s: 0.48 rad commanded; the base turns with the steps (within a third).
    assert turned["heading_change_rad"] == pytest.approx(0.48, rel=0.33)
