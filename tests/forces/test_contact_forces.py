"""The contact force allocator (Sec. VI): internal forces, the methods of Eqs. (26)-(32), the stem figure."""

import os

import numpy as np
import pytest
import scipy.linalg
from conftest import random_state

from hosc.control.inverse_dynamics import SolveInverseDynamics
from hosc.forces import contact_forces
from hosc.forces.contact_forces import (
    TORQUE_EXCESS_TOLERANCE,
    AllocatorConfig,
    ContactForceAllocator,
    ContactFrames,
    LoadWeights,
    MotionForces,
    RequiredFriction,
    SupportTransitionWeights,
    _TorqueLimitedTangentialProgram,
)
from hosc.forces.force_methods import ForceProblem
from hosc.model.initial_state import StancePositions
from hosc.model.naming import FEET, LEGS
from hosc.model.starleth import FOOT_RADIUS
from hosc.model.terrain import Terrain
from hosc.scenario import TerrainConfig

ALL_METHODS = ("none", "min_force", "min_tangential", "min_friction", "min_torque")
LARGE_LIMIT = np.full(12, 1e3)


def _problem(F_sm, A, solution, normals, unloaded=None):
    """The ForceProblem of a motion's F_sm and A on these normals (every foot weighted 1)."""
    return ForceProblem(
        F_sm=F_sm, A=A, tau_m=solution.tau_m, N_P=solution.N_P, frames=ContactFrames(normals), unloaded=unloaded
    )


def _kkt_acceleration(model, tau, J_s, Jdot_v):
    """Forward dynamics with the support constraints: [M J^T; J 0] [qdd; F] = [S^T tau - h; -Jdot v]."""
    M = model.CalcMassMatrix()
    h = model.CalcCoriolisTerm() + model.CalcGravityTerm()
    n, m = M.shape[0], J_s.shape[0]
    kkt = np.block([[M, J_s.T], [J_s, np.zeros((m, m))]])
    return np.linalg.solve(kkt, np.concatenate([model.S.T @ tau - h, -Jdot_v]))[:n]


def _motion(model, q, v, feet, rng):
    model.SetState(q, v)
    M = model.CalcMassMatrix()
    h = model.CalcCoriolisTerm() + model.CalcGravityTerm()
    J_s, Jdot_v = model.CalcSupportJacobian(feet), model.CalcSupportJdotV(feet)
    qdd = _kkt_acceleration(model, rng.normal(scale=3.0, size=12), J_s, Jdot_v)
    solution = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
    return M, h, J_s, Jdot_v, qdd, solution


@pytest.mark.parametrize("num_feet", [3, 4])
def test_internal_forces_do_not_change_the_motion(robot_model, stand_positions, num_feet):
    rng = np.random.default_rng(num_feet)
    feet = FEET[:num_feet]
    for _ in range(5):
        q, v = random_state(rng, stand_positions)
        q[:4] = [1, 0, 0, 0]
        _, _, J_s, Jdot_v, qdd, solution = _motion(robot_model, q, v, feet, rng)
        tau_0 = rng.normal(scale=10.0, size=solution.N_P.shape[1])
        with_internal = _kkt_acceleration(robot_model, solution.tau_m + solution.N_P @ tau_0, J_s, Jdot_v)
        without = _kkt_acceleration(robot_model, solution.tau_m, J_s, Jdot_v)
        np.testing.assert_allclose(without, qdd, atol=1e-8)
        np.testing.assert_allclose(with_internal, without, atol=1e-8)


def _stem_stance(num_feet: int, base_point: str = "centroid"):
    """The robot on the 40-degree stem: four feet, or LF lifted with the base over the centroid of the other
    three feet (as in the notes' table) or over StemShift's low-friction point, which needs less torque."""
    terrain = Terrain(TerrainConfig(kind="stem", stem_radius=0.27))
    centres = []
    for leg in LEGS:
        x = 0.25 if leg[1] == "F" else -0.25
        y = 0.185 if leg[0] == "L" else -0.185
        centres.append(terrain.sphere_resting_point(x, y, FOOT_RADIUS)[0])
    contact_z = terrain.sphere_resting_point(0.0, 0.185, FOOT_RADIUS)[1][2]
    if num_feet == 4:
        base, feet = np.array([0.0, 0.0, contact_z + 0.33]), FEET
    elif base_point == "centroid":
        base, feet = np.array([*np.mean(np.array(centres)[1:, :2], axis=0), contact_z + 0.30]), FEET[1:]
    else:
        base, feet = np.array([-0.075, 0.0, contact_z + 0.27]), FEET[1:]
    return terrain, StancePositions(base, np.array(centres)), feet


