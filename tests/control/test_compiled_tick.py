"""The compiled tick against the reference tick (the executable specification), and the closed-form kinematics
against Drake's."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hosc import compiled_linalg
from hosc.control import hybrid_osc, kernels
from hosc.control.hybrid_osc import ControllerTick, TickMemory
from hosc.diagrams.simulation import MakeSimulation
from hosc.forces import contact_forces, force_kernels
from hosc.model.initial_state import MakeInitialPositions
from hosc.model.naming import FEET
from hosc.model.terrain import Terrain
from hosc.scenario import load_scenario


def _balance_scenario():
    return load_scenario(scenario_name="Balance")


# Both implementations compute the same quantities by the same algorithms in double precision; they differ in
# the order of floating-point operations and in the bases chosen for null spaces (results are invariant to
# them). Torques of up to a few hundred N m computed through products of 18 x 18 matrices agree to a few
# hundred ulps; 1e-9 N m leaves room for conditioning and is far below any torque sensor's resolution.
TORQUE_TOLERANCE = 1e-9


def _random_state(rng):
    q = np.zeros(19)
    quaternion = rng.normal(size=4)
    q[:4] = quaternion / np.linalg.norm(quaternion)
    q[4:7] = rng.normal(size=3)
    q[7:] = rng.normal(scale=0.8, size=12)
    return q, rng.normal(size=18)


def test_the_closed_form_foot_kinematics_agree_with_drake(robot_model):
    rng = np.random.default_rng(3)
    for _ in range(100):
        q, v = _random_state(rng)
        robot_model.SetState(q, v)
        positions, jacobians, jdot_v = np.empty((4, 3)), np.empty((4, 3, 18)), np.empty((4, 3))
        kernels.feet_kinematics_into(robot_model.q(), v, positions, jacobians, jdot_v)
        for i, foot in enumerate(FEET):
            np.testing.assert_allclose(positions[i], robot_model.CalcFootPosition(foot), rtol=0, atol=1e-12)
            np.testing.assert_allclose(jacobians[i], robot_model.CalcFootJacobian(foot), rtol=0, atol=1e-12)
            np.testing.assert_allclose(jdot_v[i], robot_model.CalcFootJdotV(foot), rtol=0, atol=1e-12)


def test_the_kernels_status_codes_are_the_diagnostics():
    assert kernels.STATUS_ALLOCATE not in hybrid_osc.STATUS_NAMES  # internal to the tick, never reported
    codes = (kernels.STATUS_OK, kernels.STATUS_NO_SUPPORT, kernels.STATUS_RANK_DEFICIENT, kernels.STATUS_NOT_FINITE)
    assert set(codes) == set(hybrid_osc.STATUS_NAMES)


def test_the_memory_vector_is_laid_out_from_its_declaration():
    memory = TickMemory(
        q_history=np.arange(36.0).reshape(3, 12),
        q_history_count=2,
        awaiting_contact=np.array([True, False, True, False]),
        late_time=np.array([0.1, 0.0, 0.2, 0.0]),
        allocator_normal_limited=7,
        torque_saturation_max=1.5,
    )
    x = memory.to_vector()
    assert x.shape == (kernels.MEMORY.size,)
    np.testing.assert_array_equal(x[kernels.MEM_Q_HISTORY : kernels.MEM_Q_HISTORY + 36], np.arange(36.0))
    assert x[kernels.MEM_NORMAL_LIMITED] == 7 and x[kernels.MEM_SATURATION_MAX] == 1.5
    np.testing.assert_array_equal(x[kernels.MEM_AWAITING : kernels.MEM_AWAITING + 4], [1, 0, 1, 0])
    back = TickMemory.from_vector(x)
    for field in dc.fields(TickMemory):
        np.testing.assert_array_equal(getattr(back, field.name), getattr(memory, field.name), err_msg=field.name)


@pytest.mark.parametrize("kind", ["flat", "stem", "slope", "steps", "rough"])
def test_the_kernels_terrain_normals_are_the_terrains(kind):
    from hosc.scenario import TerrainConfig

    terrain = Terrain(TerrainConfig(kind=kind, stem_radius=0.31))
    rng = np.random.default_rng(2)
    points = rng.normal(scale=0.2, size=(100, 3))
    # Over the boxes' edges and faces, above and inside them.
    points[:, 0] = rng.uniform(-0.5, 2.5, size=100)
    normals = np.empty((100, 3))
    for point, normal in zip(points, normals, strict=True):
        kernels.terrain_normal_into(hybrid_osc._KERNEL_TERRAINS[kind], terrain.kernel_parameters(), point, normal)
    np.testing.assert_allclose(normals, terrain.normals_at(points), rtol=0, atol=1e-12)
    for point, normal in zip(points, normals, strict=True):
        np.testing.assert_allclose(normal, terrain.closest_point(point)[1], rtol=0, atol=1e-12)


def test_the_guard_of_the_closed_form_checks_what_the_allocator_checks():
    # Three feet on flat ground under 200 N, one internal-force direction in N_P (rows 0-2 act).
    rng = np.random.default_rng(3)
    frames = np.repeat(np.eye(3)[None], 3, axis=0)
    F_sm = np.tile([0.0, 0.0, -60.0], 3)  # the feet push down: each ground reaction presses with 60 N
    A = rng.normal(size=(9, 1))
    N_P = np.zeros((12, 1))
    N_P[:3, 0] = [1.0, -0.5, 0.25]
    tau_m = np.full(12, 10.0)
    tau_0 = np.array([2.0])  # joint 0 at 12 N m
    limits = np.full(12, np.inf)

    def holds(tau_0=tau_0, limits=limits, min_normal=-np.inf, unloaded=(), N_P=N_P, tau_m=tau_m):
        unloaded = np.array(unloaded, dtype=np.int64)
        return force_kernels.closed_form_holds(F_sm, A, frames, tau_m, N_P, tau_0, unloaded, limits, min_normal)

    assert holds()
    # A torque limit binds only on the joints the internal forces act on (joint 5 at 10 N m is not one).
    assert not holds(limits=np.full(12, 11.9)) and holds(limits=np.r_[np.full(3, 12.1), np.full(9, 5.0)])
    # Every foot but the unloaded one presses with at least the least normal force.
    normals = -(F_sm + A @ tau_0).reshape(3, 3)[:, 2]
    weakest = int(np.argmin(normals))
    assert holds(min_normal=normals.min()) and not holds(min_normal=normals.min() + 1e-9)
    assert holds(min_normal=normals.min() + 1e-9, unloaded=[weakest]) == (
        np.delete(normals, weakest).min() >= normals.min() + 1e-9
    )
    # ... and every foot but the unloaded ones: with the two weakest unloaded, the strongest alone decides.
    two = list(np.argsort(normals)[:2])
    assert holds(min_normal=normals.max(), unloaded=two) and not holds(min_normal=normals.max() + 1e-9, unloaded=two)
    # A NaN fails the checks, as the allocator's comparisons do; without internal forces there is nothing to check.
    assert not holds(tau_0=np.array([np.nan]))
    assert holds(tau_0=np.zeros(0), N_P=np.zeros((12, 0)), tau_m=np.full(12, np.nan))


def test_the_jacobi_svd_is_an_svd_and_finds_the_null_space():
    rng = np.random.default_rng(0)
    for rows, cols, rank in ((8, 6, 5), (6, 3, 3), (12, 4, 2), (3, 3, 3)):
        B = rng.normal(size=(rows, rank)) @ rng.normal(size=(rank, cols))
        W, sigma, V = compiled_linalg.jacobi_svd(B)
        np.testing.assert_allclose(V.T @ V, np.eye(cols), atol=1e-13)
        np.testing.assert_allclose(W @ V.T, B, atol=1e-12)
        np.testing.assert_allclose(sigma, np.linalg.svd(B, compute_uv=False), atol=1e-12)
        x, Z, found = compiled_linalg.pinv_and_null_space(B, np.ones(rows), 1e-9)
        assert found == rank
        np.testing.assert_allclose(x, np.linalg.pinv(B) @ np.ones(rows), atol=1e-10)
        np.testing.assert_allclose(B @ Z, 0.0, atol=1e-12)


def test_the_qr_path_is_taken_only_where_it_equals_the_svd():
    # A wide matrix with a singular value just above and just below the rank tolerance.
    U, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    V, _ = np.linalg.qr(np.random.default_rng(2).normal(size=(6, 6)))
    for smallest, rank in ((1e-3, 3), (1e-8, 2)):
        A = U @ np.diag([2.0, 1.0, smallest]) @ V[:3]
        x, Z, found = compiled_linalg.pinv_and_null_space(A, np.ones(3), 1e-6)
        assert found == rank
        assert Z.shape == (6, 6 - rank)
        np.testing.assert_allclose(A @ Z, 0.0, atol=1e-7)


def _recorded_ticks(scenario_name: str, duration: float):
    """(reference tick, [(inputs, memory, outputs, next memory)]) of every tick of a run of the reference."""
    scenario = load_scenario(
        scenario_name=scenario_name,
        scenario_text=f"{{simulation_duration: {duration}, controller: {{implementation: reference}}}}",
    )
    simulation = MakeSimulation(scenario)
    reference = simulation.controller.tick
    original = reference.StepVectors
    recorded = []

    def recording(inputs, memory):
        # The controller steps with its memory as the vector in its context (copied here, as it changes).
        outputs, next_memory = original(inputs, memory)
        recorded.append((inputs, TickMemory.from_vector(memory), outputs, TickMemory.from_vector(next_memory)))
        return outputs, next_memory

    reference.StepVectors = recording
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(duration)
    return reference, recorded


def _sample(recorded, count: int):
    """Up to `count` ticks: every swing and support-change tick first, the rest spread over the run."""
    special = [
        k
        for k, (inputs, *_) in enumerate(recorded)
        if not np.all(inputs.planned_support > 0.5) or np.any(inputs.load_transition[6:8] > 0)
    ]
    step = max(1, len(special) // (count // 2))
    chosen = set(special[::step])
    rest = [k for k in range(len(recorded)) if k not in chosen]
    chosen |= set(rest[:: max(1, len(rest) // (count - len(chosen)))])
    return sorted(chosen)


@pytest.mark.slow
@pytest.mark.parametrize("scenario_name, duration", [("Balance", 6.0), ("FlatWalk", 6.0), ("StemWalk", 6.0)])
def test_the_compiled_tick_matches_the_reference_on_the_states_of_a_run(scenario_name, duration):
    reference, recorded = _recorded_ticks(scenario_name, duration)
    compiled = ControllerTick(
        model=reference._model,
        config=dc.replace(reference._config, implementation="compiled"),
        q_joint_nominal=reference._q_joint_nominal,
        terrain=reference._terrain,
    )
    assert compiled.compiled and not reference.compiled
    # StemWalk's torque-limited (29) is the compiled closed form where it keeps the limits and the allocator's QP
    # where it does not.
    ticks = _sample(recorded, 250)
    assert len(ticks) >= 200
    kinds = {"swing": 0, "transition": 0, "closed_form": 0, "limited": 0}
    allocations = []
    allocate = compiled._allocator.AllocateInternalForces
    compiled._allocator.AllocateInternalForces = lambda *args, **kwargs: (
        allocations.append(1) or allocate(*args, **kwargs)
    )
    # Wall-clock figures, the one part of the diagnostics that is not a function of the inputs.
    timings = [reference.Diagnostics._fields.index(name) for name in ("tick_us", "tick_inputs_us")]
    for k in ticks:
        inputs, memory, expected, expected_memory = recorded[k]
        allocations.clear()
        outputs, next_memory = compiled.Step(inputs, memory)
        kinds["swing"] += not np.all(inputs.planned_support > 0.5)
        kinds["transition"] += bool(np.any(inputs.load_transition[6:8] > 0))
        limited = next_memory.allocator_torque_limited > memory.allocator_torque_limited
        kinds["limited"] += limited
        kinds["closed_form"] += not limited
        # The allocator runs only on the ticks whose closed form misses a limit.
        assert bool(allocations) == limited, f"tick {k}"
        np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=TORQUE_TOLERANCE, err_msg=f"tick {k}")
        d, d_expected = outputs.diagnostics.copy(), expected.diagnostics.copy()
        d[timings] = d_expected[timings] = 0.0
        # Forces (up to ~300 N) and accelerations (up to ~1e3 rad/s^2) come out of the same products as the
        # torques: the same relative precision, 1e-8 in their units.
        np.testing.assert_allclose(d, d_expected, rtol=0, atol=1e-8, err_msg=f"tick {k}")
        for name in ("q_desired", "v_desired", "joint_mode"):
            value, value_expected = getattr(outputs, name), getattr(expected, name)
            assert (value is None) == (value_expected is None)
            if value is not None:
                np.testing.assert_allclose(value, value_expected, rtol=0, atol=1e-9, err_msg=f"{name}, tick {k}")
        np.testing.assert_allclose(next_memory.to_vector(), expected_memory.to_vector(), rtol=0, atol=1e-8)
    if scenario_name != "Balance":
        assert kinds["swing"] >= 50 and kinds["transition"] >= 20, kinds
    if scenario_name == "StemWalk":
        # Both of the torque-limited (29)'s ways: the closed form and, where it misses a limit, the QP.
        assert kinds["closed_form"] >= 50 and kinds["limited"] >= 20, kinds


@pytest.mark.slow
def test_the_unilateral_closed_form_is_the_references_where_every_foot_presses_enough():
    # RoughWalk's (29) is unilateral (every pressing foot at least 20 N) and within the torque limits: where the
    # closed form and Eq. (33)'s three-leg distributions keep both, the compiled tick takes them without the
    # allocator, to rounding; elsewhere both implementations solve the QP (Clarabel's, with N_P in another
    # basis): the same optimum to the solver's tolerance, as in the force programs' test below.
    reference, recorded = _recorded_ticks("RoughWalk", 5.0)
    compiled = ControllerTick(
        model=reference._model,
        config=dc.replace(reference._config, implementation="compiled"),
        q_joint_nominal=reference._q_joint_nominal,
        terrain=reference._terrain,
    )
    assert compiled._config.unilateral
    allocations = []
    allocate = compiled._allocator.AllocateInternalForces
    compiled._allocator.AllocateInternalForces = lambda *args, **kwargs: (
        allocations.append(1) or allocate(*args, **kwargs)
    )
    timings = [reference.Diagnostics._fields.index(name) for name in ("tick_us", "tick_inputs_us")]
    kinds = {"closed_form": 0, "qp": 0}
    for k in _sample(recorded, 200):
        inputs, memory, expected, expected_memory = recorded[k]
        allocations.clear()
        outputs, next_memory = compiled.Step(inputs, memory)
        limited = (
            next_memory.allocator_normal_limited + next_memory.allocator_torque_limited
            > memory.allocator_normal_limited + memory.allocator_torque_limited
        )
        assert bool(allocations) == limited, f"tick {k}"
        if limited:
            kinds["qp"] += 1
            np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=1e-2, err_msg=f"tick {k}")
            continue
        kinds["closed_form"] += 1
        np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=TORQUE_TOLERANCE, err_msg=f"tick {k}")
        d, d_expected = outputs.diagnostics.copy(), expected.diagnostics.copy()
        d[timings] = d_expected[timings] = 0.0
        np.testing.assert_allclose(d, d_expected, rtol=0, atol=1e-8, err_msg=f"tick {k}")
        np.testing.assert_allclose(next_memory.to_vector(), expected_memory.to_vector(), rtol=0, atol=1e-8)
    assert kinds["closed_form"] >= 50 and kinds["qp"] >= 10, kinds


# Configurations the scenarios do not run by default, each replayed on the same recorded states through both
# implementations: every swing-leg compensation, projection and closed-form force method, the weighted
# pseudo-inverse, flat normals, abrupt support changes, load weights, the torque-limited (29) and a program.
VARIANTS = [
    dict(compensation="none"),
    dict(compensation="measured"),
    dict(compensation="estimated"),
    dict(projection="osc"),
    dict(projection="direct"),
    dict(torque_weight=[1.0, 2.0, 3.0]),
    dict(normals="flat"),
    dict(support_change="abrupt"),
    dict(force_method="none"),
    dict(force_method="min_force"),
    dict(foot_weighting="load"),
    dict(mode="torque"),
]


def _both_implementations(recorded_reference, variant) -> dict:
    """The recorded run's tick with `variant` applied to its configuration, in both implementations."""
    config = dc.replace(recorded_reference._config, **variant)
    return {
        implementation: ControllerTick(
            model=recorded_reference._model,
            config=dc.replace(config, implementation=implementation),
            q_joint_nominal=recorded_reference._q_joint_nominal,
            terrain=recorded_reference._terrain,
        )
        for implementation in ("reference", "compiled")
    }


