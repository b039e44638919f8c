"""The compiled tick against the reference tick (the executable specification) on controller ticks recorded from
FlatWalk, StemWalk and RoughWalk (tests/data/tick_states_*.npz, written by tools/record_tick_states.py): hybrid
mode with every leg in swing, Eq. (33)'s load transitions, swing feet on the ground, the terrain's normals on the
stem and the boxes, and the allocator's QP where (29)'s closed form misses a torque limit (StemWalk) or a least
normal force (RoughWalk). The files hold only what the controller read; both implementations' outputs are
computed here."""

import dataclasses as dc
import pathlib

import numpy as np
import pytest
from conftest import recorded_ticks

from hosc.control.hybrid_osc import ControllerTick, TickMemory
from hosc.model.initial_state import MakeInitialPositions
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain
from hosc.scenario import load_scenario

DATA = pathlib.Path(__file__).resolve().parents[1] / "data"
SCENARIOS = ("FlatWalk", "StemWalk", "RoughWalk")
LEGS = ("LF", "RF", "LH", "RH")
# Both implementations compute the same quantities by the same algorithms in double precision, differing in the
# order of operations and in the bases of null spaces (the outputs are invariant to them): torques of up to a few
# hundred N m through products of 18 x 18 matrices agree to a few hundred ulps, far below 1e-9 N m; forces and
# accelerations, up to ~1e3 in their units, to 1e-8.
TORQUE_TOLERANCE = 1e-9
DIAGNOSTICS_TOLERANCE = 1e-8
# Where the allocator's QP gives the distribution both implementations solve it with N_P in another orthonormal
# basis: the same convex program, so the same optimum to OSQP's tolerance (eps 1e-5 relative on tens of N m).
QP_TORQUE_TOLERANCE = 1e-2


def _ticks(scenario_name: str) -> dict[str, ControllerTick]:
    scenario = load_scenario(scenario_name=scenario_name)
    terrain = Terrain(scenario.terrain)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    model = RobotModel(mass_scale=scenario.controller.model_mass_scale)
    return {
        implementation: ControllerTick(
            model=model,
            config=dc.replace(scenario.controller, implementation=implementation),
            q_joint_nominal=q0[7:],
            terrain=terrain,
        )
        for implementation in ("reference", "compiled")
    }


@pytest.fixture(scope="module", params=SCENARIOS)
def recorded(request):
    return request.param, _ticks(request.param), *recorded_ticks(request.param)


def _timings(tick):
    return [tick.Diagnostics._fields.index(name) for name in ("tick_us", "tick_inputs_us")]


def _qp_distributed(memory: TickMemory, next_memory: TickMemory) -> bool:
    return (
        next_memory.allocator_torque_limited + next_memory.allocator_normal_limited
        > memory.allocator_torque_limited + memory.allocator_normal_limited
    )


def _assert_same_tick(ticks, inputs, memory_vector, label):
    """Steps both implementations and compares them; returns whether the allocator's QP distributed the forces."""
    memory = TickMemory.from_vector(memory_vector)
    (expected, expected_memory), (outputs, next_memory) = (
        ticks[name].Step(inputs, memory) for name in ("reference", "compiled")
    )
    qp = _qp_distributed(memory, expected_memory)
    assert _qp_distributed(memory, next_memory) == qp, label
    if qp:
        np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=QP_TORQUE_TOLERANCE, err_msg=label)
        return True
    np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=TORQUE_TOLERANCE, err_msg=label)
    timings = _timings(ticks["reference"])
    d, d_expected = outputs.diagnostics.copy(), expected.diagnostics.copy()
    d[timings] = d_expected[timings] = 0.0
    np.testing.assert_allclose(d, d_expected, rtol=0, atol=DIAGNOSTICS_TOLERANCE, err_msg=label)
    for name in ("q_desired", "v_desired", "joint_mode"):
        value, value_expected = getattr(outputs, name), getattr(expected, name)
        assert (value is None) == (value_expected is None), f"{name}, {label}"
        if value is not None:
            np.testing.assert_allclose(value, value_expected, rtol=0, atol=1e-9, err_msg=f"{name}, {label}")
    np.testing.assert_allclose(
        next_memory.to_vector(), expected_memory.to_vector(), rtol=0, atol=DIAGNOSTICS_TOLERANCE, err_msg=label
    )
    return False