def _static_allocations(
    robot_model,
    num_feet,
    methods=ALL_METHODS,
    torque_limit=LARGE_LIMIT,
    base_point="centroid",
    mu_safety=0.5,
    solver="snopt",
):
    terrain, q, feet = _stem_stance(num_feet, base_point)
    robot_model.SetState(q, np.zeros(18))
    M, h = robot_model.CalcMassMatrix(), robot_model.CalcGravityTerm()
    J_s = robot_model.CalcSupportJacobian(feet)
    qdd = np.zeros(18)
    solution = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
    normals = terrain.normals_at(robot_model.CalcFootPositions(feet))
    out = {}
    for method in methods:
        allocator = ContactForceAllocator(
            AllocatorConfig(
                force_method=method, mu_safety=mu_safety, solver=solver if method == "min_torque" else "snopt"
            ),
            torque_limit=torque_limit,
        )
        out[method] = allocator.Allocate(
            M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals
        )
    return out, (M, h, J_s, qdd, solution, normals)


@pytest.mark.parametrize("num_feet", [3, 4])
def test_every_method_satisfies_equation_1(robot_model, num_feet):
    allocations, (M, h, J_s, qdd, _, _) = _static_allocations(robot_model, num_feet)
    for method, result in allocations.items():
        assert not result.fallback, method
        residual = M @ qdd + h + J_s.T @ result.F_s
        residual[6:] -= result.tau
        np.testing.assert_allclose(residual, 0.0, atol=1e-8, err_msg=method)


def test_required_friction_on_the_stem_orders_as_in_the_paper_with_four_feet(robot_model):
    mu = {m: r.mu_required.max() for m, r in _static_allocations(robot_model, 4)[0].items()}
    assert mu["min_friction"] <= mu["min_tangential"] + 0.01 <= mu["min_force"] + 0.02
    # The feet squeeze the stem: the normal forces alone carry the weight.
    assert mu["min_tangential"] <= 0.05 and mu["min_friction"] <= 0.05
    # Vertical forces (the flat-ground choice) need about tan 40 deg.
    assert mu["min_force"] > 0.8 and mu["none"] > 0.6


def test_required_friction_on_the_stem_orders_as_in_the_paper_with_three_feet(robot_model):
    allocations = _static_allocations(robot_model, 3)[0]
    mu = {m: r.mu_required.max() for m, r in allocations.items()}
    assert mu["min_friction"] <= mu["min_tangential"] + 0.01 <= mu["min_force"] + 0.02
    assert mu["min_friction"] <= 0.6 * mu["min_force"]
    # The constrained minimization spreads the friction equally over the stance feet.
    ratios = allocations["min_friction"].mu_required
    assert ratios.max() - ratios.min() <= 0.05


@pytest.mark.parametrize("solver", ["snopt", "clarabel"])
def test_torque_limits_hold_for_the_optimizing_methods(robot_model, solver):
    limit = np.full(12, 16.0)
    allocations, _ = _static_allocations(
        robot_model,
        3,
        ("min_friction", "min_torque"),
        torque_limit=limit,
        base_point="low_friction",
        mu_safety=0.6,
        solver=solver,
    )
    unconstrained, _ = _static_allocations(robot_model, 3, ("min_friction",), base_point="low_friction")
    # Without limits the optimum needs more than 16 N m somewhere, so the bound is active.
    assert np.abs(unconstrained["min_friction"].tau).max() > 16.5
    for method, result in allocations.items():
        assert not result.fallback, method
        assert np.all(np.abs(result.tau) <= limit + 1e-6), method


@pytest.mark.parametrize("solver", ["snopt", "clarabel"])
def test_min_torque_keeps_the_friction_below_mu_safety(robot_model, solver):
    config = AllocatorConfig(force_method="min_torque", mu_safety=0.3, solver=solver)
    allocator = ContactForceAllocator(config, torque_limit=LARGE_LIMIT)
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 4, ())
    result = allocator.Allocate(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)
    assert not result.fallback
    assert result.mu_required.max() <= 0.3 + 1e-4
    # ... and among such distributions it has less torque than the zero-friction one of (29).
    tangential = _static_allocations(robot_model, 4, ("min_tangential",))[0]["min_tangential"]
    assert result.tau @ result.tau < tangential.tau @ tangential.tau