@pytest.fixture(scope="module")
def flatwalk_ticks():
    return _recorded_ticks("FlatWalk", 4.0)


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: ",".join(f"{k}={v[k]}" for k in v))
def test_the_compiled_tick_matches_the_reference_in_every_configuration(flatwalk_ticks, variant):
    recorded_reference, recorded = flatwalk_ticks
    ticks = _both_implementations(recorded_reference, variant)
    timings = [ticks["reference"].Diagnostics._fields.index(name) for name in ("tick_us", "tick_inputs_us")]
    for k in _sample(recorded, 60):
        inputs, memory, *_ = recorded[k]
        expected, expected_memory = ticks["reference"].Step(inputs, memory)
        outputs, next_memory = ticks["compiled"].Step(inputs, memory)
        np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=TORQUE_TOLERANCE, err_msg=f"tick {k}")
        d, d_expected = outputs.diagnostics.copy(), expected.diagnostics.copy()
        d[timings] = d_expected[timings] = 0.0
        np.testing.assert_allclose(d, d_expected, rtol=0, atol=1e-8, err_msg=f"tick {k}")
        np.testing.assert_allclose(next_memory.to_vector(), expected_memory.to_vector(), rtol=0, atol=1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("variant", [dict(force_method="min_torque", solver="clarabel"), dict(limit_torques=True)])
def test_the_compiled_tick_matches_the_reference_through_the_force_programs(flatwalk_ticks, variant):
    # The programs see N_P in another orthonormal basis: the same convex program, so the same optimum to the
    # solvers' tolerances (OSQP's and Clarabel's 1e-5 to 1e-8 relative), not to rounding.
    recorded_reference, recorded = flatwalk_ticks
    ticks = _both_implementations(recorded_reference, variant)
    for k in _sample(recorded, 40):
        inputs, memory, *_ = recorded[k]
        expected, _ = ticks["reference"].Step(inputs, memory)
        outputs, _ = ticks["compiled"].Step(inputs, memory)
        np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=1e-2, err_msg=f"tick {k}")


