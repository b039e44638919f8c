"""The controller's tick on fixed inputs: a function of (inputs, memory), without the framework."""

import numpy as np
import pytest

from hosc.control.hybrid_osc import STATUS_OK, TickInputs, TickMemory
from hosc.diagrams.simulation import MakeSimulation
from hosc.model.robot_model import RobotModel
from hosc.scenario import load_scenario

GRAVITY = 9.81


@pytest.fixture(scope="module")
def walk():
    """FlatWalk's tick with controller.early_touchdown, in the hybrid mode of Sec. V, at its first (standing)
    references."""
    simulation = MakeSimulation(
        load_scenario(scenario_name="FlatWalk", scenario_text="{controller: {early_touchdown: true}}")
    )
    return simulation.controller.tick, simulation.plan, simulation.q0


@pytest.fixture(scope="module")
def balance():
    simulation = MakeSimulation(load_scenario(scenario_name="Balance"))
    return simulation.controller.tick, simulation.plan, simulation.q0


def _inputs(plan, q0, t=0.0, **overrides) -> TickInputs:
    values = dict(
        q=q0,
        v=np.zeros(18),
        planned_support=np.ones(4),
        base_references=plan.base_reference_at(t),
        swing_foot_references=plan.foot_references_at(t),
        load_transition=plan.load_transition_at(t),
        tau_measured=np.zeros(12),
        foot_contact=np.ones(4),
    )
    values.update(overrides)
    return TickInputs(**values)


def test_standing_at_its_references_the_tick_carries_the_weight_with_vertical_forces(balance):
    tick, plan, q0 = balance
    outputs, _ = tick.Step(_inputs(plan, q0), TickMemory())
    d = dict(zip(tick.Diagnostics._fields, outputs.diagnostics, strict=True))
    assert d["status"] == STATUS_OK and d["num_support"] == 4
    forces = np.array([[d[f"F_{leg}_{axis}"] for axis in "xyz"] for leg in ("LF", "RF", "LH", "RH")])
    weight = RobotModel().total_mass() * GRAVITY
    # F_s is what the feet exert on the ground: together the weight, downwards (Eq. 1 at rest).
    np.testing.assert_allclose(forces.sum(axis=0), [0.0, 0.0, -weight], atol=1e-6 * weight)
    # On flat ground (29) leaves no tangential force (the robot stands at its base reference, so the motion
    # asks for none).
    np.testing.assert_allclose(forces[:, :2], 0.0, atol=1e-6 * weight)
    # Eq. (1) holds for the commanded torques: M q_dd + h = S^T tau - J_s^T F_s with q_dd = 0 at rest.
    model = RobotModel()
    model.SetState(q0, np.zeros(18))
    J_s = model.CalcSupportJacobian(("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"))
    generalized = model.S.T @ outputs.tau - J_s.T @ forces.ravel() - model.CalcGravityTerm()
    np.testing.assert_allclose(generalized, 0.0, atol=1e-6 * weight)


def test_the_tick_is_a_function_of_inputs_and_memory(balance):
    tick, plan, q0 = balance
    inputs = _inputs(plan, q0, v=np.full(18, 0.05))
    memory = TickMemory(required_mu_max=0.3, allocator_fallbacks=2)
    first, first_memory = tick.Step(inputs, memory)
    tick.Step(_inputs(plan, q0, planned_support=np.array([1.0, 0.0, 1.0, 1.0])), TickMemory())  # something else
    again, again_memory = tick.Step(inputs, memory)
    np.testing.assert_array_equal(first.tau, again.tau)
    np.testing.assert_array_equal(first_memory.to_vector(), again_memory.to_vector())
    # The counters carry over and the memory round-trips through the Context's vector.
    assert first_memory.allocator_fallbacks == 2 and first_memory.required_mu_max >= 0.3
    np.testing.assert_array_equal(
        TickMemory.from_vector(first_memory.to_vector()).to_vector(), first_memory.to_vector()
    )
    assert len(first_memory.to_vector()) == TickMemory.SIZE


