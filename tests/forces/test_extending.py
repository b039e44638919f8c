"""docs/extending.md's force method of one's own, registered and run: it keeps the motion, its objective is at its
least, and a scenario can name it."""

import pathlib
import re

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

import hosc
from hosc.forces.contact_forces import AllocatorConfig, ContactForceAllocator, MotionForces
from hosc.forces.force_methods import FORCE_METHODS
from hosc.model.naming import FEET

DOCS = pathlib.Path(__file__).resolve().parents[2] / "docs" / "extending.md"


@pytest.fixture
def example():
    """The example's namespace, with its method registered for the test only."""
    block = next(b for b in re.findall(r"```python\n(.*?)```", DOCS.read_text(), flags=re.S) if "ForceMethod" in b)
    namespace = {}
    exec(compile(block.replace("simulation = hosc.MakeSimulation(scenario)", ""), str(DOCS), "exec"), namespace)
    yield namespace
    del FORCE_METHODS["min_weighted_force"]


def test_a_registered_force_method_keeps_the_motion_and_minimizes_its_objective(example, robot_model, stand_positions):
    rng = np.random.default_rng(4)
    alphas = np.array([1.0, 1.0, 4.0, 4.0])
    allocator = ContactForceAllocator(
        AllocatorConfig(force_method="min_weighted_force"), torque_limit=robot_model.effort_limit
    )
    robot_model.SetState(stand_positions, rng.normal(scale=0.1, size=18))
    M = robot_model.CalcMassMatrix()
    h = robot_model.CalcCoriolisTerm() + robot_model.CalcGravityTerm()
    J_s = robot_model.CalcSupportJacobian(list(FEET))
    from hosc.control.inverse_dynamics import SolveInverseDynamics

    qdd = np.linalg.lstsq(J_s, -robot_model.CalcSupportJdotV(list(FEET)), rcond=None)[0]
    solution = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
    result = allocator.Allocate(
        M=M,
        h=h,
        J_s=J_s,
        qdd=qdd,
        tau_m=solution.tau_m,
        N_P=solution.N_P,
        normals=np.tile([0, 0, 1.0], (4, 1)),
        alphas=alphas,
    )
    # Eq. (1) holds with the same acceleration: M qdd + h = S^T tau - J_s^T F_s.
    generalized = np.zeros(18)
    generalized[6:] = result.tau
    np.testing.assert_allclose(M @ qdd + h, generalized - J_s.T @ result.F_s, atol=1e-8)
    # Least sum alpha_i |F_i|^2 among the distributions F_sm + A tau_0: no internal force lowers it.
    F_sm, A = MotionForces(M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P)
    weights = np.repeat(alphas, 3)

    def objective(tau_0):
        F = F_sm + A @ tau_0
        return float(F @ (weights * F))

    best = objective(result.tau_0)
    for _ in range(50):
        assert objective(result.tau_0 + rng.normal(scale=0.5, size=len(result.tau_0))) >= best
    # The heavily weighted hind feet carry less than with equal weights (min_force).
    equal = ContactForceAllocator(AllocatorConfig(force_method="min_force"), torque_limit=robot_model.effort_limit)
    plain = equal.Allocate(
        M=M, h=h, J_s=J_s, qdd=qdd, tau_m=solution.tau_m, N_P=solution.N_P, normals=np.tile([0, 0, 1.0], (4, 1))
    )
    hind = slice(6, 12)
    assert np.linalg.norm(result.F_s[hind]) < np.linalg.norm(plain.F_s[hind])


@pytest.mark.slow
def test_balance_stands_with_a_force_method_of_ones_own(example):
    scenario = example["scenario"]
    simulation = hosc.MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(scenario.simulation_duration)
    metrics = simulation.Metrics(simulator.get_context())
    assert not metrics["fell"]


def test_an_unknown_force_method_is_named_with_the_registered_ones(example):
    with pytest.raises(ValueError) as error:
        hosc.load_scenario(scenario_name="Balance", scenario_text="{controller: {force_method: min_weight}}")
    assert "controller.force_method='min_weight'" in str(error.value)
    assert "min_weighted_force" in str(error.value)