def test_a_task_given_by_python_reports_its_error_even_without_rows(robot_model):
    from hosc.control.tasks import MakeTasks, SwingFootTask, Task, TaskTerms

    class Nothing(Task):
        def Evaluate(self, state):
            return TaskTerms(np.zeros((0, 18)), np.zeros(0), np.zeros(0), 0.25)

    scenario = _balance_scenario()
    terrain = Terrain(scenario.terrain)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    tasks = MakeTasks(scenario.controller.tasks, q0[7:])
    tasks.append(Nothing("nothing"))
    assert isinstance(tasks[2], SwingFootTask)
    results = {}
    for implementation in ("reference", "compiled"):
        tick = ControllerTick(
            model=robot_model,
            config=dc.replace(scenario.controller, implementation=implementation),
            q_joint_nominal=q0[7:],
            terrain=terrain,
            tasks=tasks,
        )
        base = np.concatenate([q0[4:7], np.zeros(6), [1.0, 0.0, 0.0, 0.0], np.zeros(6)])
        _, d = tick.CalcTorques(q0, np.zeros(18), np.ones(4), base, np.zeros(36))
        results[implementation] = d[tick.Diagnostics._fields.index("nothing_error")]
    assert results == {"reference": 0.25, "compiled": 0.25}


@pytest.mark.parametrize("variant", [{}, dict(force_method="min_force"), dict(projection="direct")])
def test_the_compiled_tick_matches_the_reference_on_sampled_stances(robot_model, variant):
    # The fast counterpart of the run-based comparisons: Balance's standing and three-foot stances with joint
    # offsets and random velocities (hosc-bench's states), in torque mode.
    from hosc.apps.bench import _states

    scenario = _balance_scenario()
    terrain = Terrain(scenario.terrain)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    config = dc.replace(scenario.controller, **variant)
    ticks = [
        ControllerTick(
            model=robot_model,
            config=dc.replace(config, implementation=implementation),
            q_joint_nominal=q0[7:],
            terrain=terrain,
        )
        for implementation in ("reference", "compiled")
    ]
    timings = [ticks[0].Diagnostics._fields.index(name) for name in ("tick_us", "tick_inputs_us")]
    for state in _states(scenario, terrain, robot_model, 40, np.random.default_rng(5)):
        (tau, d), (tau_compiled, d_compiled) = (tick.CalcTorques(*state) for tick in ticks)
        np.testing.assert_allclose(tau_compiled, tau, rtol=0, atol=TORQUE_TOLERANCE)
        d[timings] = d_compiled[timings] = 0.0
        np.testing.assert_allclose(d_compiled, d, rtol=0, atol=1e-8)