def test_selective_forces_are_met_exactly_when_feasible_and_in_least_squares_otherwise(robot_model):
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 4, ())
    allocator = ContactForceAllocator(AllocatorConfig(force_method="min_tangential"), torque_limit=LARGE_LIMIT)
    common = dict(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)
    F_sm, A = MotionForces(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P)
    # One foot (3 rows of a rank-6 A): feasible, met exactly.
    desired = np.array([5.0, -3.0, -40.0])
    result = allocator.Allocate(**common, method="selective", F_desired=desired, selected_feet=[1])
    np.testing.assert_allclose(result.F_s[3:6], desired, atol=1e-8)
    # All four feet with an arbitrary target (12 rows, rank 6): the least-squares solution.
    target = np.random.default_rng(0).normal(scale=30.0, size=12)
    result = allocator.Allocate(**common, method="selective", F_desired=target, selected_feet=[0, 1, 2, 3])
    best = np.linalg.lstsq(A, target - F_sm, rcond=None)[0]
    np.testing.assert_allclose(result.F_s, F_sm + A @ best, atol=1e-6)
    assert np.linalg.norm(result.F_s - target) > 1.0


def test_a_failed_optimization_falls_back_to_the_least_squares_solution_and_is_counted(robot_model):
    # mu_safety = 0.01 on three feet of the stem is infeasible (min_friction needs 0.37 there): the (29)
    # solution is used, and said so.
    config = AllocatorConfig(force_method="min_torque", mu_safety=0.01)
    allocator = ContactForceAllocator(config, torque_limit=LARGE_LIMIT)
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 3, ())
    result = allocator.Allocate(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)
    assert result.fallback
    assert result.solver_status != "ok"
    tangential = _static_allocations(robot_model, 3, ("min_tangential",))[0]["min_tangential"]
    np.testing.assert_allclose(result.tau, tangential.tau, atol=1e-9)
    assert np.all(np.isfinite(result.tau))


def test_support_transition_blends_continuously_between_the_distributions():
    # Eq. (33) with errata 5: F = w_4 F^4 + w_i F^i + w_j F^j, from F^i (the landed leg unloaded) at x = 0
    # through F^4 at x = 1/2 to F^j (the next swing leg unloaded) at x = 1.
    F_4, F_i, F_j = np.full(3, 4.0), np.full(3, 1.0), np.full(3, 2.0)

    def blend(x):
        w_4, w_i, w_j = SupportTransitionWeights(x)
        return w_4 * F_4 + w_i * F_i + w_j * F_j

    np.testing.assert_allclose(blend(0.0), F_i)
    np.testing.assert_allclose(blend(0.5), F_4)
    np.testing.assert_allclose(blend(1.0), F_j)
    xs = np.linspace(0, 1, 1001)
    assert all(sum(SupportTransitionWeights(x)) == pytest.approx(1.0) for x in xs)
    values = np.array([blend(x)[0] for x in xs])
    # Continuous: over a step of 1/1000 in x the blend moves by at most the spread of the distributions / 100.
    assert np.abs(np.diff(values)).max() < 0.01 * (4.0 - 1.0)


def test_required_friction_of_a_pulling_foot_is_infinite_and_of_an_unloaded_foot_zero():
    normals = np.tile([0.0, 0.0, 1.0], (3, 1))
    F_s = np.array([0.0, 1.0, -10.0, 0.0, 1.0, 10.0, 0.1, 0.0, 0.5])  # pressing, pulling, nearly unloaded
    ratios = RequiredFriction(F_s, normals, unloaded_below=2.0)
    np.testing.assert_allclose(ratios[0], 0.1)
    assert ratios[1] == np.inf and ratios[2] == 0.0


@pytest.mark.parametrize(
    "config, message",
    [
        (
            AllocatorConfig(force_method="max_grip"),
            "force_method='max_grip' is not allowed; allowed: none, min_force, min_tangential, min_friction, "
            "min_torque, selective",
        ),
        (AllocatorConfig(mu_safety=0.0), "mu_safety=0.0 is out of range; allowed: 0.0 < mu_safety <= 5.0"),
        (AllocatorConfig(solver="gurobi"), "solver='gurobi' is not allowed; allowed: snopt, ipopt, clarabel"),
        (
            AllocatorConfig(force_method="min_friction", solver="clarabel"),
            "solver='clarabel' solves min_torque (Eq. 31, a second-order cone program); min_friction (Eq. 30) is "
            "not convex: use snopt or ipopt",
        ),
        (AllocatorConfig(foot_weighting="area"), "foot_weighting='area' is not allowed; allowed: fixed, load"),
        (AllocatorConfig(max_iterations=0), "max_iterations=0 is out of range; allowed: 1 <= max_iterations <= 100000"),
    ],
)
def test_bad_allocator_settings_are_rejected_naming_the_field(config, message):
    with pytest.raises(ValueError) as error:
        ContactForceAllocator(config, torque_limit=LARGE_LIMIT)
    assert str(error.value) == message


def test_a_support_foot_without_a_normal_is_named(robot_model):
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 4, ())
    normals = normals.copy()
    normals[2] = 0.0
    allocator = ContactForceAllocator(AllocatorConfig(), torque_limit=LARGE_LIMIT)
    with pytest.raises(ValueError, match=r"contact normal \[0\.0, 0\.0, 0\.0\] of support foot 2 is not a direction"):
        allocator.Allocate(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)