def test_a_planned_support_foot_still_in_the_air_stays_a_swing_foot_until_it_touches_down(balance):
    tick, plan, q0 = balance
    lifted = np.array([0.0, 1.0, 1.0, 1.0])
    _, memory = tick.Step(_inputs(plan, q0, planned_support=lifted), TickMemory())
    # The plan puts LF back in support, but its foot switch does not see the ground yet.
    outputs, memory = tick.Step(_inputs(plan, q0, foot_contact=lifted), memory)
    num_support = tick.Diagnostics._fields.index("num_support")
    assert outputs.diagnostics[num_support] == 3 and memory.awaiting_contact[0]
    assert memory.late_time[0] == pytest.approx(tick._config.period)
    # Once it touches down it is a support foot again.
    outputs, memory = tick.Step(_inputs(plan, q0), memory)
    assert outputs.diagnostics[num_support] == 4 and not memory.awaiting_contact.any()
    assert memory.late_time[0] == 0.0


def _swinging_lf(plan, q0, lf_velocity_z: float, lf_height: float = 0.0, **overrides) -> TickInputs:
    """A tick with LF in its planned swing, its reference lf_height [m] above its stance position and moving along
    z at lf_velocity_z [m/s]."""
    references = np.array(plan.foot_references_at(0.0), dtype=float)
    references[2] += lf_height  # LF's reference (hosc.planning.references.foot_reference_slices)
    references[5] = lf_velocity_z
    return _inputs(
        plan, q0, planned_support=np.array([0.0, 1.0, 1.0, 1.0]), swing_foot_references=references, **overrides
    )


def _lf_joint_reference(tick, inputs, memory):
    outputs, next_memory = tick.Step(inputs, memory)
    return outputs.q_desired[0:3].copy(), outputs, next_memory


def test_a_swing_foot_that_touches_down_as_it_descends_is_held_where_it_touched_until_the_plans_touchdown(walk):
    tick, plan, q0 = walk
    num_support = tick.Diagnostics._fields.index("num_support")
    open_switch = np.array([0.0, 1.0, 1.0, 1.0])
    _, memory = tick.Step(_swinging_lf(plan, q0, 0.1, 0.01, foot_contact=open_switch), TickMemory())
    # Descending onto the ground: it has landed, counted once, and its reference stops where the foot is.
    touched, outputs, memory = _lf_joint_reference(tick, _swinging_lf(plan, q0, -0.1, 0.01), memory)
    assert memory.landed_early[0] and memory.early_touchdowns == 1
    model = RobotModel()
    model.SetState(q0, np.zeros(18))
    np.testing.assert_allclose(memory.landed_at[0], model.CalcFootPositions()[0], atol=1e-12)
    # A swing foot still (position controlled, Sec. V), while its planned reference goes on down 5 mm: held there,
    # at rest, whatever the switch says (and were the foot moved, where it touched).
    assert outputs.diagnostics[num_support] == 3 and np.all(outputs.joint_mode[0:3] > 0)
    held, outputs, memory = _lf_joint_reference(
        tick, _swinging_lf(plan, q0, -0.1, 0.005, foot_contact=open_switch), memory
    )
    np.testing.assert_allclose(held, touched, atol=1e-12)
    assert np.all(outputs.v_desired[0:3] == 0.0) and memory.early_touchdowns == 1
    # Followed, the planned reference would have moved the foot.
    _, free, _ = _lf_joint_reference(tick, _swinging_lf(plan, q0, -0.1, 0.005, foot_contact=open_switch), TickMemory())
    assert np.abs(free.q_desired[0:3] - touched).max() > 1e-3
    # The plan's touchdown finds it down, though its switch opened: a support foot, not a late one, the hold over.
    outputs, memory = tick.Step(_inputs(plan, q0, foot_contact=open_switch), memory)
    assert outputs.diagnostics[num_support] == 4 and not memory.awaiting_contact.any()
    assert not memory.landed_early.any()


def test_a_swing_foot_on_the_ground_as_its_reference_rises_is_leaving_it(walk):
    tick, plan, q0 = walk
    _, memory = tick.Step(_swinging_lf(plan, q0, 0.1), TickMemory())
    _, memory = tick.Step(_swinging_lf(plan, q0, 0.1), memory)
    assert not memory.landed_early.any() and memory.early_touchdowns == 0


def test_a_touch_far_above_the_terrain_is_not_a_touchdown(walk):
    # The switch closes on whatever the foot touches (the robot's other leg, say): a foot centre farther than
    # EARLY_FOOT_REACH from the terrain has not touched the ground.
    from hosc.control.kernels import EARLY_FOOT_REACH

    tick, plan, q0 = walk
    raised = np.array(q0, dtype=float)
    raised[6] += EARLY_FOOT_REACH  # the base, and with it every foot, that much higher
    _, memory = tick.Step(_swinging_lf(plan, raised, 0.1), TickMemory())
    _, memory = tick.Step(_swinging_lf(plan, raised, -0.1), memory)
    assert not memory.landed_early.any() and memory.early_touchdowns == 0
    _, memory = tick.Step(_swinging_lf(plan, q0, -0.1), memory)
    assert memory.landed_early[0] and memory.early_touchdowns == 1


