"""One simulation run as a pure function of scenario text, for experiments and sweeps.

A trial rebuilds its own diagram from the scenario's YAML (Drake's config structs do not pickle), simulates it
and returns scalar metrics, so that it can run in any worker process. Given a log path it also writes the
run's time series there (an .npz file), for the plots of the experiments.
"""

import os
import time

import numpy as np

# The first ticks fill the controller's held outputs from zero; the continuity figures start after them [s].
CONTINUITY_START = 0.2


def _continuity(simulation, context) -> dict:
    """The largest tick-to-tick change of a commanded contact force and of a joint torque (Fig. 5b, Eq. 33)."""
    from hosc.model.naming import LEGS

    out = {}
    tau = simulation.tau_log.FindLog(context)
    keep = tau.sample_times() > CONTINUITY_START
    if keep.sum() > 1:
        out["torque_jump_max_nm"] = float(np.abs(np.diff(tau.data()[:, keep], axis=1)).max())
    names = simulation.controller.Diagnostics._fields
    if "F_LF_x" in names:
        diagnostics = simulation.diagnostics_log.FindLog(context)
        rows = [names.index(f"F_{leg}_{axis}") for leg in LEGS for axis in "xyz"]
        keep = diagnostics.sample_times() > CONTINUITY_START
        if keep.sum() > 1:
            out["contact_force_jump_max_n"] = float(np.abs(np.diff(diagnostics.data()[rows][:, keep], axis=1)).max())
    return out


def _save_logs(path: str, simulation, context) -> None:
    """times, states, the base references, the four feet's positions (ground truth), the commanded torques and
    contact forces at every tick, the required friction, the plan's swing phases and the estimate if any."""
    from hosc.model.naming import FEET, LEGS
    from hosc.model.robot_model import RobotModel

    state = simulation.state_log.FindLog(context)
    times, states = state.sample_times(), state.data()
    model = RobotModel()
    feet = np.zeros((len(times), len(FEET), 3))
    for k in range(len(times)):
        model.SetState(states[:19, k], np.zeros(model.nv))
        feet[k] = model.CalcFootPositions()
    logs = {"t": times, "state": states, "feet": feet}
    tau = simulation.tau_log.FindLog(context)
    logs["tau_t"], logs["tau"] = tau.sample_times(), tau.data()
    if simulation.plan is not None:
        # The references as the controller read them (a walk's replanned or re-anchored), at the state's times.
        logs["base_reference"] = simulation.base_reference_log.FindLog(context).data()[:3].T
        logs["foot_reference"] = simulation.foot_reference_log.FindLog(context).data().T
    names = simulation.controller.Diagnostics._fields
    if "F_LF_x" in names:
        diagnostics = simulation.diagnostics_log.FindLog(context)
        logs["diagnostics_t"] = diagnostics.sample_times()
        logs["forces"] = diagnostics.data()[[names.index(f"F_{leg}_{axis}") for leg in LEGS for axis in "xyz"]]
        logs["mu_required"] = diagnostics.data()[names.index("mu_required_true_max")]
        logs["num_support"] = diagnostics.data()[names.index("num_support")]
    if simulation.plan is not None and simulation.plan.is_walk:
        logs["swings"] = np.array(
            [(s.t0, s.t1, s.leg) for s in simulation.plan.segments if s.kind == "swing"], dtype=float
        ).reshape(-1, 3)
    if simulation.estimate_log is not None:
        logs["estimate"] = simulation.estimate_log.FindLog(context).data()
    tmp = f"{path}.tmp.npz"
    np.savez_compressed(tmp, **logs)
    os.replace(tmp, path)


def RunTrial(scenario_text: str, log_path: str | None = None) -> dict:
    """Simulates the scenario written by hosc.scenario.dump_scenario; returns its metrics (never raises).

    Args:
        log_path: if given, the run's time series are written there (see _save_logs), also after a fall.
    """
    from hosc import LimitBlasThreads
    from hosc.diagrams.simulation import MakeSimulation
    from hosc.scenario import load_scenario_text

    LimitBlasThreads()
    metrics: dict = {}
    start = time.perf_counter()
    try:
        scenario = load_scenario_text(scenario_text)
        simulation = MakeSimulation(scenario)
        result = simulation.Run(warm_up=False, stop_after_plan=True)
        if result.error is not None:
            metrics["error"] = result.error
            metrics["wall_time_s"] = time.perf_counter() - start
            return metrics
        context = result.context
        metrics.update(result.metrics)
        metrics.update(_continuity(simulation, context))
        if log_path is not None:
            _save_logs(log_path, simulation, context)
    except Exception as error:  # noqa: BLE001  (a failed trial is recorded, the sweep goes on)
        metrics["error"] = f"{type(error).__name__}: {error}"
    metrics["wall_time_s"] = time.perf_counter() - start
    return metrics
