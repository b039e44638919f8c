"""The stack's speed on this machine: hosc-bench's stage timings and a whole FlatWalk's realtime factor, measured
one after the other in one process, before the sweeps of the other experiments load the machine."""

import os
import platform

from hosc.experiments.common import ScenarioText, Sweep

# The stages reported in docs/results.md, in this order; hosc-bench prints them all.
SPEED_STAGES = (
    "dynamics",
    "task_prioritization",
    "inverse_dynamics_qr",
    "tick_without_forces",
    "tick",
    "tick_reference",
    "tick_walk",
    "tick_min_friction_snopt",
    "tick_walk_snopt",
    "forces_min_friction_snopt",
    "forces_min_torque",
    "forces_min_torque_clarabel",
    "forces_min_tangential_torque_limited",
    "estimator_update",
    "estimator_update_reference",
    "can_cycle",
    "simulated_second_ideal",
    "simulated_second_sea",
    "tick_joint_pd_baseline",
)
SPEED_SAMPLES = 200  # sampled states per bench stage (half on three feet)


def RunSpeed(out: str, sweep: Sweep | None = None, *, samples: int = SPEED_SAMPLES) -> dict:
    """No claims of the paper: figures for the speed targets (hosc-bench's stages, FlatWalk's realtime factor and
    its ticks inside the walk), with the joint PD baseline measured in the same run as the reference."""
    from hosc.apps import bench
    from hosc.experiments.trial import RunTrial

    os.makedirs(out, exist_ok=True)
    stages = bench.run(samples)
    walk = RunTrial(ScenarioText("FlatWalk", {}))
    baseline = stages["tick_joint_pd_baseline"]["median_us"]
    metrics = {
        "stages": {name: stages[name] for name in SPEED_STAGES if name in stages},
        "tick_over_joint_pd_baseline": stages["tick"]["median_us"] / baseline,
        # Each system's own share of a simulated second of FlatWalk (hosc-bench's ExclusiveTimer).
        "simulated_second_breakdown": stages["simulated_second_breakdown"],
        "flatwalk": {
            key: walk.get(key)
            for key in ("sim_time_s", "wall_time_s", "controller_tick_median_us", "controller_tick_p99_us", "fell")
        },
        "flatwalk_realtime_factor": walk["sim_time_s"] / walk["wall_time_s"] if "sim_time_s" in walk else None,
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()},
    }
    notes = [
        f"hosc-bench's stages on {samples} sampled states; FlatWalk simulated to its end in this process; "
        f"{os.cpu_count()} CPUs."
    ]
    breakdown = stages["simulated_second_breakdown"]
    notes.append(
        f"One simulated second of FlatWalk (after 2 s of walking) took {breakdown['wall_ms']:.0f} ms: "
        + ", ".join(f"{label.replace('_', ' ')} {100 * share:.0f} %" for label, share in breakdown["shares"].items())
        + " (each system's own callbacks; the rest is the plant, the integrator and Drake's framework)."
    )
    if "error" in walk:
        notes.append(f"FlatWalk failed: {walk['error']}")
    return {"claims": [], "metrics": metrics, "notes": notes}
