import numpy as np
import pytest

from hosc import LimitBlasThreads
from hosc.model.initial_state import MakeInitialPositions
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain
from hosc.scenario import load_scenario

# As in the apps: one BLAS thread, so that the simulations do not spin the other core.
LimitBlasThreads()


@pytest.fixture(scope="session")
def robot_model() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="session")
def stand_positions() -> np.ndarray:
    scenario = load_scenario(scenario_name="Stand")
    return MakeInitialPositions(scenario.initial_state, Terrain(scenario.terrain))


def random_state(rng: np.random.Generator, q_nominal: np.ndarray):
    """A random configuration near the nominal stance and a random velocity."""
    q = q_nominal.copy()
    q[:4] = rng.normal(size=4)
    q[:4] /= np.linalg.norm(q[:4])
    q[4:7] += rng.uniform(-0.3, 0.3, 3)
    q[7:] += rng.uniform(-0.4, 0.4, 12)
    v = rng.normal(scale=1.0, size=18)
    return q, v


def walk(name: str, text: str):
    """Simulate the scenario `name` with `text` merged over it, to the end of its plan and half a second more:
    (scenario, simulation, metrics)."""
    from hosc.diagrams.simulation import MakeSimulation

    scenario = load_scenario(scenario_name=name, scenario_text=text)
    simulation = MakeSimulation(scenario)
    result = simulation.Run(stop_after_plan=True, warm_up=False)
    assert result.error is None, result.error
    return scenario, simulation, result.metrics
