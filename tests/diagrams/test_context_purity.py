"""A run is a function of its Context: the same diagram, run again or run twice at once, gives the same run."""

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator

from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario

DURATION = 3.0  # s: the settle phase and the first swing of FlatWalk
# Equal to rounding: every quantity a run changes is in the Context, so nothing but floating-point order could
# differ, and the same operations run in the same order.
TOLERANCE = 1e-12

pytestmark = pytest.mark.slow


def _build(text: str):
    return MakeSimulation(load_scenario(scenario_name="FlatWalk", scenario_text=text))


def _simulator(simulation, generator=None) -> Simulator:
    context = simulation.diagram.CreateDefaultContext()
    simulation.SetInitialState(context, generator)
    return Simulator(simulation.diagram, context)


def _final(simulation, simulator) -> tuple[np.ndarray, dict]:
    context = simulator.get_context()
    plant_context = simulation.plant.GetMyContextFromRoot(context)
    metrics = simulation.Metrics(context)
    # The tick's wall-clock costs are the figures that may differ from run to run.
    for key in ("controller_tick_median_us", "controller_tick_p99_us", "controller_tick_inputs_median_us"):
        metrics.pop(key, None)
    return simulation.plant.GetPositionsAndVelocities(plant_context), metrics


def _assert_same_run(first, second):
    np.testing.assert_allclose(first[0], second[0], rtol=0.0, atol=TOLERANCE)
    assert first[1].keys() == second[1].keys()
    for key, value in first[1].items():
        if value is None:  # a figure with nothing to count in so short a run (the gait's timing): None in both
            assert second[1][key] is None, key
            continue
        np.testing.assert_allclose(value, second[1][key], rtol=0.0, atol=TOLERANCE, err_msg=key)


CONFIGURATIONS = pytest.mark.parametrize(
    "text",
    [f"{{simulation_duration: {DURATION}}}", f"{{simulation_duration: {DURATION}, estimator: ekf}}"],
    ids=["ground_truth", "ekf"],
)


@CONFIGURATIONS
def test_a_diagram_run_again_from_a_fresh_context_matches_a_freshly_built_one(text):
    reused = _build(text)
    runs = []
    for _ in range(2):
        simulator = _simulator(reused)
        simulator.AdvanceTo(DURATION)
        runs.append(_final(reused, simulator))
    fresh = _build(text)
    simulator = _simulator(fresh)
    simulator.AdvanceTo(DURATION)
    reference = _final(fresh, simulator)
    _assert_same_run(runs[0], reference)
    _assert_same_run(runs[1], reference)
    # The walk got somewhere: the comparison is of a run, not of a robot at rest.
    assert reference[0][4] - fresh.q0[4] > 0.05


@CONFIGURATIONS
def test_two_contexts_of_one_diagram_advanced_alternately_match_each_run_alone(text):
    shared = _build(text)
    # The second run on another random stream, so that the two interleaved runs differ (with the EKF).
    simulators = [_simulator(shared), _simulator(shared, RandomGenerator(7))]
    # Steps of 1/8 s, a binary fraction: stopping at a time such as 0.30000000000000004 (np.arange's 0.3)
    # would split the simulator's steps differently from one AdvanceTo, whatever the Context holds.
    for k in range(1, round(DURATION / 0.125) + 1):
        for simulator in simulators:
            simulator.AdvanceTo(k * 0.125)
    interleaved = [_final(shared, simulator) for simulator in simulators]
    for generator, run in zip((None, RandomGenerator(7)), interleaved, strict=True):
        alone = _build(text)
        simulator = _simulator(alone, generator)
        simulator.AdvanceTo(DURATION)
        _assert_same_run(run, _final(alone, simulator))


def test_the_random_generator_seeds_the_sensor_noise():
    simulation = _build("{simulation_duration: 1.0, estimator: ekf}")

    def estimate(seed: int) -> np.ndarray:
        simulator = _simulator(simulation, RandomGenerator(seed))
        simulator.AdvanceTo(1.0)
        return simulation.estimate_log.FindLog(simulator.get_context()).data()

    first, again, other = estimate(1), estimate(1), estimate(2)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    # By default the stream is the scenario's random_seed.
    seeded = _build("{simulation_duration: 1.0, estimator: ekf, random_seed: 2}")
    simulator = _simulator(seeded)
    simulator.AdvanceTo(1.0)
    np.testing.assert_array_equal(seeded.estimate_log.FindLog(simulator.get_context()).data(), other)


def test_drakes_monte_carlo_simulation_runs_the_scenario_from_its_default_context():
    # MonteCarloSimulation seeds each sample's context itself (SetRandomContext) and never calls hosc: the
    # diagram's default state must already be the robot standing at rest, and a sample must be reproducible
    # from the generator it was drawn with.
    from pydrake.systems.analysis import MonteCarloSimulation, RandomSimulation

    simulation = _build("{simulation_duration: 0.5, estimator: ekf}")

    def make_simulator(generator):
        return Simulator(simulation.diagram)

    def estimated_height(system, context):
        return simulation.estimate_log.FindLog(context).data()[6, -1]

    results = MonteCarloSimulation(
        make_simulator=make_simulator,
        output=estimated_height,
        final_time=0.5,
        num_samples=2,
        generator=RandomGenerator(3),
    )
    assert len(results) == 2 and results[0].output != results[1].output
    for result in results:
        # Standing: the estimate's base height stays within a centimetre of the initial pose's.
        assert abs(result.output - simulation.q0[6]) < 0.01
        again = RandomSimulation(
            make_simulator=make_simulator,
            output=estimated_height,
            final_time=0.5,
            generator=result.generator_snapshot,
        )
        assert again == result.output