def test_the_benchs_sampled_stances_can_be_carried(robot_model):
    # hosc-bench times the force programs on these states: each must be a stance whose forces exist (no foot
    # pulling), so that the figures are of solves, not of infeasibility detection. On three feet the CoG must be
    # over the support triangle.
    from hosc.apps.bench import _states

    scenario = _balance_scenario()
    terrain = Terrain(scenario.terrain)
    for q, v, support, *_ in _states(scenario, terrain, robot_model, 20, np.random.default_rng(1)):
        robot_model.SetState(q, v)
        feet = [FEET[i] for i in range(4) if support[i] > 0.5]
        feet_at = robot_model.CalcFootPositions(feet)
        ratio = contact_forces.StaticTangentialFriction(
            feet_at, terrain.normals_at(feet_at), robot_model.CalcCenterOfMass()[:2]
        )
        assert np.isfinite(ratio).all(), (support, ratio)


@pytest.mark.parametrize("weighting", ["fixed", "load"])
def test_the_compiled_tick_starts_the_friction_program_from_the_closed_form_29(robot_model, weighting):
    # The start the compiled tick hands to SNOPT is (29) for this tick's F_sm, A and feet, as the allocator would
    # compute it: a wrong start would still converge on most stances, so it is checked here directly.
    from hosc.apps.bench import _states

    scenario = _balance_scenario()
    terrain = Terrain(scenario.terrain)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    config = dc.replace(scenario.controller, force_method="min_friction", solver="snopt", foot_weighting=weighting)
    tick = ControllerTick(model=robot_model, config=config, q_joint_nominal=q0[7:], terrain=terrain)
    compared = 0
    for state in _states(scenario, terrain, robot_model, 10, np.random.default_rng(2)):
        tick.CalcTorques(*state)
        motion = tick._motion
        rows, r = int(motion[kernels.MOTION_ROWS]), int(tick._out[kernels.OUT_INTERNAL_DIM])
        F_sm = motion[kernels.MOTION_F_SM : kernels.MOTION_F_SM + rows]
        A = motion[kernels.MOTION_A : kernels.MOTION_A + 12 * rows].reshape(rows, 12)[:, :r]
        feet = np.flatnonzero(state[2] > 0.5)
        frames = contact_forces.ContactFrames(np.tile([0.0, 0.0, 1.0], (len(feet), 1)))
        expected, _ = contact_forces._weighted_min_tangential(F_sm, A, frames, np.ones(len(feet)), None, weighting)
        start = motion[kernels.MOTION_TANGENTIAL_TAU_0 : kernels.MOTION_TANGENTIAL_TAU_0 + r]
        np.testing.assert_allclose(start, expected, rtol=0, atol=1e-9)
        compared += 1
    assert compared == 10


