"""The robustness campaign: Monte-Carlo success rates of the walks on the estimate under perturbed sensors,
model mass and terrain and a lateral push of the base, with 95 % Wilson intervals."""

import os

import numpy as np

from hosc.experiments.common import (
    MIN_TRIALS_OVER_SEEDS,
    WALK_FIGURES,
    Claim,
    Pyplot,
    SaveFigure,
    ScenarioText,
    Sweep,
    TrialsTable,
    WalkedTheCourse,
)
from hosc.experiments.sweep import WilsonInterval

# The robustness campaign: each trial draws its perturbations from its own seed.
# scenario -> required success rate: the flat walk nearly always, the stem (thin and slippery at the low ends of
# the draws) and the rough field (a fixed field, seed 0; the draws perturb all else) a little less often.
ROBUSTNESS_SCENARIOS = {"FlatWalk": 0.99, "StemWalk": 0.95, "RoughWalk": 0.90}
ROBUSTNESS_NOISE_SCALE = (0.5, 1.5)  # all sensor noise figures scaled by U(0.5, 1.5)
ROBUSTNESS_MASS_SCALE = (0.9, 1.1)  # controller model's body mass, +-10 %
ROBUSTNESS_FRICTION_SCALE = (0.9, 1.1)  # terrain friction, +-10 % about the scenario's
ROBUSTNESS_STEM_RADIUS_SCALE = (0.9, 1.1)  # stem radius, +-10 % about the scenario's
# A lateral push of the base: U(5, 15) N to either side for 0.2 s, at a time drawn over the first 80 % of the run.
ROBUSTNESS_PUSH_FORCE = (5.0, 15.0)
ROBUSTNESS_PUSH_DURATION = 0.2
ROBUSTNESS_PUSH_WINDOW = (1.0, 0.8)  # from 1 s to this fraction of the scenario's simulation_duration
NOISE_FIELDS = (
    "accelerometer_noise_density",
    "gyro_noise_density",
    "accelerometer_bias_random_walk",
    "gyro_bias_random_walk",
    "accelerometer_bias_initial_std",
    "gyro_bias_initial_std",
    "encoder_noise",
    "joint_velocity_noise",
)


def RobustnessTrials(seeds: int, controller: dict | None = None, scenarios: tuple | None = None) -> tuple[dict, dict]:
    """Scenario texts and drawn perturbations of the campaign: `seeds` trials per scenario (RobustnessDraw) of
    `scenarios` (all of ROBUSTNESS_SCENARIOS by default, in its order), with `controller` (fields of controller.*)
    merged over every scenario's controller if given."""
    from hosc.scenario import load_scenario

    trials, parameters = {}, {}
    for name in ROBUSTNESS_SCENARIOS if scenarios is None else scenarios:
        nominal = load_scenario(scenario_name=name)
        for k in range(seeds):
            key = f"{name}_{k:03d}"
            trials[key], parameters[key] = RobustnessDraw(name, k, nominal, controller)
    return trials, parameters


def RobustnessDraw(
    name: str, k: int, nominal, controller: dict | None = None, *, stream: int | None = None
) -> tuple[str, dict]:
    """The k-th trial of scenario `name` (`nominal`, as loaded) and what it drew: its own random seed (sensor
    noise and the estimator), sensor noise scale, controller model mass, terrain friction, (on the stem) stem
    radius and a lateral push of the base, from a generator seeded by the trial's index and the scenario's; the
    same whatever `controller` (fields merged over the scenario's controller) is given. stream: the generator's
    second seed for a scenario outside ROBUSTNESS_SCENARIOS (their index in it by default)."""
    rng = np.random.default_rng([k, list(ROBUSTNESS_SCENARIOS).index(name) if stream is None else stream])
    noise = float(rng.uniform(*ROBUSTNESS_NOISE_SCALE))
    drawn = {
        "random_seed": 1000 + k,
        "sensor_noise_scale": noise,
        "model_mass_scale": float(rng.uniform(*ROBUSTNESS_MASS_SCALE)),
        "friction": nominal.terrain.friction * float(rng.uniform(*ROBUSTNESS_FRICTION_SCALE)),
    }
    terrain = {"friction": drawn["friction"]}
    if nominal.terrain.kind == "stem":
        drawn["stem_radius"] = nominal.terrain.stem_radius * float(rng.uniform(*ROBUSTNESS_STEM_RADIUS_SCALE))
        terrain["stem_radius"] = drawn["stem_radius"]
    side = 1.0 if rng.random() < 0.5 else -1.0
    drawn["push_force_y"] = side * float(rng.uniform(*ROBUSTNESS_PUSH_FORCE))
    start, end = ROBUSTNESS_PUSH_WINDOW
    drawn["push_start"] = float(rng.uniform(start, end * nominal.simulation_duration))
    override = {
        "random_seed": drawn["random_seed"],
        "estimator": "ekf",
        "sensors": {field: getattr(nominal.sensors, field) * noise for field in NOISE_FIELDS},
        "controller": {"model_mass_scale": drawn["model_mass_scale"], **(controller or {})},
        "terrain": terrain,
        "push": {
            "force": [0.0, drawn["push_force_y"], 0.0],
            "start": drawn["push_start"],
            "duration": ROBUSTNESS_PUSH_DURATION,
        },
    }
    return ScenarioText(name, override), drawn


