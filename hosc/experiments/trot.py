"""The trot (beyond the paper): a speed sweep in hybrid and in all-torque mode, lateral pushes growing until the robot
falls, and a Monte-Carlo campaign with the robustness campaign's perturbations.

Every trial is Trot's (SEAs, the OC-EKF, the contact-constrained hierarchy) with what it varies:

- speeds: TROT_SPEEDS over TROT_SWEEP_DISTANCE in hybrid mode (Sec. V: the swing legs position controlled) and in
  all-torque mode (every leg through the operational space controller, the swing feet's task before the base's),
  each walk's velocity tracking over whole gait cycles of steady trotting;
- pushes: a lateral push of TROT_PUSH_DURATION at TROT_PUSH_START, at each force of TROT_PUSH_FORCES;
- campaign: `seeds` draws of the robustness campaign's perturbations (sensor noise, the controller model's mass,
  friction, a lateral push) on Trot;
- walk pushes: the static walk (FlatWalk) pushed sideways, to the left and to the right, for WALK_PUSH_DURATION
  at each of WALK_PUSH_PHASES evenly spaced instants of one of its gait cycles, with each formulation (Algorithm 1,
  and the contact-constrained hierarchy), run on for WALK_PUSH_AFTER gait cycles after the push.
"""

import os

from hosc.experiments.common import (
    MIN_TRIALS_OVER_SEEDS,
    TROT_FIGURES,
    Claim,
    Failed,
    Pyplot,
    SaveFigure,
    ScenarioText,
    Sweep,
    TrialsSummary,
    WalkedTheCourse,
)

TROT_SPEEDS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
TROT_SWEEP_DISTANCE = 3.0  # m
# The all-torque mode's hierarchy: the swing feet before the base, so that the hierarchy cannot swing the legs to
# turn the base about the support's diagonal (with the base first it does, and the feet miss their footholds).
TROT_TORQUE_TASKS = [
    {"name": "support"},
    {"name": "swing_foot", "kp": 400.0, "kd": 40.0},
    {"name": "base_orientation", "kp": 150.0, "kd": 25.0},
    {"name": "base_position", "kp": 150.0, "kd": 25.0},
    {"name": "joint_posture", "kp": 20.0, "kd": 5.0},
]
TROT_MODES = {"hybrid": {}, "torque": {"mode": "torque", "tasks": TROT_TORQUE_TASKS}}
# The pushes: lateral, during steady trotting at Trot's 0.5 m/s, growing until the robot falls.
TROT_PUSH_FORCES = (40.0, 60.0, 80.0, 100.0, 120.0, 140.0, 160.0)
TROT_PUSH_START = 8.0  # s
TROT_PUSH_DURATION = 0.2  # s
TROT_PUSH_RECOVERED = 40.0  # N: the push the trot must recover from
TROT_PUSH_RUN = 14.0  # s simulated
# The campaign's success rate, over at least this many trials of the seeds.
TROT_CAMPAIGN_RATE = 0.95
TROT_CAMPAIGN_TRIALS = 100
# Velocity tracking over whole gait cycles of steady trotting.
TROT_VELOCITY_RMS = 0.05  # m/s
# The campaign's draws come from the robustness campaign's generator, on a stream of their own.
TROT_CAMPAIGN_STREAM = 3
# The static walk's pushes: WALK_PUSH_FORCE sideways for WALK_PUSH_DURATION, starting at WALK_PUSH_FIRST (in
# FlatWalk's steady walking) and at each of WALK_PUSH_PHASES instants a gait cycle (4 x (swing + shift), 4 s) apart
# / WALK_PUSH_PHASES after it; each run goes on for WALK_PUSH_AFTER gait cycles after its push.
WALK_PUSH_FORCE = 25.0  # N
WALK_PUSH_DURATION = 0.2  # s
WALK_PUSH_FIRST = 10.0  # s
WALK_PUSH_PHASES = 8
WALK_PUSH_AFTER = 3
WALK_PUSH_FORMULATIONS = ("cascade", "hqp")