def test_without_early_touchdowns_a_swing_foot_follows_its_reference_to_the_plans_touchdown():
    scenario = load_scenario(scenario_name="FlatWalk")
    assert scenario.controller.early_touchdown is False  # the default
    simulation = MakeSimulation(scenario)
    tick, plan, q0 = simulation.controller.tick, simulation.plan, simulation.q0
    _, memory = tick.Step(_swinging_lf(plan, q0, 0.1), TickMemory())
    _, memory = tick.Step(_swinging_lf(plan, q0, -0.1), memory)
    assert not memory.landed_early.any() and memory.early_touchdowns == 0


@pytest.fixture(scope="module", params=["compiled", "reference"])
def lost(request):
    """FlatWalk's tick with controller.lost_feet, at its first (standing) references, in each implementation."""
    text = f"{{controller: {{lost_feet: true, implementation: {request.param}}}}}"
    scenario = load_scenario(scenario_name="FlatWalk", scenario_text=text)
    simulation = MakeSimulation(scenario)
    return simulation.controller.tick, simulation.plan, simulation.q0


def _lf_moved(q0, hfe: float) -> np.ndarray:
    """q0 with LF's hip flexion turned by hfe [rad] (its foot swings forward by about 0.4 m times that)."""
    q = np.array(q0, dtype=float)
    q[8] += hfe  # LF_HFE (hosc.model.naming.JOINTS, after the base's 7 positions)
    return q


def test_a_support_foot_that_left_where_it_stood_with_its_switch_open_is_late_again_until_it_touches_down(lost):
    from hosc.control.kernels import LOST_FOOT_DRIFT

    tick, plan, q0 = lost
    num_support = tick.Diagnostics._fields.index("num_support")
    open_switch = np.array([0.0, 1.0, 1.0, 1.0])
    _, memory = tick.Step(_inputs(plan, q0), TickMemory())
    model = RobotModel()
    model.SetState(q0, np.zeros(18))
    standing = model.CalcFootPositions()
    assert memory.anchored.all()
    np.testing.assert_allclose(memory.anchored_at, standing, atol=1e-12)
    # LF 4 cm forward with its switch closed: on the ground (sliding), still supporting, its anchor kept.
    outputs, still = tick.Step(_inputs(plan, _lf_moved(q0, 0.1)), memory)
    assert outputs.diagnostics[num_support] == 4 and still.lost_feet == 0
    np.testing.assert_allclose(still.anchored_at, standing, atol=1e-12)
    # Rolled a few millimetres with its switch open (Eq. 33 unloading it, say): within the foot's radius, down.
    rolled = _lf_moved(q0, 0.02)
    model.SetState(rolled, np.zeros(18))
    assert 0.002 < np.linalg.norm(model.CalcFootPositions()[0] - standing[0]) < LOST_FOOT_DRIFT
    outputs, still = tick.Step(_inputs(plan, rolled, foot_contact=open_switch), memory)
    assert outputs.diagnostics[num_support] == 4 and still.lost_feet == 0
    # 4 cm off with its switch open: it has lost the ground, counted, a late foot, position controlled.
    outputs, dropped = tick.Step(_inputs(plan, _lf_moved(q0, 0.1), foot_contact=open_switch), memory)
    assert outputs.diagnostics[num_support] == 3 and dropped.lost_feet == 1
    assert dropped.awaiting_contact[0] and not dropped.anchored[0] and np.all(outputs.joint_mode[0:3] > 0)
    # It searches below its foothold as a late foot does, until its switch closes.
    outputs, searching = tick.Step(_inputs(plan, _lf_moved(q0, 0.1), foot_contact=open_switch), dropped)
    assert outputs.diagnostics[num_support] == 3 and searching.awaiting_contact[0]
    assert searching.late_time[0] == pytest.approx(tick._config.period) and searching.lost_feet == 1
    outputs, down = tick.Step(_inputs(plan, _lf_moved(q0, 0.1)), searching)
    assert outputs.diagnostics[num_support] == 4 and not down.awaiting_contact.any()
    model.SetState(_lf_moved(q0, 0.1), np.zeros(18))
    np.testing.assert_allclose(down.anchored_at[0], model.CalcFootPositions()[0], atol=1e-12)


