"""The contact-constrained hierarchy (hosc.control.hqp, controller.formulation: hqp): Algorithm 1 where no limit
binds, the hierarchy's meaning where one does, and on the recorded walk states (tests/data/tick_states_*.npz) the
cascade's torques where the cascade keeps every limit and the limits kept where it does not."""

import dataclasses as dc
import os
import types

import numpy as np
import pytest
from conftest import recorded_ticks
from test_compiled_tick import VARIANTS

from hosc.control import hqp, hqp_kernels, kernels
from hosc.control.hybrid_osc import ControllerTick, TickMemory
from hosc.control.kernels import STATUS_OK
from hosc.control.task_prioritization import PrioritizeTasks, TaskTerms
from hosc.control.tick_data import TickInputs
from hosc.forces.closed_forms import ContactFrames
from hosc.model.initial_state import MakeInitialPositions
from hosc.model.naming import FEET, NUM_VELOCITIES
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain
from hosc.scenario import load_scenario

SCENARIOS = ("FlatWalk", "StemWalk", "RoughWalk")
# The bound for "the same torques" where no inequality is active.
SAME_TORQUE = 1e-6
# DAQP's primal feasibility tolerance (its default primal_tol): how far a QP's solution may miss an inequality
# [N, N m].
PRIMAL_TOLERANCE = 1e-6


def _no_inequalities(n):
    return hqp.Inequalities(np.zeros((0, n)), np.zeros(0))


def test_without_inequalities_the_hierarchy_is_algorithm_1():
    rng = np.random.default_rng(3)
    n = 12
    for _ in range(20):
        tasks = [TaskTerms(rng.normal(size=(m, n)), rng.normal(size=m), rng.normal(size=m)) for m in (4, 3, 5, 6)]
        tasks[2].J[1] = tasks[2].J[0] + tasks[1].J[0]  # a dependent row
        expected = PrioritizeTasks(tasks, n).qdd
        first = tasks[0]
        hierarchy = hqp.Hierarchy(
            hqp.Equalities(first.J, first.r_dd_desired - first.Jdot_v), _no_inequalities(n), tolerance=1e-6
        )
        for task in tasks[1:]:
            report = hierarchy.Level(task.J, task.r_dd_desired - task.Jdot_v)
            assert not report.bounded
        np.testing.assert_allclose(hierarchy.x, expected, rtol=0, atol=1e-10)


def test_the_compiled_level_step_is_the_numpy_one():
    rng = np.random.default_rng(11)
    for trial in range(30):
        n, k, m = 30, int(rng.integers(1, 13)), int(rng.integers(1, 19))
        Z = np.linalg.qr(rng.normal(size=(n, k)))[0]
        A = rng.normal(size=(m, n))
        if trial % 3 == 0 and m > 1:
            A[-1] = A[0]  # a dependent row
        b, x = rng.normal(size=m), rng.normal(size=n)
        G, g = rng.normal(size=(40, n)), rng.normal(size=40)
        numpy = hqp.LevelStep(A, b, x, Z, G, g, 1e-6, 1e-6)
        compiled = hqp_kernels.level_step(A, b, x, Z, G, g, 1e-6, 1e-6)
        z, null_basis, rank = numpy[:3]
        assert compiled[2] == rank
        np.testing.assert_allclose(compiled[0], z, atol=1e-9)
        # The null spaces are the same subspace (their bases may differ by an orthogonal change of basis).
        np.testing.assert_allclose(compiled[1] @ compiled[1].T, null_basis @ null_basis.T, atol=1e-9)
        for a, b_ in zip(compiled[3:8], numpy[3:8], strict=True):
            np.testing.assert_allclose(a, b_, atol=1e-9)
        np.testing.assert_allclose(compiled[8], numpy[8], atol=1e-9)
        np.testing.assert_allclose(compiled[9] @ compiled[9].T, numpy[9] @ numpy[9].T, atol=1e-9)
        assert compiled[10] == pytest.approx(numpy[10], abs=1e-9) and compiled[11] == numpy[11]