def _cross_matrix(p):
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def test_static_tangential_friction_balances_the_weight_and_matches_an_independent_solution():
    from hosc.forces.contact_forces import StaticTangentialFriction

    # Flat ground: vertical reactions carry the weight without tangential force anywhere in the triangle.
    contacts = np.array([[0.25, 0.185, 0.0], [0.25, -0.185, 0.0], [-0.25, -0.185, 0.0]])
    up = np.tile([0.0, 0.0, 1.0], (3, 1))
    np.testing.assert_allclose(StaticTangentialFriction(contacts, up, [[0.1, -0.05], [0.0, -0.02]]), 0.0, atol=1e-9)
    # Outside the triangle a foot would have to pull.
    assert StaticTangentialFriction(contacts, up, [[-0.2, 0.15]])[0] == np.inf
    # The 40-degree stem (R = 0.29 m), CoG above the centroid of three feet: against the same problem solved
    # independently, as the KKT system of min |tangential reactions|^2 subject to force and moment balance.
    terrain = Terrain(TerrainConfig(kind="stem", stem_radius=0.29))
    points = np.array([[x, y, terrain.height(x, y)] for x, y in contacts[:, :2]])
    normals = np.array([terrain.normal(x, y) for x, y in contacts[:, :2]])
    centroid = np.mean(points, axis=0)[:2]
    E = np.vstack([np.hstack([np.eye(3)] * 3), np.hstack([_cross_matrix(p) for p in points])])
    tangents = [scipy.linalg.null_space(n[None, :]).T for n in normals]
    D_T = scipy.linalg.block_diag(*tangents)
    kkt = np.block([[2.0 * D_T.T @ D_T, E.T], [E, np.zeros((6, 6))]])
    rhs = np.concatenate([np.zeros(9), [0.0, 0.0, 1.0, centroid[1], -centroid[0], 0.0]])
    f = np.linalg.solve(kkt, rhs)[:9].reshape(3, 3)
    expected = max(np.linalg.norm(t @ f_i) / (n @ f_i) for t, n, f_i in zip(tangents, normals, f, strict=True))
    assert StaticTangentialFriction(points, normals, centroid)[0] == pytest.approx(expected, rel=1e-9)
    # The flat-ground assumption (vertical forces) needs tan(40 deg) = 0.84 on the same feet: (29) needs less.
    assert StaticTangentialFriction(points, normals, centroid)[0] < np.tan(np.arcsin(0.185 / 0.29))


@pytest.mark.parametrize(
    "method, solver",
    [("min_tangential", "snopt"), ("min_friction", "snopt"), ("min_torque", "snopt"), ("min_torque", "clarabel")],
)
def test_an_unloaded_foot_gives_the_three_foot_distribution_of_the_same_method(robot_model, method, solver):
    # Eq. (33)'s F^{i}: within the four-foot support, the distribution in which foot i carries nothing. Standing
    # still, its forces on the other feet are the ones the method chooses once foot i has lifted, so the blend
    # arrives where the three-foot support starts. The base stands over the centroid of the other three feet.
    terrain, q, _ = _stem_stance(3)
    robot_model.SetState(q, np.zeros(18))
    M, h, qdd = robot_model.CalcMassMatrix(), robot_model.CalcGravityTerm(), np.zeros(18)
    limit = np.full(12, 40.0)

    def allocate(feet, **kwargs):
        J_s = robot_model.CalcSupportJacobian(feet)
        solution = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
        normals = terrain.normals_at(robot_model.CalcFootPositions(feet))
        allocator = ContactForceAllocator(
            AllocatorConfig(force_method=method, mu_safety=0.6, solver=solver), torque_limit=limit
        )
        F_sm, A = MotionForces(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P)
        override = kwargs.pop("method", None)
        problem = _problem(F_sm, A, solution, normals, **kwargs)
        result = allocator.AllocateInternalForces(problem, method=override, with_friction=False)
        assert not result.fallback
        return result, normals

    unloaded, normals = allocate(FEET, unloaded=0)
    lifted, lifted_normals = allocate(FEET[1:])
    np.testing.assert_allclose(unloaded.F_s[:3], 0.0, atol=1e-5)
    assert np.all(np.abs(unloaded.tau) <= limit + 1e-6)
    mu_unloaded = RequiredFriction(unloaded.F_s[3:], normals[1:])
    mu_lifted = RequiredFriction(lifted.F_s, lifted_normals)
    if method == "min_tangential":
        np.testing.assert_allclose(unloaded.F_s[3:], lifted.F_s, atol=1e-6)
    else:
        # The optimizing methods reach the same optimum (the forces need not be unique).
        assert mu_unloaded.max() == pytest.approx(mu_lifted.max(), abs=2e-3)
    # min_friction's unloaded distribution needs less friction than (29)'s.
    if method == "min_friction":
        tangential, _ = allocate(FEET, unloaded=0, method="min_tangential")
        assert mu_unloaded.max() < RequiredFriction(tangential.F_s[3:], normals[1:]).max() - 0.05


