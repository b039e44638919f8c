"""FlatWalk through the CAN path against the direct station: the whole 2 m walk, once each way."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow


def _walk(text: str):
    scenario = load_scenario(scenario_name="FlatWalk", scenario_text=text)
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(min(scenario.simulation_duration, simulation.plan.duration() + 0.5))
    context = simulator.get_context()
    log = simulation.state_log.FindLog(context)
    metrics = simulation.Metrics(context)
    if scenario.hardware != "sim":
        metrics.update(simulation.sea.Metrics(simulation.sea.GetMyContextFromRoot(context)))
        simulation.sea.Close()
    return log.sample_times().copy(), log.data()[4:7].copy(), metrics


def test_flat_walk_over_virtual_can_follows_the_direct_station_within_a_centimetre_over_2_m():
    # The whole walk both ways: about 35 s of wall time directly and 56 s over CAN on a 2-core machine. The
    # base part of the station's state is ground truth either way; over CAN the controller sees the joints as
    # the drives' JointState frames report them (1.5-2 ms old, quantized), and the drives get its commands
    # quantized to the frames' resolution.
    # Both with the open-loop plan: re-anchoring it at each touchdown (gait.anchor_to_feet) would turn the
    # paths' sub-millimetre touchdown differences into diverging plans, and this compares the paths.
    t_direct, base_direct, direct = _walk("{gait: {anchor_to_feet: false}}")
    t_can, base_can, over_can = _walk("{hardware: can_virtual, gait: {anchor_to_feet: false}}")
    assert direct["fell"] is False and over_can["fell"] is False
    assert direct["distance_m"] > 1.9 and over_can["distance_m"] > 1.9
    n = min(len(t_direct), len(t_can))
    np.testing.assert_array_equal(t_direct[:n], t_can[:n])
    difference = np.linalg.norm(base_can[:, :n] - base_direct[:, :n], axis=0)
    assert difference.max() < 0.01
    assert over_can["can_bus_load_max"] <= 0.5
    assert over_can["can_frames_lost"] == 0 and over_can["can_frames_rejected"] == 0
    assert over_can["can_safe_mode"] == "normal"
