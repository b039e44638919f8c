"""Driving a walk: the Meshcat sliders feed the planner's velocity_command port."""

import numpy as np
import pytest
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


@pytest.mark.slow
def test_the_sliders_drive_a_trot_and_the_walked_speed_follows_them():
    # TrotTeleop trots in place until a slider moves; then its commanded speed ramps to the slider's and the base
    # follows: over the last 1.6 s (two cycles at that speed) its mean velocity is the slider's within 0.05 m/s.
    meshcat = Meshcat()
    simulation = MakeSimulation(load_scenario(scenario_name="TrotTeleop"), meshcat=meshcat, teleop=True)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(2.0)
    meshcat.SetSliderValue(f"{VELOCITY_SLIDERS[0][0]} [{VELOCITY_SLIDERS[0][1]}]", 0.3)
    simulator.AdvanceTo(5.0)
    plan_context = simulation.plan.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_allclose(
        simulation.plan.GetInputPort("velocity_command").Eval(plan_context), [0.3, 0, 0], atol=1e-9
    )
    log = simulation.state_log.FindLog(simulator.get_context())
    times, x = log.sample_times(), log.data()[4]
    window = times >= times[-1] - 2 * simulation.plan.trot_config.cycle_at(0.3)
    mean = (x[window][-1] - x[window][0]) / (times[window][-1] - times[window][0])
    assert mean == pytest.approx(0.3, abs=0.05)
    assert not simulation.Metrics(simulator.get_context())["fell"]
