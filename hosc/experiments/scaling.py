"""The sweep engine's scaling: the same short runs with one and with two worker processes."""

import os
import time

from hosc.experiments.common import Claim, ScenarioText, Sweep
from hosc.experiments.sweep import RunSweep

# The scaling benchmark: the same 36 short runs with one worker and with two.
SCALING_TRIALS = 36
SCALING_DURATION = 4.0  # s simulated per trial (a Stand; about a second of wall time)
SCALING_MIN_SPEEDUP = 1.6


def ScalingTrials(count: int = SCALING_TRIALS, duration: float = SCALING_DURATION) -> dict:
    return {f"stand_{k:02d}": ScenarioText("Stand", {"simulation_duration": duration}) for k in range(count)}


def RunScaling(out: str, sweep: Sweep | None = None, *, count: int = SCALING_TRIALS) -> dict:
    """The same sweep of `count` short runs with one local worker and with two, one after the other in this run:
    wall times, their ratio, and the machine's load average around each (other work on it slows the second
    worker down)."""
    import shutil

    os.makedirs(out, exist_ok=True)
    trials = ScalingTrials(count)
    timing, runs = {}, {}
    for workers in (1, 2):
        folder = os.path.join(out, f"workers_{workers}")
        shutil.rmtree(folder, ignore_errors=True)  # a measurement, not a result to resume
        load_before = os.getloadavg()[0]
        start = time.perf_counter()
        results = RunSweep(trials, folder, workers=workers, label=f"scaling, {workers} worker(s)")
        runs.update({f"workers_{workers}/{key}": result for key, result in results.items()})
        timing[workers] = {
            "wall_time_s": time.perf_counter() - start,
            "failed": sum("error" in r for r in results.values()),
            "trial_wall_time_sum_s": sum(r.get("wall_time_s", 0.0) for r in results.values()),
            "load_average_1min_before": load_before,
            "load_average_1min_after": os.getloadavg()[0],
        }
    speedup = timing[1]["wall_time_s"] / timing[2]["wall_time_s"]
    claims = [
        Claim(
            "scaling_two_workers",
            f"a {count}-trial sweep with 2 workers finishes at least {SCALING_MIN_SPEEDUP}x faster than with 1",
            {"speedup": speedup, "wall_1_s": timing[1]["wall_time_s"], "wall_2_s": timing[2]["wall_time_s"]},
            f">= {SCALING_MIN_SPEEDUP}",
            speedup >= SCALING_MIN_SPEEDUP,
            trials=runs,
        )
    ]
    notes = [
        f"{count} Stand runs of {SCALING_DURATION} s simulated each, local worker processes; {os.cpu_count()} "
        "CPUs; the load averages say what else ran on the machine."
    ]
    return {"claims": claims, "metrics": {"timing": timing, "speedup": speedup, "cpus": os.cpu_count()}, "notes": notes}