def test_an_unloaded_foot_outside_the_support_is_named(robot_model):
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 3, ())
    F_sm, A = MotionForces(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P)
    allocator = ContactForceAllocator(AllocatorConfig(), torque_limit=LARGE_LIMIT)
    with pytest.raises(ValueError, match=r"unloaded=3 is out of range; allowed: 0 to 2 \(the support feet\)"):
        allocator.AllocateInternalForces(_problem(F_sm, A, solution, normals, unloaded=3))


def test_load_weights_move_tangential_force_to_the_loaded_feet_and_lower_the_friction(robot_model):
    # Eq. (28)'s alpha_i from the normal forces (LoadWeights): (29) then minimizes the squared friction ratios.
    allocations, (M, h, J_s, qdd, solution, normals) = _static_allocations(
        robot_model, 3, ("min_tangential", "min_friction")
    )
    weighted = ContactForceAllocator(AllocatorConfig(foot_weighting="load"), torque_limit=LARGE_LIMIT).Allocate(
        M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals
    )
    fixed, optimal = allocations["min_tangential"].mu_required.max(), allocations["min_friction"].mu_required.max()
    residual = M @ qdd + h + J_s.T @ weighted.F_s
    residual[6:] -= weighted.tau
    np.testing.assert_allclose(residual, 0.0, atol=1e-8)
    assert optimal - 1e-3 <= weighted.mu_required.max() < fixed - 0.05
    # The weights: the mean normal force over each foot's own, with a floor of a tenth of the mean; an unloaded
    # foot keeps its weight and is left out of the mean.
    np.testing.assert_allclose(LoadWeights(np.array([50.0, 10.0, 0.0]), np.ones(3)), [0.4, 2.0, 10.0])
    np.testing.assert_allclose(LoadWeights(np.array([50.0, 10.0, 0.0]), np.full(3, 2.0), unloaded=2), [1.2, 6.0, 2.0])


def test_min_tangential_within_the_torque_limits_gives_up_friction_for_torque_and_nothing_else(robot_model):
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 3, ())
    common = dict(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)
    free = ContactForceAllocator(AllocatorConfig(), torque_limit=LARGE_LIMIT).Allocate(**common)
    peak = np.abs(free.tau).max()
    # The stem's three-foot stance asks more than StarlETH's joints give (19 N m, the drives' limit).
    limit = np.full(12, 19.0)
    assert peak > 21.0

    def limited(limit, **config):
        allocator = ContactForceAllocator(AllocatorConfig(limit_torques=True, **config), torque_limit=limit)
        return allocator.Allocate(**common)

    result = limited(limit)
    assert result.torque_limited and not result.fallback
    assert np.all(np.abs(result.tau) <= limit + 1e-5)
    residual = M @ qdd + h + J_s.T @ result.F_s
    residual[6:] -= result.tau
    np.testing.assert_allclose(residual, 0.0, atol=1e-6)
    # The friction it needs rises, but stays well below the flat-ground choice's.
    min_force = _static_allocations(robot_model, 3, ("min_force",), torque_limit=limit)[0]["min_force"]
    assert free.mu_required.max() < result.mu_required.max() < min_force.mu_required.max() - 0.05
    # Where no limit binds, the closed form is used unchanged ...
    result = limited(np.full(12, peak + 0.01))
    assert not result.torque_limited
    np.testing.assert_array_equal(result.tau, free.tau)
    # ... and just inside the limit the QP's forces are the closed form's: no jump where a limit starts to bind.
    result = limited(np.full(12, peak - 0.01))
    assert result.torque_limited
    np.testing.assert_allclose(result.F_s, free.F_s, atol=0.1)


