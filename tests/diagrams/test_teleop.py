"""Driving a walk: the Meshcat sliders feed the planner's velocity_command port."""

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.diagrams.visualization import VELOCITY_SLIDERS
from hosc.scenario import load_scenario


def test_the_meshcat_sliders_drive_the_planners_velocity_command():
    meshcat = Meshcat()
    simulation = MakeSimulation(load_scenario(scenario_name="Teleop"), meshcat=meshcat, teleop=True)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    plan = simulation.plan
    port = plan.GetInputPort("velocity_command")
    # Before the sliders move: the scenario's command (stepping in place).
    simulator.AdvanceTo(0.01)
    np.testing.assert_array_equal(port.Eval(plan.GetMyContextFromRoot(simulator.get_context())), [0.0, 0.0, 0.0])
    command = [0.04, -0.01, 0.05]
    for (name, unit), value in zip(VELOCITY_SLIDERS, command, strict=True):
        meshcat.SetSliderValue(f"{name} [{unit}]", value)
    # Sampled at the sliders' period (0.05 s): held until then, taken after.
    simulator.AdvanceTo(0.04)
    np.testing.assert_array_equal(port.Eval(plan.GetMyContextFromRoot(simulator.get_context())), [0.0, 0.0, 0.0])
    simulator.AdvanceTo(0.06)
    # On the sliders' grid (SLIDER_STEP from each minimum), to its float arithmetic.
    np.testing.assert_allclose(port.Eval(plan.GetMyContextFromRoot(simulator.get_context())), command, atol=1e-9)


def test_without_teleop_a_walk_takes_its_command_from_the_diagrams_input_port():
    simulation = MakeSimulation(load_scenario(scenario_name="FlatWalk"))
    context = simulation.diagram.CreateDefaultContext()
    plan_context = simulation.plan.GetMyContextFromRoot(context)
    assert not simulation.plan.GetInputPort("velocity_command").HasValue(plan_context)
    simulation.diagram.GetInputPort("velocity_command").FixValue(context, [0.02, 0.0, 0.0])
    np.testing.assert_array_equal(simulation.plan.GetInputPort("velocity_command").Eval(plan_context), [0.02, 0, 0])
