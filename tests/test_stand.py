"""Closed loop: StarlETH stands on flat ground and on the tree stem under the baseline controller."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario


def _simulate(name: str, duration: float, text: str = "{}"):
    scenario = load_scenario(scenario_name=name, scenario_text=text)
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(duration)
    return simulation, simulator


@pytest.mark.parametrize("name", ["Stand", "StemStand"])
def test_robot_stands_for_three_seconds_without_sinking_or_slipping(name):
    simulation, simulator = _simulate(name, 3.0)
    assert simulator.get_context().get_time() == pytest.approx(3.0)
    metrics = simulation.monitor.metrics()
    assert metrics["fell"] is False
    heights = simulation.state_log.FindLog(simulator.get_context()).data()[6]
    assert np.max(np.abs(heights - simulation.q0[6])) < 0.01
    assert metrics["foot_slip_max_m"] < 0.002
    assert metrics["roll_max_deg"] < 1.0 and metrics["pitch_max_deg"] < 1.0


def test_stem_stand_slips_off_when_friction_is_far_too_low():
    # The same stand on a stem with friction 0.3 (tan 40 deg = 0.84 is needed by vertical forces)
    # must fail: this is what makes the passing stand above meaningful.
    simulation, simulator = _simulate("StemStand", 3.0, "{terrain: {friction: 0.3}}")
    metrics = simulation.monitor.metrics()
    assert metrics["fell"] or metrics["foot_slip_max_m"] > 0.01