def test_the_compiled_contact_inequalities_are_the_numpy_ones():
    rng = np.random.default_rng(13)
    n = 18
    for c in (1, 2, 3, 4):
        M = np.eye(n) + 0.1 * rng.normal(size=(n, n))
        h, J_s = rng.normal(size=n), rng.normal(size=(3 * c, n))
        normals = rng.normal(size=(c, 3)) + [0.0, 0.0, 3.0]
        frames = ContactFrames(normals / np.linalg.norm(normals, axis=1)[:, None])
        limit, least = rng.uniform(10.0, 40.0, size=12), rng.uniform(0.0, 20.0, size=c)
        for joints in (np.arange(12), np.sort(rng.choice(12, size=3 * c, replace=False))):
            numpy = hqp.ContactInequalities(
                M, h, J_s, frames, mu=0.6, min_normal_force=least, torque_limit=limit, torque_joints=joints
            )
            G, g, soft = hqp_kernels.contact_inequalities(M, h, J_s, frames, 0.6, least, limit, joints)
            np.testing.assert_allclose(G, numpy.G, rtol=0, atol=1e-12)
            np.testing.assert_allclose(g, numpy.g, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(soft, numpy.soft)


def test_a_bounded_level_keeps_what_it_reached_and_leaves_the_rest_below():
    # x in R^2 with x_1 <= 1. Level 1 asks x_1 + x_2 = 4, which it can meet; level 2 asks x_1 = 3, which it can
    # meet only as far as x_1 = 1 without costing level 1: x = (1, 3).
    inequalities = hqp.Inequalities(np.array([[1.0, 0.0]]), np.array([1.0]))
    hierarchy = hqp.Hierarchy(hqp.Equalities(np.zeros((0, 2)), np.zeros(0)), inequalities)
    first = hierarchy.Level(np.array([[1.0, 1.0]]), np.array([4.0]))
    second = hierarchy.Level(np.array([[1.0, 0.0]]), np.array([3.0]))
    np.testing.assert_allclose(hierarchy.x, [1.0, 3.0], atol=1e-7)
    assert not first.bounded and first.residual == pytest.approx(0.0, abs=1e-12)
    assert second.bounded and second.residual == pytest.approx(2.0, abs=1e-6)
    assert second.active == 1


def test_a_level_the_limits_bound_is_met_in_the_least_squares_sense_within_them():
    # Level 1 asks x = (3, 3) within |x_i| <= 1: the nearest point (1, 1); the lower level has nothing left.
    G = np.vstack([np.eye(2), -np.eye(2)])
    hierarchy = hqp.Hierarchy(hqp.Equalities(np.zeros((0, 2)), np.zeros(0)), hqp.Inequalities(G, np.ones(4)))
    report = hierarchy.Level(np.eye(2), np.array([3.0, 3.0]))
    hierarchy.Level(np.array([[1.0, -1.0]]), np.array([5.0]))
    np.testing.assert_allclose(hierarchy.x, [1.0, 1.0], atol=1e-7)
    assert report.bounded and not hierarchy.relaxed


def test_limits_that_cannot_hold_with_the_equalities_are_moved_by_their_least_violation():
    # x_1 = 0 must hold; 1 <= x_1 and x_2 <= 2 cannot all hold: x_1 >= 1 is moved by 1, x_2 <= 2 stays.
    G = np.array([[-1.0, 0.0], [0.0, 1.0]])
    hierarchy = hqp.Hierarchy(
        hqp.Equalities(np.array([[1.0, 0.0]]), np.array([0.0])), hqp.Inequalities(G, np.array([-1.0, 2.0]))
    )
    hierarchy.Level(np.array([[0.0, 1.0]]), np.array([5.0]))
    assert hierarchy.relaxed
    np.testing.assert_allclose(hierarchy.x, [0.0, 2.0], atol=1e-7)
    np.testing.assert_allclose(hierarchy.g, [0.0, 2.0], atol=1e-7)


def test_soft_limits_are_moved_before_the_others():
    # x_1 = 0 must hold. The hard row x_2 <= 1 and the soft row x_1 >= 1 with x_2 >= 3 - x_1 ... : x_1 >= 1 cannot
    # hold, x_2 <= 1 can. Only the soft rows move: x_1 >= 1 by 1, and x_1 + x_2 >= 3 by 2 (x_2 stays at 1).
    G = np.array([[0.0, 1.0], [-1.0, 0.0], [-1.0, -1.0]])
    g = np.array([1.0, -1.0, -3.0])
    soft = np.array([False, True, True])
    hierarchy = hqp.Hierarchy(hqp.Equalities(np.array([[1.0, 0.0]]), np.array([0.0])), hqp.Inequalities(G, g, soft))
    hierarchy.Level(np.array([[0.0, 1.0]]), np.array([5.0]))
    assert hierarchy.relaxed and not hierarchy.relaxed_hard
    np.testing.assert_allclose(hierarchy.x, [0.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(hierarchy.g, [1.0, 0.0, -1.0], atol=1e-7)
    # Where the soft rows cannot make room by themselves (x_2 <= 1 against x_2 >= 2 with x_2 hard too), all move.
    hard = hqp.Inequalities(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([1.0, -2.0]), np.array([False, False]))
    hierarchy = hqp.Hierarchy(hqp.Equalities(np.array([[1.0, 0.0]]), np.array([0.0])), hard)
    hierarchy.Level(np.array([[0.0, 1.0]]), np.array([5.0]))
    assert hierarchy.relaxed and hierarchy.relaxed_hard
    assert (hard.G @ hierarchy.x - hierarchy.g).max() <= PRIMAL_TOLERANCE


def test_after_moving_the_limits_a_level_asks_its_values_from_where_x_moved():
    # x_1 = 0 must hold, so x_1 >= 1 cannot; x_1 + x_2 >= 3 can, and the least violation moves x_2 to 3 to keep it.
    # The level x_2 = 5 then asks 2 more from there (not 5): x = (0, 5).
    G = np.array([[-1.0, 0.0], [-1.0, -1.0], [0.0, 1.0]])
    g = np.array([-1.0, -3.0, 10.0])
    hierarchy = hqp.Hierarchy(
        hqp.Equalities(np.array([[1.0, 0.0]]), np.array([0.0])), hqp.Inequalities(G, g, np.array([True, True, False]))
    )
    report = hierarchy.Level(np.array([[0.0, 1.0]]), np.array([5.0]))
    assert hierarchy.relaxed
    np.testing.assert_allclose(hierarchy.x, [0.0, 5.0], atol=1e-6)
    assert report.residual == pytest.approx(0.0, abs=1e-6)


def test_contact_inequalities_limit_the_named_joints_and_mark_their_rows_soft():
    rng = np.random.default_rng(5)
    n, c = 18, 2
    M = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    h, J_s = rng.normal(size=n), rng.normal(size=(3 * c, n))
    frames = ContactFrames(np.array([[0.0, 0.0, 1.0], [0.0, 0.6, 0.8]]))
    limit = np.linspace(10.0, 21.0, 12)
    joints = np.array([3, 4, 5, 9, 10, 11])
    rows = hqp.ContactInequalities(
        M, h, J_s, frames, mu=0.5, min_normal_force=2.0, torque_limit=limit, torque_joints=joints
    )
    feet_rows = c * (1 + hqp.FRICTION_FACETS)
    assert rows.G.shape == (feet_rows + 2 * len(joints), n + 3 * c)
    assert not rows.soft[:feet_rows].any() and rows.soft[feet_rows:].all()
    # At any x the soft rows are tau_j - limit_j and -tau_j - limit_j of the named joints.
    x = rng.normal(size=n + 3 * c)
    tau = hqp.Torques(M, h, J_s, x)
    np.testing.assert_allclose(
        (rows.G @ x - rows.g)[feet_rows:], np.concatenate([tau[joints], -tau[joints]]) - np.tile(limit[joints], 2)
    )


def test_a_level_qp_daqp_cannot_solve_regularized_is_solved_by_its_proximal_iterations():
    # A bounded level's QP recorded on RoughWalk (robustness draw 2, t = 3.51 s): its zero step keeps every
    # inequality, at a vertex where two feet each hold their least normal force on two faces of their friction
    # polygons; DAQP on the regularized Hessian reports it infeasible.
    case = dict(np.load(os.path.join(os.path.dirname(__file__), "..", "data", "hqp_degenerate_level.npz")))
    H, f, A, upper = case["H"], case["f"], case["A"], case["upper"]
    assert (A @ np.zeros(len(f)) - upper).max() <= 1e-12  # z = 0 is feasible
    z, flag, _ = hqp._solve_semidefinite_qp(H, f, A, upper, case["active"].astype(bool), float(case["scale"]))
    assert flag in (1, 2)
    assert (A @ z - upper).max() <= PRIMAL_TOLERANCE
    # The optimum by an independent solver (Clarabel through Drake).
    from pydrake.solvers import ClarabelSolver, MathematicalProgram

    prog = MathematicalProgram()
    y = prog.NewContinuousVariables(len(f))
    prog.AddQuadraticCost(H, f, y, is_convex=True)
    prog.AddLinearConstraint(A, np.full(len(upper), -np.inf), upper, y)
    result = ClarabelSolver().Solve(prog)
    assert result.is_success()
    optimum = result.get_optimal_cost()
    cost = 0.5 * z @ H @ z + f @ z
    assert cost <= optimum + 1e-6 * max(1.0, abs(optimum)), (cost, optimum)


def test_an_unknown_formulation_is_named():
    with pytest.raises(ValueError, match=r"controller\.formulation='qp' is not allowed; allowed: cascade, hqp"):
        load_scenario(scenario_name="FlatWalk", scenario_text="{controller: {formulation: qp}}")
    with pytest.raises(ValueError, match=r"controller\.hqp_min_normal_force=-1\.0 is out of range; allowed: 0\.0 <="):
        load_scenario(scenario_name="FlatWalk", scenario_text="{controller: {hqp_min_normal_force: -1}}")


def _ticks(scenario_name, variants: dict, mu_safety=None, controller=None):
    """(scenario, terrain, model, {name: ControllerTick}) with one tick per variant: its controller fields (over
    the scenario's, with mu_safety and the fields `controller` if given)."""
    scenario = load_scenario(scenario_name=scenario_name)
    fields = dict(controller or {}) | ({} if mu_safety is None else {"mu_safety": mu_safety})
    if fields:
        scenario = dc.replace(scenario, controller=dc.replace(scenario.controller, **fields))
    terrain = Terrain(scenario.terrain)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    model = RobotModel(mass_scale=scenario.controller.model_mass_scale)
    ticks = {
        name: ControllerTick(
            model=model,
            config=dc.replace(scenario.controller, **fields),
            q_joint_nominal=q0[7:],
            terrain=terrain,
        )
        for name, fields in variants.items()
    }
    return scenario, terrain, model, ticks


def _support(tick, x, vector) -> list[int]:
    """The legs that support this tick: the plan's, without the late feet (as the tick finds them)."""
    support = np.zeros(4, dtype=np.int64)
    contact = np.ones(4) if x.foot_contact is None else np.asarray(x.foot_contact, dtype=float)
    kernels.support_into(
        np.asarray(x.planned_support, dtype=float),
        contact,
        np.asarray(vector, dtype=float),
        tick._settings,
        support,
        np.array(x.swing_foot_references, dtype=float),
        np.array(vector, dtype=float),
    )
    return [int(leg) for leg in np.flatnonzero(support)]


def _limits(scenario, terrain, model, tick, legs, x):
    """The hierarchy's equalities and inequalities at the model's state for these support legs, with the least
    normal forces the tick gives them (hqp_min_normal_force, scaled down for the legs Eq. 33 unloads)."""
    J_s = np.vstack([model.CalcFootJacobian(FEET[k]) for k in legs])
    M, h = model.CalcMassMatrix(), model.CalcCoriolisTerm() + model.CalcGravityTerm()
    frames = ContactFrames(terrain.normals_at(model.CalcFootPositions()[legs]))
    least = tick._least_normal_forces(types.SimpleNamespace(q=np.asarray(x.q)), x.load_transition, np.array(legs))
    assert np.all(least <= scenario.controller.hqp_min_normal_force)
    inequalities = hqp.ContactInequalities(
        M,
        h,
        J_s,
        frames,
        mu=scenario.controller.mu_safety,
        min_normal_force=least,
        torque_limit=tick._settings.effort_limit,
        torque_joints=_torque_joints(tick, legs),
    )
    return M, h, J_s, hqp.BaseEquationRows(M, h, J_s), inequalities, least


def _torque_joints(tick, legs):
    """The joints the tick limits: all in torque mode, the support legs' in hybrid mode (the swing legs' are
    position controlled)."""
    if tick._config.mode != "hybrid":
        return np.arange(12)
    return np.concatenate([np.arange(3 * leg, 3 * leg + 3) for leg in legs])


def _compare_formulations(scenario, terrain, model, ticks, x, vector, label) -> str | None:
    """Steps one state through the cascade and hqp (ticks "cascade" and "hqp") from the memory `vector` and checks
    hqp's solution: Eq. (1) with the support's forces, the cascade's torques within SAME_TORQUE where the cascade's
    own solution keeps every limit strictly ("free": no level bounded, none relaxed), every limit kept where it
    does not ("bound"); None for a tick that did not end OK."""
    index = ticks["cascade"]._diagnostics_index_of
    forces = index["F_LF_x"]
    memory = TickMemory.from_vector(vector)
    cascade, _ = ticks["cascade"].Step(x, memory)
    outputs, _ = ticks["hqp"].Step(x, memory)
    legs = _support(ticks["hqp"], x, vector)
    model.SetState(x.q, x.v)
    M, h, J_s, base, inequalities, least = _limits(scenario, terrain, model, ticks["hqp"], legs, x)

    def solution(d):
        return np.concatenate([d[-NUM_VELOCITIES:]] + [d[forces + 3 * leg : forces + 3 * leg + 3] for leg in legs])

    if outputs.diagnostics[index["status"]] != STATUS_OK:
        return None
    x_cascade, x_hqp = solution(cascade.diagnostics), solution(outputs.diagnostics)
    # Both solve Eq. (1) with the support's forces.
    np.testing.assert_allclose(base.A @ x_hqp, base.b, atol=1e-9, err_msg=label)
    np.testing.assert_allclose(hqp.Torques(M, h, J_s, x_hqp), outputs.tau, atol=1e-9, err_msg=label)
    if (inequalities.G @ x_cascade - inequalities.g).max() < -PRIMAL_TOLERANCE:
        kind = "free"
        np.testing.assert_allclose(outputs.tau, cascade.tau, rtol=0, atol=SAME_TORQUE, err_msg=label)
        # No level was bounded (the cascade's solution shows each could reach its optimum), none relaxed.
        bounded = [outputs.diagnostics[index[f"{task.name}_bounded"]] for task in ticks["hqp"].tasks]
        assert not any(bounded) and outputs.diagnostics[index["hqp_relaxed"]] == 0.0, label
    else:
        kind = "bound"
        assert (inequalities.G @ x_hqp - inequalities.g).max() <= PRIMAL_TOLERANCE, label
    # The limits themselves, read off the forces and torques: the ground's reaction on each foot pushes at
    # least its least normal force along the terrain's normal and needs at most mu_safety, and |tau| <= the limits.
    F_s = x_hqp[NUM_VELOCITIES:].reshape(-1, 3)
    normals = terrain.normals_at(model.CalcFootPositions()[legs])
    pressing = -np.einsum("ij,ij->i", F_s, normals)
    assert np.all(pressing >= least - PRIMAL_TOLERANCE), label
    tangential = np.linalg.norm(-F_s - pressing[:, None] * normals, axis=1)
    # (in force, not as a ratio: the feet Eq. 33 unloads carry next to nothing; the inscribed polygon's faces
    # lie cos(pi / 8) of the cone's radius in, so a face's tolerance is at most 1 / cos(pi / 8) < 2 of it)
    assert np.all(tangential <= scenario.controller.mu_safety * pressing + 2 * PRIMAL_TOLERANCE), label
    joints = _torque_joints(ticks["hqp"], legs)
    limit = ticks["hqp"]._settings.effort_limit[joints]
    assert np.all(np.abs(hqp.Torques(M, h, J_s, x_hqp)[joints]) <= limit + PRIMAL_TOLERANCE), label
    return kind


# Each walk at its mu_safety, and FlatWalk also at 0.4, where the cascade's (29) needs more on many more ticks.
@pytest.mark.parametrize("scenario_name, mu_safety", [(name, None) for name in SCENARIOS] + [("FlatWalk", 0.4)])
def test_hqp_gives_the_cascades_torques_where_the_cascade_keeps_every_limit_and_keeps_them_elsewhere(
    scenario_name, mu_safety
):
    formulations = {name: {"implementation": "reference", "formulation": name} for name in ("cascade", "hqp")}
    scenario, terrain, model, ticks = _ticks(scenario_name, formulations, mu_safety)
    inputs, memories = recorded_ticks(scenario_name)
    free = bound = 0
    for k, (x, vector) in enumerate(zip(inputs, memories, strict=True)):
        kind = _compare_formulations(scenario, terrain, model, ticks, x, vector, f"{scenario_name} state {k}")
        free, bound = free + (kind == "free"), bound + (kind == "bound")
    # Coverage: each kind of state is there in numbers.
    assert free >= 25 and bound >= 5, (free, bound)


def test_hqp_gives_the_cascades_torques_on_the_benchs_sampled_states_where_the_cascade_keeps_every_limit():
    # hosc-bench's states (Balance's stance on four feet and on three with LF lifted, joints and velocities
    # perturbed), each from a fresh memory, in hybrid and in torque mode.
    from apps.bench import _states

    for mode in ("hybrid", "torque"):
        formulations = {
            name: {"implementation": "reference", "formulation": name, "mode": mode} for name in ("cascade", "hqp")
        }
        scenario, terrain, model, ticks = _ticks("Balance", formulations)
        states = _states(scenario, terrain, RobotModel(), 40, np.random.default_rng(0))
        kinds = []
        for k, (q, v, support, base_ref, foot_ref, transition) in enumerate(states):
            x = TickInputs(q, v, support, base_ref, foot_ref, transition)
            kinds.append(
                _compare_formulations(scenario, terrain, model, ticks, x, TickMemory().to_vector(), f"{mode} {k}")
            )
        # Coverage: the torques were compared on at least half of the states on four feet and half on three.
        assert kinds[0::2].count("free") >= 10 and kinds[1::2].count("free") >= 10, (mode, kinds)


def _compare_implementations(scenario_name, fields=None) -> int:
    """Steps the recorded states of a walk through hqp's reference and compiled paths (with the controller fields
    `fields` changed) and compares their outputs and next memories; returns how many states' solutions have limits
    that bind.

    The compiled path runs the same hierarchy on the compiled tick's kinematics, dynamics, task rows, limits and
    target distribution, which agree with the reference's to rounding; the tolerances are the compiled cascade's
    against the reference (test_recorded_ticks): a few hundred ulps of torques up to a few hundred N m, and of
    diagnostics up to ~1e3 in their units. Where a level is bounded, DAQP's active-set solution is exact to
    rounding too."""
    implementations = {
        name: {**(fields or {}), "implementation": name, "formulation": "hqp"} for name in ("reference", "compiled")
    }
    _, _, _, ticks = _ticks(scenario_name, implementations)
    assert ticks["compiled"].compiled and not ticks["reference"].compiled
    index = ticks["reference"]._diagnostics_index_of
    timings = [index["tick_us"], index["tick_inputs_us"]]
    inputs, memories = recorded_ticks(scenario_name)
    limited = 0
    for k, (x, vector) in enumerate(zip(inputs, memories, strict=True)):
        memory = TickMemory.from_vector(vector)
        (expected, expected_memory), (outputs, next_memory) = (
            ticks[name].Step(x, memory) for name in ("reference", "compiled")
        )
        label = f"{scenario_name} state {k}"
        np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=1e-9, err_msg=label)
        d, d_expected = outputs.diagnostics.copy(), expected.diagnostics.copy()
        d[timings] = d_expected[timings] = 0.0
        np.testing.assert_allclose(d, d_expected, rtol=0, atol=1e-8, err_msg=label)
        np.testing.assert_allclose(
            next_memory.to_vector(), expected_memory.to_vector(), rtol=0, atol=1e-8, err_msg=label
        )
        for name in ("q_desired", "v_desired", "joint_mode"):  # the swing legs' position loops' references
            value, value_expected = getattr(outputs, name), getattr(expected, name)
            assert (value is None) == (value_expected is None), f"{name}, {label}"
            if value is not None:
                np.testing.assert_allclose(value, value_expected, rtol=0, atol=1e-9, err_msg=f"{name}, {label}")
        limited += d[index["hqp_active_constraints"]] > 0  # limits bind at the tick's solution
    return limited


# Each walk as configured, and with limits that bind on many of its states: FlatWalk at mu_safety 0.4, RoughWalk
# with every foot pressing at least the 20 N its cascade's guard asks.
@pytest.mark.parametrize(
    "scenario_name, controller",
    [(name, {}) for name in SCENARIOS]
    + [("FlatWalk", {"mu_safety": 0.4}), ("RoughWalk", {"hqp_min_normal_force": 20.0})],
)
def test_hqp_on_the_compiled_stages_is_hqp_on_the_reference_path(scenario_name, controller):
    limited = _compare_implementations(scenario_name, controller)
    if controller:
        assert limited >= 5, limited


def _weighted_orientation():
    tasks = load_scenario(scenario_name="FlatWalk").controller.tasks
    return [dc.replace(task, weight=[2.0]) if task.name == "base_orientation" else task for task in tasks]


# On FlatWalk's recorded states, the configurations the compiled cascade is compared in (test_compiled_tick: every
# swing-leg compensation, including Eq. 18 given by Python, every projection, the weighted pseudo-inverse, flat
# normals, abrupt support changes, the other closed forms, load weights, the swing feet as tasks in torque mode),
# then a task with row weights (its rows given by Python) and the allocator's target where the closed form's guard
# misses a limit.
HQP_VARIANTS = [
    *VARIANTS,
    dict(tasks=_weighted_orientation()),
    dict(limit_torques=True, unilateral=True, min_normal_force=20.0),
]


@pytest.mark.parametrize(
    "fields", HQP_VARIANTS, ids=lambda v: ",".join("weighted_task" if k == "tasks" else f"{k}={v[k]}" for k in v)
)
def test_hqp_on_the_compiled_stages_is_hqp_on_the_reference_path_in_other_configurations(fields):
    _compare_implementations("FlatWalk", fields)


def test_hqp_on_the_compiled_stages_takes_a_force_programs_target_as_the_reference():
    # A program reaches its optimum to its solver's tolerance (Clarabel's 1e-8 relative), and its iterations carry
    # the inputs' rounding further than a closed form: the torques agree as the cascade's do through the programs
    # (test_compiled_tick), not to rounding.
    fields = dict(force_method="min_torque", solver="clarabel", formulation="hqp")
    implementations = {name: {**fields, "implementation": name} for name in ("reference", "compiled")}
    _, _, _, ticks = _ticks("FlatWalk", implementations)
    inputs, memories = recorded_ticks("FlatWalk")
    for k, (x, vector) in enumerate(zip(inputs, memories, strict=True)):
        memory = TickMemory.from_vector(vector)
        expected, outputs = (ticks[name].Step(x, memory)[0] for name in ("reference", "compiled"))
        np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=1e-2, err_msg=f"FlatWalk state {k}")