def _assert_same_tick(outputs, next_memory, expected, expected_memory, timings, label):
    np.testing.assert_allclose(outputs.tau, expected.tau, rtol=0, atol=TORQUE_TOLERANCE, err_msg=label)
    d, d_expected = outputs.diagnostics.copy(), expected.diagnostics.copy()
    d[timings] = d_expected[timings] = 0.0
    np.testing.assert_allclose(d, d_expected, rtol=0, atol=1e-8, err_msg=label)
    for name in ("q_desired", "v_desired", "joint_mode"):
        value, value_expected = getattr(outputs, name), getattr(expected, name)
        assert (value is None) == (value_expected is None), (name, label)
        if value is not None:
            np.testing.assert_allclose(value, value_expected, rtol=0, atol=1e-9, err_msg=f"{name}, {label}")
    np.testing.assert_allclose(next_memory.to_vector(), expected_memory.to_vector(), rtol=0, atol=1e-8, err_msg=label)


@pytest.fixture(scope="module")
def stemwalk_ticks():
    return _recorded_ticks("StemWalk", 4.0)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["FlatWalk", "StemWalk"])
def test_a_late_foot_searches_for_the_ground_alike_in_both_implementations(flatwalk_ticks, stemwalk_ticks, scenario):
    # A foot the plan puts back in support that has not touched down reaches down along the terrain's normal,
    # further the longer it is late: a touchdown replayed with that foot's contact switch open for 12 ticks.
    recorded_reference, recorded = flatwalk_ticks if scenario == "FlatWalk" else stemwalk_ticks
    ticks = _both_implementations(recorded_reference, dict(limit_torques=False))
    timings = [ticks["reference"].Diagnostics._fields.index(name) for name in ("tick_us", "tick_inputs_us")]
    touchdowns = [
        k
        for k in range(1, len(recorded))
        if np.any((recorded[k][0].planned_support > 0.5) & (recorded[k - 1][0].planned_support < 0.5))
    ]
    assert len(touchdowns) >= 2
    late = 0
    for k in touchdowns[:2]:
        leg = int(
            np.flatnonzero((recorded[k][0].planned_support > 0.5) & (recorded[k - 1][0].planned_support < 0.5))[0]
        )
        memory = {name: recorded[k][1] for name in ticks}
        for j in range(k, k + 12):
            contact = np.ones(4)
            contact[leg] = 0.0
            inputs = dc.replace(recorded[j][0], foot_contact=contact)
            (expected, expected_memory), (outputs, next_memory) = (
                ticks[name].Step(inputs, memory[name]) for name in ("reference", "compiled")
            )
            _assert_same_tick(outputs, next_memory, expected, expected_memory, timings, f"tick {j}")
            late += bool(next_memory.awaiting_contact[leg])
            memory = {"reference": expected_memory, "compiled": next_memory}
    assert late == 24


