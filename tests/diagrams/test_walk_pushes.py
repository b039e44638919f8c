"""The static walk pushed sideways: with the contact-constrained hierarchy FlatWalk keeps walking."""

import json

import pytest

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow


def test_flatwalk_with_hqp_walks_on_through_a_25_n_lateral_push_that_fells_the_cascade():
    # 25 N to the left for 0.2 s at 13.0 s (6/8 of the gait cycle after 10 s, hosc-experiment trot's
    # walk_push_*_left_6), then a whole gait cycle (4 s) more. With Algorithm 1 the walk falls at 15.5 s; the
    # hierarchy keeps every support foot pressing within its friction cone, and the walk goes on, its feet holding.
    from hosc.diagrams.simulation import MakeSimulation
    from hosc.experiments.trot import WALK_PUSH_DURATION, WALK_PUSH_FORCE
    from hosc.scenario import load_scenario

    push = {"force": [0.0, WALK_PUSH_FORCE, 0.0], "start": 13.0, "duration": WALK_PUSH_DURATION}
    text = json.dumps({"controller": {"formulation": "hqp"}, "push": push})
    simulation = MakeSimulation(load_scenario(scenario_name="FlatWalk", scenario_text=text))
    result = simulation.Run(duration=17.0, warm_up=False)
    assert result.error is None, result.error
    metrics = result.metrics
    assert metrics["fell"] is False and metrics["sim_time_s"] == pytest.approx(17.0)
    assert metrics["foot_slip_max_m"] < 0.01
    assert metrics["hqp_relaxed_ticks"] == 0
