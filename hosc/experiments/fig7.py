"""Fig. 7: the same controller in an idealized and in a realistic simulation (series elastic actuators, noisy
sensors and the OC-EKF, a controller model 5 % too heavy)."""

import os

import numpy as np

from hosc.experiments.common import Claim, Pyplot, SaveFigure, ScenarioText, Sweep, TrialLogs

# Fig. 7: the length of the three walks (FlatWalk's whole walk).
FIG7_DISTANCE = 2.0  # m
FIG7_MODEL_MASS_SCALE = 1.05  # the realistic controller's model is 5 % heavier than the simulated robot
# "Agree to a large extent" (a) and "quite accurate foot position tracking" (b) read as a difference an order of
# magnitude below the motion the panel of Fig. 7 plots, which the plan sets: (a) the base's shifts between the
# support triangles, its reference's lateral range (x is the walk's progress, z nearly constant); (b) the swing
# foot's rise, the step height h of the swing trajectory (Sec. VII-A).
FIG7_AGREEMENT_FRACTION = 0.1


def _fig7_trials(distance: float = FIG7_DISTANCE) -> dict:
    walk = {"gait": {"distance": distance}}
    return {
        # Fig. 7's simulation: ideal torque sources and the true state; without SEAs the swing legs are torque
        # controlled too (the hybrid mode needs the actuators' position loops).
        "idealized": ScenarioText("FlatWalk", {**walk, "actuators": "ideal", "controller": {"mode": "torque"}}),
        # The SEAs and the hybrid mode, still with the true state: between the two.
        "sea_ground_truth": ScenarioText("FlatWalk", walk),
        # Fig. 7's robot: SEAs, noisy sensors and the state estimator, and a controller model 5 % too heavy.
        "realistic": ScenarioText(
            "FlatWalk", {**walk, "estimator": "ekf", "controller": {"model_mass_scale": FIG7_MODEL_MASS_SCALE}}
        ),
    }


def _rms_difference(a: np.ndarray, b: np.ndarray) -> float:
    n = min(a.shape[1], b.shape[1])
    return float(np.sqrt(np.mean(np.sum((a[:, :n] - b[:, :n]) ** 2, axis=0))))


def RunFig7(out: str, sweep: Sweep | None = None, *, distance: float = FIG7_DISTANCE) -> dict:
    """Fig. 7 (Sec. VIII-C) without hardware: the same walk in an idealized and in a realistic simulation;
    (a) base trajectories overlaid, (b) swing-foot tracking."""
    from hosc.model.naming import LEGS
    from hosc.planning.references import foot_reference_slices
    from hosc.scenario import load_scenario_text

    plt = Pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    trials = _fig7_trials(distance)
    results = sweep.run(trials, out, save_logs=True)
    styles = {"idealized": "b-", "sea_ground_truth": "g--", "realistic": "r:"}
    logs = {key: TrialLogs(out, key) for key, result in results.items() if "error" not in result}

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for key, log in logs.items():
        for i, axis in enumerate("xyz"):
            axes[i].plot(log["t"], log["state"][4 + i], styles[key], label=key)
            axes[i].set_ylabel(f"base {axis} [m]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Base trajectory, {distance} m static walk (cf. Fig. 7a)")
    SaveFigure(fig, out, "fig7a_base_trajectory.png")

    # Fig. 7b: the left-front foot's height and its reference over the first two of its swings.
    leg = LEGS.index("LF")
    fig, ax = plt.subplots(figsize=(8, 3.8))
    window = None
    for key, log in logs.items():
        swings = log.get("swings", np.zeros((0, 3)))
        own = swings[swings[:, 2] == leg]
        if window is None and len(own):
            window = (own[0, 0] - 0.5, own[min(1, len(own) - 1), 1] + 0.5)
        reference = log["foot_reference"][:, foot_reference_slices(leg)[0]]
        ax.plot(log["t"], log["feet"][:, leg, 2], styles[key], label=f"{key}: foot")
        if key == "idealized":
            ax.plot(log["t"], reference[:, 2], "k", lw=0.8, label="reference")
    if window is not None:
        ax.set_xlim(*window)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("left-front foot z [m]")
    ax.set_title("Swing-foot tracking (cf. Fig. 7b)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    SaveFigure(fig, out, "fig7b_swing_foot.png")

    def base(key):
        return logs[key]["state"][4:7] if key in logs else np.full((3, 1), np.nan)

    rms = _rms_difference(base("idealized"), base("realistic"))
    rms_sea = _rms_difference(base("sea_ground_truth"), base("realistic"))
    lateral = (
        float(np.ptp(logs["idealized"]["base_reference"][:, 1]))
        if "base_reference" in logs.get("idealized", {})
        else float("nan")
    )
    step_height = load_scenario_text(trials["idealized"]).gait.step_height
    summary = {
        key: {
            name: result.get(name)
            for name in ("fell", "sim_time_s", "distance_m", "swing_foot_rms_error_m", "base_pos_rms_error_m", "error")
            if name in result
        }
        for key, result in results.items()
    }
    walks = {key: results[key] for key in ("idealized", "realistic")}
    tracking = {key: results[key].get("swing_foot_rms_error_m", float("nan")) for key in walks}
    claims = [
        Claim(
            "fig7a_base_trajectories_agree",
            "the idealized and the realistic simulation of the same controller agree in base trajectory",
            {"rms_m": rms, "lateral_range_m": lateral},
            f"RMS difference over the whole walk < {FIG7_AGREEMENT_FRACTION} x the lateral range of the idealized "
            "walk's base reference",
            rms < FIG7_AGREEMENT_FRACTION * lateral,
            trials=walks,
        ),
        Claim(
            "fig7b_swing_foot_tracking",
            "the swing feet track their references accurately in both",
            tracking,
            f"RMS distance from the reference during swings < {FIG7_AGREEMENT_FRACTION} x the step height h "
            f"({FIG7_AGREEMENT_FRACTION * step_height:.3f} m) in each walk",
            all(value < FIG7_AGREEMENT_FRACTION * step_height for value in tracking.values()),
            trials=walks,
            figures=("swing_foot_rms_error_m",),
        ),
    ]
    notes = [
        f"A {distance} m walk with FlatWalk's gait.",
        "idealized: ideal torque actuators, ground-truth state, exact model (torque mode: the hybrid mode needs "
        "the SEAs' position loops); sea_ground_truth: SEAs and hybrid mode with the true state; realistic: SEAs, "
        f"hybrid mode, noisy sensors and the OC-EKF, controller model mass x {FIG7_MODEL_MASS_SCALE}.",
    ]
    metrics = {"runs": summary, "base_rms_difference_m": rms, "base_rms_difference_sea_ground_truth_m": rms_sea}
    return {"claims": claims, "metrics": metrics, "notes": notes}