def TrotTrials(seeds: int) -> tuple[dict, dict]:
    """Scenario texts and what each trial is: `speed_{mode}_{v}`, `push_{force}`, `walk_push_{formulation}_{side}_{k}`
    and `Trot_{k:03d}`."""
    from hosc.experiments.robustness import RobustnessDraw
    from hosc.scenario import load_scenario

    trials, parameters = {}, {}
    for mode, controller in TROT_MODES.items():
        for speed in TROT_SPEEDS:
            key = f"speed_{mode}_{speed:.1f}"
            # The course and ramps (0.5 m/s^2 up and down), with two seconds to spare.
            duration = 0.5 + TROT_SWEEP_DISTANCE / speed + 2 * speed / 0.5 + 2.0
            override = {
                "simulation_duration": round(duration, 1),
                "gait": {"speed": speed, "distance": TROT_SWEEP_DISTANCE},
                "controller": controller,
            }
            trials[key] = ScenarioText("Trot", override)
            parameters[key] = {"set": "speed", "mode": mode, "speed": speed}
    for force in TROT_PUSH_FORCES:
        key = f"push_{force:03.0f}"
        push = {"force": [0.0, force, 0.0], "start": TROT_PUSH_START, "duration": TROT_PUSH_DURATION}
        trials[key] = ScenarioText("Trot", {"simulation_duration": TROT_PUSH_RUN, "push": push})
        parameters[key] = {"set": "push", "force": force}
    walk = load_scenario(scenario_name="FlatWalk").gait
    cycle = 4 * (walk.swing_duration + walk.shift_duration)
    for formulation in WALK_PUSH_FORMULATIONS:
        for sign, side in ((1.0, "left"), (-1.0, "right")):
            for k in range(WALK_PUSH_PHASES):
                key = f"walk_push_{formulation}_{side}_{k}"
                start = WALK_PUSH_FIRST + k * cycle / WALK_PUSH_PHASES
                push = {"force": [0.0, sign * WALK_PUSH_FORCE, 0.0], "start": start, "duration": WALK_PUSH_DURATION}
                override = {
                    "simulation_duration": round(start + WALK_PUSH_AFTER * cycle, 3),
                    "push": push,
                    "controller": {"formulation": formulation},
                }
                trials[key] = ScenarioText("FlatWalk", override)
                parameters[key] = {
                    "set": "walk_push",
                    "formulation": formulation,
                    "side": side,
                    "phase": k / WALK_PUSH_PHASES,
                    "start": start,
                }
    nominal = load_scenario(scenario_name="Trot")
    for k in range(seeds):
        key = f"Trot_{k:03d}"
        trials[key], drawn = RobustnessDraw("Trot", k, nominal, stream=TROT_CAMPAIGN_STREAM)
        parameters[key] = {"set": "campaign", "draw": k, **drawn}
    return trials, parameters


def TrotClaims(results: dict, parameters: dict) -> tuple[dict, list]:
    """The sweep's, the pushes' and the campaign's figures, and the claims."""
    summary = {"speeds": {}, "pushes": {}}
    for mode in TROT_MODES:
        summary["speeds"][mode] = {}
        for speed in TROT_SPEEDS:
            result = results[f"speed_{mode}_{speed:.1f}"]
            summary["speeds"][mode][f"{speed:.1f}"] = {
                "walked": WalkedTheCourse(result),
                "fell": bool(result.get("fell", True)),
                **{
                    name: result.get(name)
                    for name in (
                        "trot_velocity_rms_error_mps",
                        "trot_yaw_drift_rad_per_10m",
                        "foot_slip_max_m",
                        "controller_tick_median_us",
                        "realtime_factor",
                    )
                },
            }
    for force in TROT_PUSH_FORCES:
        result = results[f"push_{force:03.0f}"]
        summary["pushes"][f"{force:.0f}"] = {
            "recovered": not Failed(result),
            "foot_slip_max_m": result.get("foot_slip_max_m"),
        }
    # The static walk's pushed trials, by formulation.
    walk_pushes = {
        formulation: [
            key for key, p in parameters.items() if p["set"] == "walk_push" and p["formulation"] == formulation
        ]
        for formulation in WALK_PUSH_FORMULATIONS
    }
    summary["walk_pushes"] = {
        formulation: {
            f"{parameters[key]['side']}_{parameters[key]['phase']:.3f}": not Failed(results[key]) for key in keys
        }
        for formulation, keys in walk_pushes.items()
    }
    campaign = [key for key, p in parameters.items() if p["set"] == "campaign"]
    summary["campaign"] = TrialsSummary(results, campaign)
    claims = []
    hybrid = {f"speed_hybrid_{speed:.1f}": results[f"speed_hybrid_{speed:.1f}"] for speed in TROT_SPEEDS}
    errors = {key: result.get("trot_velocity_rms_error_mps") for key, result in hybrid.items()}
    claims.append(
        Claim(
            "trot_speeds",
            f"in hybrid mode the trot walks its {TROT_SWEEP_DISTANCE:g} m at every speed of "
            f"{TROT_SPEEDS[0]:g} to {TROT_SPEEDS[-1]:g} m/s, within {TROT_VELOCITY_RMS:g} m/s RMS of the command over "
            "whole gait cycles",
            {"velocity_rms_error_mps": errors},
            f"every speed walked, RMS error <= {TROT_VELOCITY_RMS:g} m/s",
            all(WalkedTheCourse(r) for r in hybrid.values())
            and all(e is not None and e <= TROT_VELOCITY_RMS for e in errors.values()),
            trials=hybrid,
            figures=(*TROT_FIGURES, "trot_velocity_rms_error_mps"),
        )
    )
    pushed = {f"push_{TROT_PUSH_RECOVERED:03.0f}": results[f"push_{TROT_PUSH_RECOVERED:03.0f}"]}
    claims.append(
        Claim(
            "trot_push_recovered",
            f"trotting at 0.5 m/s, the trot recovers from a lateral push of {TROT_PUSH_RECOVERED:g} N for "
            f"{TROT_PUSH_DURATION:g} s (no fall)",
            {"recovered": not Failed(next(iter(pushed.values())))},
            "recovered",
            not Failed(next(iter(pushed.values()))),
            trials=pushed,
        )
    )
    for formulation, keys in walk_pushes.items():
        pushed = {key: results[key] for key in keys}
        survived = sum(not Failed(result) for result in pushed.values())
        claims.append(
            Claim(
                f"walk_push_{formulation}",
                f"FlatWalk with formulation {formulation} survives a lateral push of {WALK_PUSH_FORCE:g} N for "
                f"{WALK_PUSH_DURATION:g} s to either side at each of {WALK_PUSH_PHASES} evenly spaced instants of its "
                f"gait cycle (no fall in the {WALK_PUSH_AFTER} cycles after it)",
                {"survived": survived, "pushes": len(pushed)},
                f"all {2 * WALK_PUSH_PHASES} survived",
                len(pushed) == 2 * WALK_PUSH_PHASES and survived == len(pushed),
                trials=pushed,
            )
        )
    claims.append(
        Claim(
            "trot_campaign",
            "the trot succeeds under the robustness campaign's perturbations (no fall, 90 % of the distance)",
            {key: summary["campaign"][key] for key in ("trials", "successes", "success_rate", "wilson_95")},
            f"success rate >= {TROT_CAMPAIGN_RATE:.0%} over >= {TROT_CAMPAIGN_TRIALS} trials",
            summary["campaign"]["success_rate"] >= TROT_CAMPAIGN_RATE,
            trials={key: results[key] for key in campaign},
            figures=TROT_FIGURES,
            may_fall=True,
            seeds=len(campaign),
            min_trials=max(TROT_CAMPAIGN_TRIALS, MIN_TRIALS_OVER_SEEDS),
        )
    )
    return summary, claims