def RunRobustness(out: str, sweep: Sweep | None = None) -> dict:
    """Monte-Carlo campaign over seeds, sensor noise, +-10 % body mass in the controller model, terrain friction,
    stem radius and a lateral push, with the state estimator in the loop: the success rate of each of
    ROBUSTNESS_SCENARIOS with its 95 % Wilson interval."""
    plt = Pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    trials, parameters = RobustnessTrials(sweep.seeds)
    results = sweep.run(trials, out)
    rates, claims = {}, []
    fig, axes = plt.subplots(1, len(ROBUSTNESS_SCENARIOS), figsize=(5 * len(ROBUSTNESS_SCENARIOS), 4), squeeze=False)
    for ax, (name, required) in zip(axes[0], ROBUSTNESS_SCENARIOS.items(), strict=True):
        keys = [key for key in trials if key.startswith(f"{name}_")]
        successes = sum(WalkedTheCourse(results[key]) for key in keys)
        low, high = WilsonInterval(successes, len(keys))
        rates[name] = {
            "trials": len(keys),
            "successes": successes,
            "success_rate": successes / len(keys) if keys else float("nan"),
            "wilson_95": [low, high],
            "errors": sum("error" in results[key] for key in keys),
        }
        claims.append(
            Claim(
                f"robustness_{name}",
                f"{name} succeeds under the perturbations (no fall, 90 % of the distance)",
                rates[name],
                f"success rate >= {required:.0%} over >= {MIN_TRIALS_OVER_SEEDS} trials",
                rates[name]["success_rate"] >= required,
                trials={key: results[key] for key in keys},
                figures=WALK_FIGURES,
                may_fall=True,
                seeds=len(keys),
            )
        )
        masses = [parameters[key]["model_mass_scale"] for key in keys]
        noise = [parameters[key]["sensor_noise_scale"] for key in keys]
        ok = [WalkedTheCourse(results[key]) for key in keys]
        ax.scatter(
            masses, noise, c=["tab:blue" if s else "tab:red" for s in ok], marker="o", label="blue: success, red: fail"
        )
        ax.set_xlim(ROBUSTNESS_MASS_SCALE[0] - 0.01, ROBUSTNESS_MASS_SCALE[1] + 0.01)
        ax.set_ylim(ROBUSTNESS_NOISE_SCALE[0] - 0.05, ROBUSTNESS_NOISE_SCALE[1] + 0.05)
        ax.set_xlabel("controller model mass scale")
        ax.set_ylabel("sensor noise scale")
        ax.set_title(f"{name}: {successes}/{len(keys)} (95 % CI {low:.2f}-{high:.2f})")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    SaveFigure(fig, out, "robustness.png")
    table = TrialsTable(parameters, results)
    notes = [
        f"{sweep.seeds} trials per scenario (--seeds); the estimator (OC-EKF) runs in every trial. Perturbations: "
        f"sensor noise x U{ROBUSTNESS_NOISE_SCALE}, controller model mass x U{ROBUSTNESS_MASS_SCALE}, friction x "
        f"U{ROBUSTNESS_FRICTION_SCALE}, stem radius x U{ROBUSTNESS_STEM_RADIUS_SCALE}, a lateral push of "
        f"U{ROBUSTNESS_PUSH_FORCE} N to either side for {ROBUSTNESS_PUSH_DURATION} s at a time drawn from "
        f"{ROBUSTNESS_PUSH_WINDOW[0]} s to {ROBUSTNESS_PUSH_WINDOW[1]:.0%} of the scenario's duration.",
    ]
    return {"claims": claims, "metrics": {"success": rates, "trials": table}, "notes": notes}
