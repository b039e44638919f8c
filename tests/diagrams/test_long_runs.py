"""A long run keeps a window of its logs and the metrics' figures of the rest (Simulation.Run's log_window)."""

import math

import pytest

from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow

# What depends on the machine, not on the run.
WALL_CLOCK = ("wall_time_s", "realtime_factor", "controller_tick")


def _run(log_window):
    # A walk on the state estimate, so that every figure of the metrics is gathered: the walk's, the swing legs'
    # accelerations and the estimator's.
    scenario = load_scenario(scenario_name="FlatWalk", scenario_text="{estimator: ekf, simulation_duration: 9.0}")
    simulation = MakeSimulation(scenario)
    return simulation, simulation.Run(log_window=log_window)


def test_a_run_taken_in_pieces_has_the_metrics_of_the_whole_and_keeps_only_its_last_piece_of_logs():
    _, whole = _run(None)
    simulation, pieces = _run(2.0)
    assert whole.error is None and pieces.error is None
    # Eight swings and the estimator's figures: pieces of 2 s cut through swings, shifts and touchdowns.
    assert whole.metrics["steps"] >= 8 and "est_velocity_rmse_mps" in whole.metrics
    assert set(pieces.metrics) == set(whole.metrics)
    for name, value in whole.metrics.items():
        if name.startswith(WALL_CLOCK):
            continue
        if isinstance(value, float) and math.isfinite(value):
            # Each figure is reduced from the same per-sample values; only the heading's unwrapping is continued
            # from piece to piece, a few ulps of a radian.
            assert pieces.metrics[name] == pytest.approx(value, rel=1e-12, abs=1e-15), name
        else:
            assert pieces.metrics[name] == value, name
    # The logs hold the last piece only: between one and two windows (2 to 4 s) of the 9 s run.
    times = simulation.state_log.FindLog(pieces.context).sample_times()
    assert 2.0 <= times[-1] - times[0] <= 4.0 + 1e-9
    assert times[-1] == pytest.approx(9.0)
    diagnostics = simulation.diagnostics_log.FindLog(pieces.context).sample_times()
    assert diagnostics[0] >= times[0]