def test_a_tick_reads_the_contact_switches_only_where_it_says_it_needs_them(flatwalk_ticks):
    recorded_reference, recorded = flatwalk_ticks
    tick = ControllerTick(
        model=recorded_reference._model,
        config=dc.replace(recorded_reference._config, implementation="compiled"),
        q_joint_nominal=recorded_reference._q_joint_nominal,
        terrain=recorded_reference._terrain,
    )
    timings = [tick.Diagnostics._fields.index(name) for name in ("tick_us", "tick_inputs_us")]
    needed = differed = 0
    for k in _sample(recorded, 200):
        inputs, memory, *_ = recorded[k]
        if tick.NeedsFootContact(inputs.planned_support, memory.to_vector()):
            needed += 1
            # Where it needs them, they matter at least somewhere: a swing foot's compensation, a touchdown.
            on, off = (tick.Step(dc.replace(inputs, foot_contact=np.full(4, value)), memory) for value in (1.0, 0.0))
            differed += not np.allclose(on[0].tau, off[0].tau)
            continue
        expected = tick.Step(dc.replace(inputs, foot_contact=None), memory)
        outputs = tick.Step(dc.replace(inputs, foot_contact=np.zeros(4)), memory)
        _assert_same_tick(*outputs, *expected, timings, f"tick {k}")
    assert needed >= 50 and differed >= 20 and needed < 200, (needed, differed)
