"""Closed loop: StarlETH stands on flat ground and on the tree stem under the baseline controller."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow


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
    metrics = simulation.Metrics(simulator.get_context())
    assert metrics["fell"] is False
    heights = simulation.state_log.FindLog(simulator.get_context()).data()[6]
    assert np.max(np.abs(heights - simulation.q0[6])) < 0.01
    assert metrics["foot_slip_max_m"] < 0.002
    assert metrics["roll_max_deg"] < 1.0 and metrics["pitch_max_deg"] < 1.0


def test_joint_pd_baseline_slips_off_the_stem_when_friction_is_far_too_low():
    # The baseline carries the weight with vertical forces, which need tan 40 deg = 0.84 on the flanks;
    # with friction 0.3 it must slip: this is what makes the passing stands above meaningful.
    simulation, simulator = _simulate("StemStand", 3.0, "{terrain: {friction: 0.3}, controller: {kind: joint_pd}}")
    metrics = simulation.Metrics(simulator.get_context())
    assert metrics["fell"] or metrics["foot_slip_max_m"] > 0.01
