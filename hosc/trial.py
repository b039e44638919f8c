"""One simulation run as a pure function of scenario text, for experiments and sweeps.

A trial rebuilds its own diagram from the scenario's YAML (Drake's config structs do not pickle), simulates it
and returns scalar metrics, so that it can run in any worker process.
"""

import time

import numpy as np


def RunTrial(scenario_text: str) -> dict:
    """Simulates the scenario written by hosc.scenario.dump_scenario; returns its metrics (never raises)."""
    from pydrake.systems.analysis import Simulator

    from hosc import LimitBlasThreads
    from hosc.diagrams.simulation import MakeSimulation
    from hosc.footstep_planner import FootstepPlanner
    from hosc.scenario import load_scenario_text
    from hosc.walk_metrics import WalkMetrics

    LimitBlasThreads()
    metrics: dict = {}
    start = time.perf_counter()
    try:
        scenario = load_scenario_text(scenario_text)
        simulation = MakeSimulation(scenario)
        simulator = Simulator(simulation.diagram)
        simulation.SetInitialState(simulator.get_mutable_context())
        duration = scenario.simulation_duration
        if isinstance(simulation.plan, FootstepPlanner):
            duration = min(duration, simulation.plan.duration() + 0.5)
        simulator.AdvanceTo(duration)
        context = simulator.get_context()
        metrics.update(simulation.monitor.metrics())
        if isinstance(simulation.plan, FootstepPlanner):
            log = simulation.state_log.FindLog(context)
            metrics.update(WalkMetrics(simulation.plan, log.sample_times(), log.data()))
        if simulation.estimate_log is not None:
            from hosc.estimator_metrics import EstimatorMetrics

            metrics.update(
                EstimatorMetrics(
                    simulation.state_log.FindLog(context).data(), simulation.estimate_log.FindLog(context).data()
                )
            )
        metrics["sim_time_s"] = context.get_time()
        ticks = np.array(simulation.controller.tick_durations_s) * 1e6
        metrics["controller_tick_median_us"] = float(np.median(ticks)) if len(ticks) else None
    except Exception as error:  # noqa: BLE001  (a failed trial is recorded, the sweep goes on)
        metrics["error"] = f"{type(error).__name__}: {error}"
    metrics["wall_time_s"] = time.perf_counter() - start
    return metrics