def test_a_torque_limited_qp_whose_unconstrained_minimizer_meets_the_limits_is_not_handed_to_osqp(
    robot_model, monkeypatch
):
    # The QP weighs the total force a little where the closed form least-squares it, so its unconstrained
    # minimizer can meet a limit the closed form misses by a hair; OSQP would then find no active constraint
    # and print a note on stdout, whatever its verbosity.
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 3, ())
    common = dict(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)
    free = ContactForceAllocator(AllocatorConfig(), torque_limit=LARGE_LIMIT).Allocate(**common)
    limit = np.full(12, np.abs(free.tau).max() - 0.001)
    solves = []
    original = _TorqueLimitedTangentialProgram._solve
    monkeypatch.setattr(
        _TorqueLimitedTangentialProgram, "_solve", lambda self, *a, **k: solves.append(1) or original(self, *a, **k)
    )
    allocator = ContactForceAllocator(AllocatorConfig(limit_torques=True), torque_limit=limit)
    result = allocator.Allocate(**common)
    assert solves == [] and result.torque_limited and not result.fallback
    assert np.all(np.abs(result.tau) <= limit)
    np.testing.assert_allclose(result.F_s, free.F_s, atol=0.02)
    # A limit it misses too goes to OSQP.
    allocator = ContactForceAllocator(AllocatorConfig(limit_torques=True), torque_limit=limit - 0.01)
    result = allocator.Allocate(**common)
    assert solves == [1] and result.torque_limited


def test_a_minimizer_within_a_torque_bit_of_the_limits_is_taken_and_osqp_stays_quiet_when_it_runs(monkeypatch, capfd):
    # A stance captured from a perturbed StemWalk (robustness draw 40): the QP's unconstrained minimizer exceeds
    # one joint's limit by about 1e-4 N m. Handed to OSQP 1.0, the program came back with no active constraint,
    # and OSQP's polish printed a line on stdout despite verbose 0.
    case = dict(np.load(os.path.join(os.path.dirname(__file__), "..", "data", "osqp_no_active_set_stance.npz")))
    program = _TorqueLimitedTangentialProgram(num_internal=6, num_joints=12)
    tau_0, excess, status = program.solve(**case)
    assert status == "ok" and 0.0 < excess <= TORQUE_EXCESS_TOLERANCE
    assert capfd.readouterr().out == ""
    # Where OSQP does run on it (no tolerance), its note does not reach the process's standard output either,
    # and its solution is the same command to the drives: torques within one bit (TORQUE_EXCESS_TOLERANCE) of the
    # minimizer's, and within the limits to that bit.
    monkeypatch.setattr(contact_forces, "TORQUE_EXCESS_TOLERANCE", 0.0)
    print("before", flush=True)
    solved, solved_excess, status = program.solve(**case)
    print("after", flush=True)
    assert capfd.readouterr().out == "before\nafter\n"
    assert status == "ok" and solved_excess <= TORQUE_EXCESS_TOLERANCE
    assert np.abs(case["N_P"] @ (solved - tau_0)).max() <= TORQUE_EXCESS_TOLERANCE


def test_an_unloaded_foot_within_the_torque_limits_carries_nothing(robot_model):
    terrain, q, _ = _stem_stance(3)
    robot_model.SetState(q, np.zeros(18))
    M, h, qdd = robot_model.CalcMassMatrix(), robot_model.CalcGravityTerm(), np.zeros(18)
    J_s = robot_model.CalcSupportJacobian(FEET)
    solution = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
    F_sm, A = MotionForces(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P)
    normals = terrain.normals_at(robot_model.CalcFootPositions(FEET))
    limit = np.full(12, 19.0)
    allocator = ContactForceAllocator(AllocatorConfig(limit_torques=True, foot_weighting="load"), torque_limit=limit)
    result = allocator.AllocateInternalForces(_problem(F_sm, A, solution, normals, unloaded=0))
    assert result.torque_limited and not result.fallback
    np.testing.assert_allclose(result.F_s[:3], 0.0, atol=1e-5)
    assert np.all(np.abs(result.tau) <= limit + 1e-5)


def test_min_tangential_under_limits_no_distribution_meets_uses_the_least_excess_and_says_so(robot_model):
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 3, ())
    common = dict(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)
    free = ContactForceAllocator(AllocatorConfig(), torque_limit=LARGE_LIMIT).Allocate(**common)
    limit = np.full(12, 5.0)  # far below what holding the robot up takes
    allocator = ContactForceAllocator(AllocatorConfig(limit_torques=True), torque_limit=limit)
    result = allocator.Allocate(**common)
    assert not result.fallback and result.torque_limited and result.torque_infeasible
    excess = np.abs(result.tau).max() - 5.0
    assert result.solver_status == f"torque limits exceeded by {excess:.2f} N m at least"
    assert 0.0 < excess < np.abs(free.tau).max() - 5.0
    residual = M @ qdd + h + J_s.T @ result.F_s
    residual[6:] -= result.tau
    np.testing.assert_allclose(residual, 0.0, atol=1e-6)