def test_the_recorded_states_cover_what_the_comparison_needs(recorded):
    scenario_name, ticks, inputs, memories = recorded
    reference = ticks["reference"]
    swing = np.array([x.planned_support < 0.5 for x in inputs])
    assert reference._config.mode == "hybrid"
    for i, leg in enumerate(LEGS):
        assert swing[:, i].sum() >= 10, f"{leg} in swing"
    assert sum(bool(np.any(x.load_transition[6:8] > 0)) for x in inputs) >= 10
    on_ground = [
        x.foot_contact is not None and np.any((x.planned_support < 0.5) & (x.foot_contact > 0.5)) for x in inputs
    ]
    assert sum(on_ground) >= 5
    tilted = 0
    for x in inputs:
        reference._model.SetState(x.q, x.v)
        feet = reference._model.CalcFootPositions()[x.planned_support > 0.5]
        tilted += bool(np.any(reference._terrain.normals_at(feet)[:, 2] < np.cos(np.radians(2.0))))
    if scenario_name in ("StemWalk", "RoughWalk"):
        assert tilted >= 10
    # The guard: ticks whose closed form misses a limit, so that the allocator's QP distributes the forces.
    limited = {"allocator_torque_limited": 0, "allocator_normal_limited": 0}
    for x, memory in zip(inputs, memories, strict=True):
        before = TickMemory.from_vector(memory)
        _, after = reference.Step(x, before)
        for field in limited:
            limited[field] += getattr(after, field) > getattr(before, field)
    if scenario_name == "StemWalk":
        assert limited["allocator_torque_limited"] >= 5, limited
    if scenario_name == "RoughWalk":
        assert limited["allocator_normal_limited"] >= 5, limited


def test_the_compiled_tick_is_the_references_on_recorded_walk_states(recorded):
    scenario_name, ticks, inputs, memories = recorded
    qp = 0
    for k, (x, memory) in enumerate(zip(inputs, memories, strict=True)):
        qp += _assert_same_tick(ticks, x, memory, f"{scenario_name} state {k}")
    assert qp < len(inputs) // 2  # most states are compared to rounding


def test_a_late_foot_searches_for_the_ground_alike_on_recorded_stances(recorded):
    # A foot the plan has put back in support that has not touched down: on four-foot stances, each leg in turn
    # is made late (10 ms, open contact switch), so that both implementations move its reference down along the
    # terrain's normal and treat it as a swing foot.
    scenario_name, ticks, inputs, memories = recorded
    stances = [k for k, x in enumerate(inputs) if np.all(x.planned_support > 0.5)][::8][:6]
    assert len(stances) >= 4
    for k in stances:
        for i, leg in enumerate(LEGS):
            memory = TickMemory.from_vector(memories[k])
            late = dc.replace(
                memory,
                awaiting_contact=np.eye(4, dtype=bool)[i] | memory.awaiting_contact,
                late_time=memory.late_time + 0.01 * np.eye(4)[i],
            )
            contact = np.ones(4)
            contact[i] = 0.0
            x = dc.replace(inputs[k], foot_contact=contact)
            _assert_same_tick(ticks, x, late.to_vector(), f"{scenario_name} state {k}, {leg} late")
            _, next_memory = ticks["compiled"].Step(x, late)
            assert next_memory.awaiting_contact[i], f"{scenario_name} state {k}, {leg} late"


def test_both_implementations_fall_back_alike_without_support_or_on_non_finite_input(recorded):
    scenario_name, ticks, inputs, memories = recorded
    x, memory = inputs[0], memories[0]
    for label, bad in (
        ("no support", dc.replace(x, planned_support=np.zeros(4))),
        ("NaN state", dc.replace(x, v=np.where(np.arange(18) == 7, np.nan, x.v))),
    ):
        _assert_same_tick(ticks, bad, memory, f"{scenario_name}, {label}")