def test_the_last_support_foot_is_never_dropped(lost):
    tick, plan, q0 = lost
    alone = np.array([1.0, 0.0, 0.0, 0.0])
    _, memory = tick.Step(_inputs(plan, q0, planned_support=alone, foot_contact=np.zeros(4)), TickMemory())
    assert memory.anchored.tolist() == [True, False, False, False]
    outputs, memory = tick.Step(
        _inputs(plan, _lf_moved(q0, 0.1), planned_support=alone, foot_contact=np.zeros(4)), memory
    )
    assert outputs.diagnostics[tick.Diagnostics._fields.index("num_support")] == 1 and memory.lost_feet == 0


def test_without_lost_feet_a_support_foot_supports_until_the_plan_lifts_it():
    scenario = load_scenario(scenario_name="FlatWalk")
    assert scenario.controller.lost_feet is False  # the default
    simulation = MakeSimulation(scenario)
    tick, plan, q0 = simulation.controller.tick, simulation.plan, simulation.q0
    _, memory = tick.Step(_inputs(plan, q0), TickMemory())
    outputs, memory = tick.Step(_inputs(plan, _lf_moved(q0, 0.1), foot_contact=np.array([0.0, 1, 1, 1])), memory)
    assert outputs.diagnostics[tick.Diagnostics._fields.index("num_support")] == 4 and memory.lost_feet == 0
    # Nor does its tick read the switches of feet that support.
    assert not tick.NeedsFootContact(np.ones(4), memory.to_vector())


def test_a_swing_foot_reference_out_of_reach_stretches_the_leg_towards_it(walk):
    from hosc.model.leg_kinematics import SHANK_LENGTH, THIGH_LENGTH, foot_position_in_base, hip_position_in_base

    tick, plan, q0 = walk
    # LF's reference 20 cm below its stance: beyond the leg's 0.4 m.
    outputs, _ = tick.Step(_swinging_lf(plan, q0, 0.0, -0.2), TickMemory())
    assert np.all(outputs.joint_mode[0:3] > 0)  # position controlled, not left limp
    model = RobotModel()
    model.SetState(q0, np.zeros(18))
    X_WB = model.CalcBasePose()
    R_WB, p_WB = X_WB.rotation().matrix(), X_WB.translation()
    reference = np.array(plan.foot_references_at(0.0), dtype=float)[0:3] - [0.0, 0.0, 0.2]
    towards = R_WB.T @ (reference - p_WB) - hip_position_in_base("LF")
    foot = foot_position_in_base("LF", outputs.q_desired[0:3]) - hip_position_in_base("LF")
    # The foot at the leg's full length on the line from the hip to the reference.
    np.testing.assert_allclose(foot, (THIGH_LENGTH + SHANK_LENGTH) * towards / np.linalg.norm(towards), atol=1e-9)


def test_swing_joint_rates_keep_within_the_joints_velocity_limits_at_a_straight_knee(walk):
    tick, plan, q0 = walk
    limit = RobotModel().joint_velocity_limit[0:3]
    # LF's knee all but straight (its Jacobian nearly singular), its reference moving down at 0.3 m/s.
    straight = np.array(q0, dtype=float)
    straight[9] = 1e-3  # LF_KFE
    outputs, _ = tick.Step(_swinging_lf(plan, straight, -0.3, -0.02), TickMemory())
    rates = outputs.v_desired[0:3]
    assert np.all(outputs.joint_mode[0:3] > 0)
    assert np.all(np.abs(rates) <= limit * (1 + 1e-12)) and np.isclose(np.max(np.abs(rates) / limit), 1.0)
    # Within reach and away from the straight knee, the rates are the foot's reference velocity through the leg.
    outputs, _ = tick.Step(_swinging_lf(plan, q0, 0.3, 0.02), TickMemory())
    model = RobotModel()
    model.SetState(q0, np.zeros(18))
    J_leg = model.CalcFootJacobian("LF_FOOT")[:, 6:9]
    np.testing.assert_allclose(outputs.v_desired[0:3], np.linalg.solve(J_leg, [0.0, 0.0, 0.3]), atol=1e-9)
    assert np.all(np.abs(outputs.v_desired[0:3]) < limit)