def test_an_sqp_out_of_iterations_uses_a_feasible_iterate_or_falls_back_within_the_limits(robot_model):
    # Whatever iterate SNOPT stops at, the distribution used is valid: a feasible iterate that needs no more
    # friction than the (29) start, or (29) itself (within the torque limits if so configured).
    _, (M, h, J_s, qdd, solution, normals) = _static_allocations(robot_model, 3, ())
    common = dict(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)
    limit = np.full(12, 19.0)
    for limit_torques in (False, True):
        start = ContactForceAllocator(AllocatorConfig(limit_torques=limit_torques), torque_limit=limit)
        start = start.Allocate(**common)
        for iterations in (1, 2, 3, 5):
            config = AllocatorConfig(
                force_method="min_friction", max_iterations=iterations, limit_torques=limit_torques
            )
            result = ContactForceAllocator(config, torque_limit=limit).Allocate(**common)
            if result.fallback:
                assert result.solver_status == "SolutionResult.kIterationLimit"
                np.testing.assert_allclose(result.tau, start.tau, atol=1e-9)
            else:
                assert result.solver_status in ("ok", "iteration limit; a feasible iterate used")
                assert np.all(np.abs(result.tau) <= limit + 1e-5)
                assert result.mu_required.max() <= start.mu_required.max() + 1e-6
            residual = M @ qdd + h + J_s.T @ result.F_s
            residual[6:] -= result.tau
            np.testing.assert_allclose(residual, 0.0, atol=1e-6)


@pytest.mark.parametrize("num_feet, limit", [(4, LARGE_LIMIT), (3, LARGE_LIMIT), (3, np.full(12, 16.0))])
def test_the_cone_program_of_eq_31_finds_the_nonlinear_programs_optimum(robot_model, num_feet, limit):
    # (31) at a fixed mu_safety is convex with a strictly convex cost: Clarabel's interior point and SNOPT's SQP
    # reach the same optimum, to their tolerances (SNOPT's major optimality 1e-5 and feasibility 1e-6, relative,
    # on torques of tens of N m: a few 1e-4 N m), so 1e-3 N m.
    results = {
        solver: _static_allocations(
            robot_model,
            num_feet,
            ("min_torque",),
            torque_limit=limit,
            base_point="low_friction",
            mu_safety=0.6,
            solver=solver,
        )[0]["min_torque"]
        for solver in ("snopt", "clarabel")
    }
    for solver, result in results.items():
        assert not result.fallback and result.solver_status == "ok", solver
        assert result.mu_required.max() <= 0.6 + 1e-5, solver
        assert np.all(np.abs(result.tau) <= limit + 1e-5), solver
    np.testing.assert_allclose(results["clarabel"].tau, results["snopt"].tau, rtol=0, atol=1e-3)


def test_unilateral_min_tangential_presses_with_every_foot_it_can_and_changes_nothing_where_the_closed_form_does(
    robot_model, stand_positions
):
    # Standing, one foot on a face tilted 20 degrees: (29)'s closed form leaves that foot and its diagonal
    # partner unloaded (the level diagonal carries the weight with no tangential force at all); unilateral has
    # all four press with min_normal_force at least, for the same motion (Eq. 1). On three feet whose statics
    # leave one foot at zero (the CoG over the diagonal), lifting it would take kilonewtons of internal force:
    # the soft bound leaves it, and no force grows beyond the weight. On level ground, where the closed form
    # presses with every foot, it is used unchanged.
    robot_model.SetState(stand_positions, np.zeros(18))
    M, h, qdd = robot_model.CalcMassMatrix(), robot_model.CalcGravityTerm(), np.zeros(18)
    J_s = robot_model.CalcSupportJacobian(FEET)
    solution = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
    F_sm, A = MotionForces(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P)
    weight = -F_sm.reshape(4, 3)[:, 2].sum()
    level = np.tile([0.0, 0.0, 1.0], (4, 1))
    tilted = level.copy()
    tilted[0] = [np.sin(np.radians(20.0)), 0.0, np.cos(np.radians(20.0))]
    config = AllocatorConfig(unilateral=True)

    def allocate(normals, unloaded=None, **settings):
        allocator = ContactForceAllocator(AllocatorConfig(**settings), torque_limit=LARGE_LIMIT)
        result = allocator.AllocateInternalForces(_problem(F_sm, A, solution, normals, unloaded=unloaded))
        return result, -np.einsum("ij,ij->i", normals, result.F_s.reshape(4, 3))

    free, free_normal = allocate(tilted)
    assert free_normal[0] < 1e-6 and free_normal[3] < 1e-6
    result, normal = allocate(tilted, unilateral=True)
    assert result.normal_limited and not result.fallback
    assert np.all(normal >= config.min_normal_force - 1e-4)
    residual = M @ qdd + h + J_s.T @ result.F_s
    residual[6:] -= result.tau
    np.testing.assert_allclose(residual, 0.0, atol=1e-6)
    # Three feet (RF unloaded), LH left at zero by the statics: left there.
    three, three_normal = allocate(tilted, unloaded=1, unilateral=True)
    assert three_normal[2] < config.min_normal_force
    assert np.abs(three.F_s).max() < weight
    # Level ground, four feet: the closed form itself.
    plain, _ = allocate(level)
    level_result, level_normal = allocate(level, unilateral=True)
    assert np.all(level_normal > config.min_normal_force) and not level_result.normal_limited
    np.testing.assert_array_equal(level_result.tau, plain.tau)


