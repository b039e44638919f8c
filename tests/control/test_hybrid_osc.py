"""The hybrid operational space controller in closed loop: Balance, support changes (Eq. 33), the stem."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hosc.control.hybrid_osc import STATUS_NO_SUPPORT, STATUS_NOT_FINITE, STATUS_OK
from hosc.diagrams.simulation import MakeSimulation
from hosc.forces.contact_forces import TORQUE_EXCESS_TOLERANCE
from hosc.model.naming import JOINTS, LEGS
from hosc.model.robot_model import RobotModel
from hosc.scenario import load_scenario

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow

MG = 22.8 * 9.81


def _simulate(name: str, text: str = "{}"):
    scenario = load_scenario(scenario_name=name, scenario_text=text)
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(scenario.simulation_duration)
    return scenario, simulation, simulator.get_context()


@pytest.fixture(scope="module")
def balance():
    # The Balance sequence with a shorter circle and lifts (the 1 s shifts and 2 s holds as shipped; shifts much
    # faster than that move the zero-moment point out of the support triangle).
    return _simulate("Balance", "{simulation_duration: 12.8, plan: {circle_duration: 2.5, lift_duration: 0.4}}")


def test_balance_tracks_the_base_circle_within_5_mm(balance):
    _, simulation, context = balance
    log = simulation.state_log.FindLog(context)
    circle = next(segment for segment in simulation.plan.segments if segment.kind == "circle")
    times = log.sample_times()
    inside = (times >= circle.t0) & (times <= circle.t1)
    desired = np.array([simulation.plan.base_reference_at(t)[:3] for t in times[inside]])
    error = desired - log.data()[4:7, inside].T
    assert np.sqrt(np.mean(np.sum(error**2, axis=1))) < 0.005
    # The circle really was travelled (3 cm radius).
    assert np.ptp(log.data()[5, inside]) > 0.055


def test_balance_holds_each_three_leg_stance_for_two_seconds_without_slipping_or_falling(balance):
    scenario, simulation, context = balance
    metrics = simulation.Metrics(context)
    assert metrics["fell"] is False
    assert context.get_time() == pytest.approx(scenario.simulation_duration)
    assert metrics["foot_slip_max_m"] < 0.002
    intervals = simulation.plan.three_leg_intervals()
    assert [leg for _, _, leg in intervals] == ["LF", "RH"]
    log = simulation.state_log.FindLog(context)
    model = RobotModel()
    for _, _, leg in intervals:
        hold = next(s for s in simulation.plan.segments if s.kind == "hold_lifted" and LEGS[s.leg] == leg)
        assert hold.t1 - hold.t0 >= 2.0
        for k in np.flatnonzero((log.sample_times() > hold.t0) & (log.sample_times() < hold.t1)):
            model.SetState(log.data()[:19, k], np.zeros(18))
            # The lifted foot stays up (the ground is at z = 0, the foot centre 15 mm above it when down).
            assert model.CalcFootPosition(f"{leg}_FOOT")[2] > 0.05


def test_the_controller_never_falls_back_during_balance(balance):
    _, simulation, context = balance
    log = simulation.diagnostics_log.FindLog(context)
    status = log.data()[simulation.controller.Diagnostics._fields.index("status")]
    assert np.all(status[log.sample_times() > 0.0] == STATUS_OK)


def _support_change(support_change: str):
    text = (
        f"{{simulation_duration: 4.6, controller: {{support_change: {support_change}}}, "
        "plan: {circle_radius: 0.0, lift_legs: [LF], hold_duration: 0.5, shift_duration: 1.0}}"
    )
    _, simulation, context = _simulate("Balance", text)
    diagnostics = simulation.diagnostics_log.FindLog(context)
    names = simulation.controller.Diagnostics._fields
    rows = [names.index(f"F_{leg}_{axis}") for leg in LEGS for axis in "xyz"]
    keep = diagnostics.sample_times() > 0.2  # after the first ticks have filled the held outputs
    force_jump = np.abs(np.diff(diagnostics.data()[rows][:, keep], axis=1)).max()
    tau = simulation.tau_log.FindLog(context)
    keep = tau.sample_times() > 0.2
    torque_jump = np.abs(np.diff(tau.data()[:, keep], axis=1)).max()
    return force_jump, torque_jump, simulation.Metrics(context)


def test_support_changes_are_smooth_with_equation_33_and_jump_without_it():
    force_jump, torque_jump, metrics = _support_change("eq33")
    abrupt_force_jump, abrupt_torque_jump, _ = _support_change("abrupt")
    assert metrics["fell"] is False
    # Smooth: with Eq. (33) no commanded contact force changes by more than 2 % of m g from one tick to the
    # next, and so no joint torque by more than what such a change makes through a whole leg (two 0.2 m
    # segments); switching the support at once makes a jump one sees (5 % of m g) and at least twice the torque
    # jump.
    assert force_jump < 0.02 * MG
    assert torque_jump < 0.02 * MG * 0.4
    assert abrupt_force_jump > 0.05 * MG
    assert abrupt_torque_jump > 2 * torque_jump


def test_diagonal_pairs_lift_together_with_equation_33_on_both_legs():
    # A schedule with two legs changing at once: the diagonal pairs LF+RH and RF+LH are lifted 1 cm in turn (0.25 s
    # up, 0.05 s held, 0.25 s down) while the robot stands on the other diagonal. Eq. (33) unloads both legs of a
    # pair together in the shift before the lift and loads them together after it.
    text = (
        "{simulation_duration: 3.9, plan: {circle_radius: 0.0, lift_legs: [LF+RH, RF+LH], lift_height: 0.01, "
        "lift_duration: 0.25, hold_duration: 0.05, shift_duration: 0.5}}"
    )
    _, simulation, context = _simulate("Balance", text)
    plan = simulation.plan
    assert [legs for _, _, legs in plan.three_leg_intervals()] == ["LF+RH", "RF+LH"]
    assert simulation.Metrics(context)["fell"] is False
    diagnostics = simulation.diagnostics_log.FindLog(context)
    names = simulation.controller.Diagnostics._fields
    times, data = diagnostics.sample_times(), diagnostics.data()
    forces = data[[names.index(f"F_{leg}_{axis}") for leg in LEGS for axis in "xyz"]]
    keep = times > 0.2  # after the first ticks have filled the held outputs
    # Continuous support forces: no commanded contact force changes by more than 2 % of m g from one tick to the
    # next, through both pairs' lift-offs and touchdowns.
    assert np.abs(np.diff(forces[:, keep], axis=1)).max() < 0.02 * MG
    progress = data[names.index("load_progress")]
    for segment in plan.segments:
        if segment.kind != "shift":
            continue
        legs = segment.next_legs or segment.landed_legs
        assert len(legs) == 2
        inside = (times > segment.t0) & (times < segment.t1)
        # Eq. (33) was blended over the shift (its progress runs from 0 to 1) ...
        assert progress[inside].min() < 0.1 and progress[inside].max() > 0.9
        # ... and both legs of the pair are unloaded at its end before they lift (at its start after they land).
        edge = np.flatnonzero(inside)[-1 if segment.next_legs else 0]
        for leg in legs:
            assert np.linalg.norm(forces[3 * leg : 3 * leg + 3, edge]) < 0.02 * MG, (segment.t0, LEGS[leg])
    # The base stays within 1 cm and 2 degrees of its reference throughout.
    log = simulation.state_log.FindLog(context)
    position_error, attitude_error = [], []
    for t, x in zip(log.sample_times(), log.data().T, strict=True):
        reference = plan.base_reference_at(t)
        position_error.append(np.linalg.norm(x[4:7] - reference[0:3]))
        attitude_error.append(2 * np.arccos(min(1.0, abs(float(np.dot(x[0:4], reference[9:13]))))))
    assert max(position_error) < 0.01
    assert np.degrees(max(attitude_error)) < 2.0


def test_support_changes_with_the_friction_program_are_smooth_too():
    # Eq. (33) with (30): the three-leg distributions come from (30) with the foot unloaded, so the blend ends
    # where (30) on three feet starts (blending towards (29)'s made a jump at the lift-off). StemShift at
    # friction 1.5, so that nothing slides: smooth by the 2 % of m g criterion, and the friction (30) asked
    # for is below the 0.7 of the stem the scenarios walk on.
    text = "{terrain: {friction: 1.5}, controller: {force_method: min_friction}}"
    _, simulation, context = _simulate("StemShift", text)
    diagnostics = simulation.diagnostics_log.FindLog(context)
    names = simulation.controller.Diagnostics._fields
    rows = [names.index(f"F_{leg}_{axis}") for leg in LEGS for axis in "xyz"]
    keep = diagnostics.sample_times() > 0.2
    assert np.abs(np.diff(diagnostics.data()[rows][:, keep], axis=1)).max() < 0.02 * MG
    metrics = simulation.Metrics(context)
    assert metrics["required_mu_max"] < 0.7
    assert metrics["fell"] is False


@pytest.fixture(scope="module")
def stem_shift():
    return _simulate("StemShift")


def test_on_the_stem_true_normals_keep_the_feet_in_place_through_a_leg_lift(stem_shift):
    scenario, simulation, context = stem_shift
    assert scenario.terrain.friction == 0.7
    metrics = simulation.Metrics(context)
    assert metrics["fell"] is False
    assert context.get_time() == pytest.approx(5.0)
    assert metrics["foot_slip_max_m"] < 0.002
    # The commanded friction stays below the coefficient, and the simulator agrees with the command.
    assert metrics["required_mu_max"] < 0.7
    assert metrics["friction_ratio_max"] < 0.7


def test_the_torque_limit_is_a_reported_stage_that_limit_torques_keeps_at_zero():
    # StemShift with the base shifted 3 cm further right: (29)'s distribution asks more of LH's HAA than its 19 N m.
    text = "{plan: {shift_targets: [[-0.075, -0.03]]}, controller: {limit_torques: %s}}"
    _, simulation, context = _simulate("StemShift", text % "false")
    metrics = simulation.Metrics(context)
    assert metrics["fell"] is False
    assert metrics["torque_saturated_ticks"] > 0
    assert metrics["torque_saturation_max_nm"] > 0.1
    # Per tick and joint, the diagnostics carry what the limit removed; the torque sent is at the limit there.
    fields = simulation.controller.Diagnostics._fields
    rows = [fields.index(f"saturation_{joint}") for joint in JOINTS]
    clipped = simulation.diagnostics_log.FindLog(context).data()[rows]
    tau = simulation.tau_log.FindLog(context).data()
    limit = RobotModel().effort_limit[:, None]
    saturated = np.abs(clipped) > TORQUE_EXCESS_TOLERANCE
    assert np.count_nonzero(saturated.any(axis=0)) == metrics["torque_saturated_ticks"]
    assert np.max(np.abs(clipped)) == pytest.approx(metrics["torque_saturation_max_nm"])
    np.testing.assert_allclose(np.abs(tau[saturated]), np.broadcast_to(limit, tau.shape)[saturated])
    np.testing.assert_array_equal(np.sign(clipped[saturated]), np.sign(tau[saturated]))
    assert np.all(np.abs(tau) <= limit)
    assert JOINTS.index("LH_HAA") in set(np.flatnonzero(saturated.any(axis=1)))
    # A distribution within the limits exists on this stance: the torque-limited (29) finds it.
    _, simulation, context = _simulate("StemShift", text % "true")
    metrics = simulation.Metrics(context)
    assert metrics["fell"] is False
    assert metrics["allocator_torque_limited"] > 0
    assert metrics["allocator_torque_infeasible"] == 0
    assert metrics["torque_saturated_ticks"] == 0
    assert metrics["torque_saturation_max_nm"] <= TORQUE_EXCESS_TOLERANCE


def test_without_support_or_with_nan_state_the_controller_outputs_damping_not_nan(balance):
    _, simulation, _ = balance
    controller = simulation.controller.tick
    plan = simulation.plan
    q, v = simulation.q0, np.full(18, 0.1)
    args = (plan.base_reference_at(0.0), plan.foot_references_at(0.0), plan.load_transition_at(0.0))
    status = controller.Diagnostics._fields.index("status")
    tau, diagnostics = controller.CalcTorques(q, v, np.zeros(4), *args)
    assert diagnostics[status] == STATUS_NO_SUPPORT
    np.testing.assert_allclose(tau, -1.0 * v[6:])  # fallback_joint_damping = 1 N m s/rad
    bad = q.copy()
    bad[8] = np.nan
    tau, diagnostics = controller.CalcTorques(bad, v, np.ones(4), *args)
    assert diagnostics[status] == STATUS_NOT_FINITE
    assert np.all(np.isfinite(tau))
    tau, diagnostics = controller.CalcTorques(q, v, np.ones(4), *args)
    assert diagnostics[status] == STATUS_OK


def test_controller_ports_have_the_documented_names_and_sizes(balance):
    _, simulation, _ = balance
    controller = simulation.controller
    sizes = {
        "state": 37,
        "support_state": 4,
        "base_references": 19,
        "swing_foot_references": 36,
        "load_transition": 9,
        "tau_measured": 12,
    }
    for name, size in sizes.items():
        assert controller.GetInputPort(name).size() == size
    assert controller.GetOutputPort("tau_desired").size() == 12
    assert controller.GetOutputPort("diagnostics").size() == len(controller.Diagnostics._fields)
    assert not controller.HasAnyDirectFeedthrough()
