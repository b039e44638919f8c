import numpy as np
import pytest
from hypothesis import settings

from hosc import LimitBlasThreads
from hosc.model.initial_state import MakeInitialPositions
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain
from hosc.scenario import load_scenario

# As in the apps: one BLAS thread, so that the simulations do not spin the other core.
LimitBlasThreads()

# The fuzzing tests try the same inputs on every run (derandomized, no example database), each test its own fixed
# number of examples, without a time limit per example (the first ones load Drake's and hosc's modules).
settings.register_profile("hosc", derandomize=True, database=None, deadline=None, print_blob=False)
settings.load_profile("hosc")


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


def recorded_ticks(scenario_name: str):
    """The controller ticks recorded from a walk (tests/data/tick_states_<scenario>.npz, tools/record_tick_states.py):
    ([TickInputs], [memory vectors])."""
    import pathlib

    from hosc.control.hybrid_osc import TickInputs

    data = np.load(pathlib.Path(__file__).resolve().parent / "data" / f"tick_states_{scenario_name}.npz")
    assert str(data["scenario_name"]) == scenario_name
    inputs = [
        TickInputs(
            q=data["q"][k],
            v=data["v"][k],
            planned_support=data["planned_support"][k],
            base_references=data["base_references"][k],
            swing_foot_references=data["swing_foot_references"][k],
            load_transition=data["load_transition"][k],
            tau_measured=data["tau_measured"][k],
            foot_contact=data["foot_contact"][k] if data["foot_contact_read"][k] else None,
        )
        for k in range(len(data["q"]))
    ]
    return inputs, list(data["memory"])
