"""What the controller, the planner and the estimator read (docs/signals.md): the page against the diagrams, and with
estimator: ekf nothing of the simulator's truth in the controller's update."""

import pathlib

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[2]
READERS = ("controller", "plan", "state_estimator", "sensors")
CONFIGURATIONS = [
    ("FlatWalk", "{}"),
    ("FlatWalk", "{estimator: ekf}"),
    ("FlatWalk", "{controller: {mode: torque}, actuators: ideal}"),
    ("Balance", "{}"),
    ("Balance", "{estimator: ekf}"),
    ("Stand", "{}"),
    ("Stand", "{estimator: ekf}"),
]


def _connections(diagram) -> dict[str, str]:
    """reader.input -> source.output for the readers' input ports."""
    connections = {}
    for (reader, i), (source, o) in diagram.connection_map().items():
        if reader.get_name() in READERS:
            port = f"{reader.get_name()}.{reader.get_input_port(i).get_name()}"
            connections[port] = f"{source.get_name()}.{source.get_output_port(o).get_name()}"
    return connections


@pytest.mark.parametrize("name, text", CONFIGURATIONS)
def test_the_signals_page_lists_every_input_of_the_controller_planner_and_estimator(name, text):
    scenario = load_scenario(scenario_name=name, scenario_text=text)
    simulation = MakeSimulation(scenario)
    rows = [line for line in (ROOT / "docs" / "signals.md").read_text().splitlines() if line.startswith("|")]
    connections = _connections(simulation.diagram)
    assert "controller.state" in connections
    for port, source in connections.items():
        assert any(f"`{port}`" in row and f"`{source}`" in row for row in rows), f"docs/signals.md: {port} <- {source}"
    if scenario.estimator == "ekf":
        # Only the sensor models read the station, and the controller the actuators' torque sensors.
        from_station = {port for port, source in connections.items() if source.startswith("station.")}
        assert {port for port in from_station if not port.startswith("sensors.")} <= {"controller.tau_measured"}


def _corrupt_the_truth(simulation, context) -> None:
    """Moves the plant's base half a metre up and away, turns it and sets its velocities: every foot leaves the
    ground, so the true state, contacts, contact forces and IMU signals all change; the joints (which the encoders
    and the actuators' torque sensors measure) stay."""
    plant = simulation.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    base = plant.GetBodyByName("base")
    pose = plant.EvalBodyPoseInWorld(plant_context, base)
    turned = RotationMatrix(RollPitchYaw(0.3, -0.2, 0.5)).multiply(pose.rotation())
    pose.set_rotation(turned)
    pose.set_translation(pose.translation() + np.array([0.3, -0.2, 0.5]))
    plant.SetFreeBodyPose(plant_context, base, pose)
    v = plant.GetVelocities(plant_context)
    v[:6] = [0.5, -0.4, 0.3, 0.2, 0.1, -0.3]
    plant.SetVelocities(plant_context, v)


def _controller_view(simulation, context):
    """The controller's inputs and the state its next update computes (less the update's own wall time)."""
    controller = simulation.controller
    controller_context = controller.GetMyContextFromRoot(context)
    inputs = {
        controller.get_input_port(i).get_name(): controller.get_input_port(i).Eval(controller_context).copy()
        for i in range(controller.num_input_ports())
    }
    update = controller.EvalUniquePeriodicDiscreteUpdate(controller_context)
    groups = [update.get_vector(k).CopyToVector() for k in range(update.num_groups())]
    fields = controller.tick.Diagnostics._fields
    diagnostics = groups[1]
    assert diagnostics.size == len(fields)
    for name in ("tick_us", "tick_inputs_us"):
        diagnostics[fields.index(name)] = 0.0
    return inputs, groups


def _walk_to(estimator: str, time: float):
    # The plant's output ports computed from its state, not sampled at its last step (Drake's default), so that the
    # corrupted state reaches the contact results and the switches at once.
    text = f"{{estimator: {estimator}, plant_config: {{use_sampled_output_ports: false}}}}"
    scenario = load_scenario(scenario_name="FlatWalk", scenario_text=text)
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(time)
    return simulation, simulator.get_mutable_context()


@pytest.mark.slow
@pytest.mark.parametrize("time", [2.0, 3.3])  # four feet down, shifting; a leg in swing
def test_on_the_estimate_corrupting_the_simulators_truth_changes_nothing_the_controller_computes(time):
    simulation, context = _walk_to("ekf", time)
    station_context = simulation.station.GetMyContextFromRoot(context)
    contact_before = simulation.station.GetOutputPort("foot_contact").Eval(station_context).copy()
    inputs, update = _controller_view(simulation, context)
    _corrupt_the_truth(simulation, context)
    # The corruption reaches what only the simulator should see ...
    assert np.any(simulation.station.GetOutputPort("foot_contact").Eval(station_context) != contact_before)
    assert not np.any(simulation.station.GetOutputPort("foot_contact").Eval(station_context))
    # ... and nothing the controller reads or computes.
    inputs_after, update_after = _controller_view(simulation, context)
    for name, value in inputs.items():
        np.testing.assert_array_equal(inputs_after[name], value, err_msg=name)
    for before, after in zip(update, update_after, strict=True):
        np.testing.assert_array_equal(after, before)


@pytest.mark.slow
def test_on_ground_truth_the_same_corruption_reaches_the_controller():
    # The idealized simulation passes the truth through: the leak test above sees a leak where there is one.
    simulation, context = _walk_to("ground_truth", 3.3)
    inputs, update = _controller_view(simulation, context)
    _corrupt_the_truth(simulation, context)
    inputs_after, update_after = _controller_view(simulation, context)
    assert not np.array_equal(inputs_after["state"], inputs["state"])
    assert not np.array_equal(inputs_after["foot_contact"], inputs["foot_contact"])
    assert not np.array_equal(update_after[0], update[0])  # tau