def RunTrot(out: str, sweep: Sweep | None = None) -> dict:
    """The speed sweep in both modes, the pushes and the campaign of `sweep.seeds` draws: a plot and the claims."""
    plt = Pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    trials, parameters = TrotTrials(sweep.seeds)
    results = sweep.run(trials, out)
    summary, claims = TrotClaims(results, parameters)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for mode, marker in zip(TROT_MODES, ("o", "s"), strict=True):
        walked = [
            (float(v), s["trot_velocity_rms_error_mps"])
            for v, s in summary["speeds"][mode].items()
            if s["walked"] and s["trot_velocity_rms_error_mps"] is not None
        ]
        fell = [float(v) for v, s in summary["speeds"][mode].items() if not s["walked"]]
        if walked:
            axes[0].plot(*zip(*walked, strict=True), marker=marker, label=f"{mode}: walked")
        if fell:
            axes[0].plot(fell, [0.0] * len(fell), marker="x", linestyle="none", label=f"{mode}: fell")
    axes[0].axhline(TROT_VELOCITY_RMS, color="k", linestyle="--", linewidth=0.8)
    axes[0].set_xlabel("commanded speed [m/s]")
    axes[0].set_ylabel("velocity RMS error over cycles [m/s]")
    forces = [float(f) for f in summary["pushes"]]
    recovered = [1.0 if p["recovered"] else 0.0 for p in summary["pushes"].values()]
    axes[1].bar(forces, recovered, width=12.0)
    axes[1].set_xlabel(f"lateral push for {TROT_PUSH_DURATION:g} s [N]")
    axes[1].set_ylabel("recovered")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    SaveFigure(fig, out, "trot.png")
    notes = [
        f"Trot (SEAs, OC-EKF, hqp) at each speed over {TROT_SWEEP_DISTANCE:g} m in hybrid and in all-torque mode; "
        f"pushes of {TROT_PUSH_DURATION:g} s at {TROT_PUSH_START:g} s; {sweep.seeds} campaign draws (--seeds) of the "
        "robustness campaign's perturbations.",
        f"FlatWalk pushed {WALK_PUSH_FORCE:g} N sideways for {WALK_PUSH_DURATION:g} s at {WALK_PUSH_PHASES} instants "
        f"of a gait cycle from {WALK_PUSH_FIRST:g} s, to the left and to the right, with each formulation.",
    ]
    table = {key: {**p, **results[key]} for key, p in parameters.items()}
    return {"claims": claims, "metrics": {"summary": summary, "trials": table}, "notes": notes}
