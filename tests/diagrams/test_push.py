"""A push on the base (the scenario's `push`): the plant feels it, and the controller holds the robot."""

import json

import pytest
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario

STANDING = {"simulation_duration": 1.2, "plan": {"circle_radius": 0.0, "lift_legs": []}}


def _pushed(force: float):
    """The base's lateral position and velocity at the end of a 0.2 s push of `force` N along y, and the mass."""
    text = json.dumps({**STANDING, "push": {"force": [0.0, force, 0.0], "start": 1.0, "duration": 0.2}})
    simulation = MakeSimulation(load_scenario(scenario_name="Balance", scenario_text=text))
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(1.2)
    plant = simulation.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    mass = sum(
        plant.get_body(index).get_mass(context)
        for index in plant.GetBodyIndices(plant.GetModelInstanceByName("starleth"))
    )
    return plant.GetPositions(context)[5], plant.GetVelocities(context)[4], mass


def test_a_push_moves_the_base_its_way_in_proportion_and_within_its_impulse():
    (y_0, _, _), (y_small, v_small, mass), (y_large, v_large, _) = (_pushed(f) for f in (0.0, 15.0, 40.0))
    assert y_0 == pytest.approx(0.0, abs=1e-6)
    # Along the push, by no more than its impulse gives a free body (the controller and the feet resist) ...
    assert 0.0 < v_small <= 15.0 * 0.2 / mass and 0.0 < v_large <= 40.0 * 0.2 / mass
    # ... and in proportion to it: small pushes stay in the controlled robot's linear range.
    assert y_large / y_small == pytest.approx(40.0 / 15.0, rel=0.05)


@pytest.mark.parametrize(
    "push, message",
    [
        (
            {"force": [0.0, 300.0, 0.0]},
            "push.force=[0.0, 300.0, 0.0] is out of range; allowed: |push.force| <= 200.0 N",
        ),
        ({"force": [1.0, 2.0]}, "push.force=[1.0, 2.0] must be (x, y, z) [N]"),
        ({"duration": -0.1}, "push.duration=-0.1 is out of range; allowed: 0.0 <= push.duration <= 10.0"),
    ],
)
def test_a_bad_push_is_rejected_naming_the_field(push, message):
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="FlatWalk", scenario_text=json.dumps({"push": push}))
    assert str(error.value) == message