def _least_friction_by_bisection(F_sm, A, frames, min_normal_force, tau_m, N_P, tau_limit, tolerance=1e-7):
    """(30)'s optimum, independently of the SQP: the least mu at which the cones |g_t,i| <= mu g_z,i, the normal
    forces' lower bound and the torque limits admit an internal force (a second-order cone feasibility problem
    for each mu, Clarabel), by bisection; (30) is quasi-convex, so this is its global optimum."""
    from pydrake.solvers import ClarabelSolver, MathematicalProgram

    c, r = len(frames), A.shape[1]
    C = -np.einsum("cji,cjk->cik", np.asarray(frames), A.reshape(c, 3, r))
    d = -np.einsum("cji,cj->ci", np.asarray(frames), F_sm.reshape(c, 3))

    def feasible(mu):
        prog = MathematicalProgram()
        tau_0 = prog.NewContinuousVariables(r)
        for C_i, d_i in zip(C, d, strict=True):
            prog.AddLorentzConeConstraint(np.vstack([mu * C_i[2], C_i[:2]]), np.r_[mu * d_i[2], d_i[:2]], tau_0)
            prog.AddLinearConstraint(C_i[2][None, :], [min_normal_force - d_i[2]], [np.inf], tau_0)
        prog.AddLinearConstraint(N_P, -tau_limit - tau_m, tau_limit - tau_m, tau_0)
        return ClarabelSolver().Solve(prog).is_success()

    low, high = 0.0, 10.0
    while high - low > tolerance:
        middle = 0.5 * (low + high)
        low, high = (low, middle) if feasible(middle) else (middle, high)
    return high


@pytest.mark.parametrize("num_feet", [3, 4])
def test_min_friction_finds_the_global_optimum_of_equation_30(robot_model, num_feet):
    # Moving stances on the stem (faces tilted by up to 40 degrees): the SQP (started by Lawson's iterations from
    # (29)) ends at the least friction ratio any internal force allows, found independently by bisection on mu
    # over the second-order cone feasibility problems. Within SNOPT's optimality tolerance (1e-5, relative).
    from hosc.forces.contact_forces import ContactFrames
    from hosc.forces.friction_start import LAWSON_ITERATIONS, lawson_start

    rng = np.random.default_rng(30 + num_feet)
    terrain, stance, feet = _stem_stance(num_feet)
    limit = np.full(12, 40.0)
    allocator = ContactForceAllocator(AllocatorConfig(force_method="min_friction"), torque_limit=limit)
    tangential = ContactForceAllocator(AllocatorConfig(force_method="min_tangential"), torque_limit=limit)
    checked = 0
    for _ in range(8):
        q = stance.copy()
        q[7:] += rng.uniform(-0.02, 0.02, 12)
        M, h, J_s, _, qdd, solution = _motion(robot_model, q, rng.normal(scale=0.1, size=18), feet, rng)
        normals = terrain.normals_at(robot_model.CalcFootPositions(feet))
        args = dict(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=normals)
        result = allocator.Allocate(**args)
        start = tangential.Allocate(**args)
        if result.fallback:
            continue  # no distribution presses with every foot: nothing to compare
        frames = ContactFrames(normals)
        optimum = _least_friction_by_bisection(result.F_sm, result.A, frames, 2.0, solution.tau_m, solution.N_P, limit)
        assert result.mu_required.max() == pytest.approx(optimum, abs=1e-4)
        assert np.all(np.abs(result.tau) <= limit + 1e-6)
        # Lawson's start needs no more friction than (29)'s (inf: not every foot presses with min_normal_force),
        # and (without binding torque limits) no less than the optimum.
        C = -np.einsum("cji,cjk->cik", frames, result.A.reshape(num_feet, 3, -1)).reshape(3 * num_feet, -1)
        d = -np.einsum("cji,cj->ci", frames, result.F_sm.reshape(num_feet, 3)).ravel()
        _, lawson_ratio = lawson_start(C, d, start.tau_0, 2.0, 0.1, LAWSON_ITERATIONS)
        g_start = (C @ start.tau_0 + d).reshape(num_feet, 3)
        start_ratio = start.mu_required.max() if g_start[:, 2].min() >= 2.0 else np.inf
        assert lawson_ratio <= start_ratio + 1e-12
        if np.all(np.abs(start.tau) < limit):
            assert lawson_ratio >= optimum - 1e-6
        checked += 1
    assert checked >= 6
