"""The paper's experiments (Hutter 2012, Figs. 4-7 and 9, Sec. VII-VIII) and hosc's robustness campaign.

Each experiment builds the scenario texts of its trials, runs them with the sweep engine (hosc/experiments/sweep.py:
local worker processes or Dask, resumable, every trial saved as it finishes), reduces their metrics and logs to the
paper's figures, and returns `{claims, metrics, notes}`: one claim `{id, statement, measured, target, holds}`
per statement of the paper it checks (docs/reference.md). WriteReport turns that into report.md and report.html
beside the plots (PNG).
"""

import dataclasses as dc
import html
import json
import os
import time

import numpy as np

from hosc.experiments.sweep import RunSweep, WilsonInterval, WriteAtomic, WriteJson

EXPERIMENTS = ("fig4", "fig5", "fig6", "fig7", "fig9", "robustness", "scaling", "all")
# What `all` runs, in this order (scaling last: it measures the machine, not the paper).
ALL_EXPERIMENTS = ("fig4", "fig5", "fig6", "fig7", "fig9", "robustness", "scaling")

FIG4_DURATIONS = (0.2, 0.4, 0.6, 0.8, 1.0)  # s
FIG4_METHODS = ("none", "measured", "measured_ideal", "estimated", "predicted")
FIG6_AMPLITUDES = (0.05, 0.1, 0.2, 0.3, 0.45, 0.6)  # rad
FIG6_FREQUENCIES = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 14.0, 17.0, 20.0, 25.0])
BENCH_INERTIA = 0.05  # kg m^2: a leg about the hip, as on the ScarlETH bench
GRAVITY = 9.81  # m/s^2

# Fig. 5a: the force methods of Sec. VI. tau_0 = 0 is `none`; (26) `min_force`; (29) `min_tangential`; (30)
# `min_friction`. The stem is given more friction than the 0.7 of the walk so that no method slides and all of
# them go through the same motion; the figure is the friction each one would need.
FIG5_FORCE_METHODS = ("none", "min_force", "min_tangential", "min_friction")
FIG5A_FRICTION = 1.5
# (29) once more with the geometric weights alpha_i adapted to the feet's loads (controller.foot_weighting: load,
# as StemWalk ships): reported beside the claim, which takes the methods as StemShift configures them (alpha = 1).
FIG5A_LOAD_WEIGHTS_KEY = "a_min_tangential_load_weights"
# Fig. 5b: support changes blended by Eq. (33), against switching the support at once.
FIG5_SUPPORT_CHANGES = ("eq33", "abrupt")
FIG5B_MAX_JUMP_FRACTION = 0.02  # of m g: "smooth" (the acceptance's bound)
FIG5B_VISIBLE_JUMP_FRACTION = 0.05  # of m g: a jump one sees in the plot

# Fig. 7: the length of the three walks (FlatWalk's whole walk).
FIG7_DISTANCE = 2.0  # m
FIG7_MODEL_MASS_SCALE = 1.05  # the realistic controller's model is 5 % heavier than the simulated robot
FIG7_MAX_BASE_RMS = 0.02  # m

# Fig. 9: the stem walk at friction 0.7 with the flat-ground force assumption and with the true normals (29).
FIG9_FLAT_SLIP = 0.05  # m: "slips" (the acceptance's bound)
FIG9_TERRAIN_SLIP = 0.01  # m per stance: "walks on"
FIG9_GAIT_CYCLES = 2
LANDING_SETTLE = 0.05  # s after a touchdown before the stance's slip is measured from the foot's position

# The robustness campaign: each trial draws its perturbations from its own seed.
ROBUSTNESS_SCENARIOS = {"FlatWalk": 0.95, "StemWalk": 0.90}  # scenario -> required success rate
ROBUSTNESS_MIN_TRIALS = 40
ROBUSTNESS_NOISE_SCALE = (0.5, 1.5)  # all sensor noise figures scaled by U(0.5, 1.5)
ROBUSTNESS_MASS_SCALE = (0.9, 1.1)  # controller model's body mass, +-10 %
ROBUSTNESS_FRICTION_SCALE = (0.9, 1.1)  # terrain friction, +-10 % about the scenario's
ROBUSTNESS_STEM_RADIUS_SCALE = (0.9, 1.1)  # stem radius, +-10 % about the scenario's
ROBUSTNESS_MIN_DISTANCE_FRACTION = 0.9  # success: no fall, no error and 90 % of the planned distance walked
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

# The scaling benchmark: the same 36 short runs with one worker and with two.
SCALING_TRIALS = 36
SCALING_DURATION = 4.0  # s simulated per trial (a Stand; about a second of wall time)
SCALING_MIN_SPEEDUP = 1.6


@dc.dataclass
class Sweep:
    """How an experiment runs its trials: `workers` local processes, or on the Dask `client` if given."""

    workers: int = 1
    client: object = None
    seeds: int = ROBUSTNESS_MIN_TRIALS  # Monte-Carlo trials per scenario (robustness)

    def run(self, trials: dict, out: str, **kwargs) -> dict:
        return RunSweep(trials, out, workers=self.workers, client=self.client, **kwargs)


def _claim(claim_id, statement, measured, target, holds):
    return {"id": claim_id, "statement": statement, "measured": measured, "target": target, "holds": bool(holds)}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: str, name: str) -> None:
    fig.tight_layout()
    fig.savefig(os.path.join(out, name), dpi=120)
    _pyplot().close(fig)


def _scenario_text(name: str, override: dict) -> str:
    from hosc.scenario import dump_scenario, load_scenario

    return dump_scenario(load_scenario(scenario_name=name, scenario_text=json.dumps(override)))


def _failed(result: dict) -> bool:
    return "error" in result or bool(result.get("fell", True))


def _logs(out: str, key: str) -> dict:
    with np.load(os.path.join(out, "trials", f"{key}.npz")) as data:
        return dict(data)


def _robot_weight() -> float:
    from hosc.model.robot_model import RobotModel

    return RobotModel().total_mass() * GRAVITY


def RunFig6(out: str, sweep: Sweep | None = None) -> dict:
    """Fig. 6 (Sec. VIII-B): the SEA's LQG position controller against the cascade of Fig. 2 on one joint."""
    plt = _pyplot()

    from hosc.actuators.response_analysis import Bandwidth, StepFigures
    from hosc.actuators.sea import SeaParameters
    from hosc.diagrams.sea_bench import RunSeaBench, SineGainOnBench

    parameters = SeaParameters()
    os.makedirs(out, exist_ok=True)
    metrics: dict = {"parameters": {k: float(v) for k, v in vars(parameters).items()}}

    # Fig. 6a: a 0.1 rad step with the LQG position controller and with the cascade of Fig. 2.
    step = 0.1
    fig, ax = plt.subplots(figsize=(7, 3.8))
    steps = {}
    for mode, label in (("position", "LQG position control"), ("cascaded", "cascaded PD -> torque loop")):
        run = RunSeaBench(
            mode=mode,
            parameters=parameters,
            link_inertia=BENCH_INERTIA,
            duration=3.0,
            q_des=lambda t: step if t >= 0.1 else 0.0,
        )
        steps[mode] = StepFigures(run.t, run.q, step, 0.1)
        ax.plot(run.t - 0.1, run.q, label=label)
    ax.axhline(step, color="k", lw=0.8, ls="--")
    ax.set_xlim(-0.05, 1.0)
    ax.set_xlabel("time after the step [s]")
    ax.set_ylabel("joint angle [rad]")
    ax.set_title("Step response, one SEA driving a 0.05 kg m^2 link (cf. Fig. 6a)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig6a_step.png"), dpi=120)
    plt.close(fig)
    metrics["step"] = steps

    # Fig. 6b: gain against frequency for several amplitudes (stepped sines), and the -3 dB bandwidth.
    def gain(mode, frequency, amplitude):
        return SineGainOnBench(
            mode=mode, parameters=parameters, link_inertia=BENCH_INERTIA, frequency=frequency, amplitude=amplitude
        )

    gains = {a: [gain("position", f, a) for f in FIG6_FREQUENCIES] for a in FIG6_AMPLITUDES}
    bandwidths = {a: Bandwidth(FIG6_FREQUENCIES, np.array(row)) for a, row in gains.items()}
    torque_gains = [gain("torque", f, 2.0) for f in FIG6_FREQUENCIES]
    torque_bandwidth = Bandwidth(FIG6_FREQUENCIES, np.array(torque_gains))
    metrics["position_gain"] = {str(a): g for a, g in gains.items()}
    metrics["position_bandwidth_hz"] = {str(a): b for a, b in bandwidths.items()}
    metrics["torque_gain_locked"] = torque_gains
    metrics["torque_bandwidth_locked_hz"] = torque_bandwidth
    metrics["frequencies_hz"] = FIG6_FREQUENCIES.tolist()

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for amplitude, row in gains.items():
        ax1.semilogx(FIG6_FREQUENCIES, 20 * np.log10(row), marker="o", ms=3, label=f"{amplitude} rad")
    ax1.semilogx(FIG6_FREQUENCIES, 20 * np.log10(torque_gains), "k--", label="torque loop, output locked")
    ax1.axhline(-3.0, color="gray", lw=0.8)
    ax1.set_xlabel("frequency [Hz]")
    ax1.set_ylabel("gain [dB]")
    ax1.set_title("LQG position tracking by amplitude (cf. Fig. 6b)")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3, which="both")
    ax2.plot(list(bandwidths), list(bandwidths.values()), marker="o")
    ax2.set_xlabel("amplitude [rad]")
    ax2.set_ylabel("-3 dB bandwidth [Hz]")
    ax2.set_title("Bandwidth falls with amplitude (saturation)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig6b_bandwidth.png"), dpi=120)
    plt.close(fig)

    small, large = bandwidths[FIG6_AMPLITUDES[0]], bandwidths[FIG6_AMPLITUDES[-1]]
    lqg, cascade = steps["position"], steps["cascaded"]
    claims = [
        _claim(
            "fig6a_damping",
            "LQG overshoots far less than the cascaded controller of the same rise time",
            {"lqg": lqg["overshoot"], "cascaded": cascade["overshoot"]},
            "LQG < 0.10 and < half the cascaded one",
            lqg["overshoot"] < 0.10 and lqg["overshoot"] < 0.5 * cascade["overshoot"],
        ),
        _claim(
            "fig6a_settling",
            "LQG settles much sooner (5 % band) than the cascaded controller",
            {"lqg_s": lqg["settling_time_s"], "cascaded_s": cascade["settling_time_s"]},
            "ratio <= 0.5",
            lqg["settling_time_s"] <= 0.5 * cascade["settling_time_s"],
        ),
        _claim(
            "fig6a_rise",
            "both have about the same rise time (saturation)",
            {"lqg_s": lqg["rise_time_s"], "cascaded_s": cascade["rise_time_s"]},
            "within 30 %",
            abs(lqg["rise_time_s"] - cascade["rise_time_s"]) <= 0.3 * cascade["rise_time_s"],
        ),
        _claim(
            "fig6b_small_signal",
            "position bandwidth close to 10 Hz for small amplitudes",
            small,
            "8 to 12 Hz",
            8.0 <= small <= 12.0,
        ),
        _claim(
            "fig6b_large_signal", "bandwidth drops to about 4 Hz at 0.6 rad", large, "3 to 6 Hz", 3.0 <= large <= 6.0
        ),
        _claim(
            "torque_bandwidth",
            "torque bandwidth about 11 Hz (Sec. II)",
            torque_bandwidth,
            "9 to 13 Hz",
            9.0 <= torque_bandwidth <= 13.0,
        ),
    ]
    return {"claims": claims, "metrics": metrics}


# The compensations of Sec. V-A to V-D; `measured` differentiates StarlETH's 14-bit encoders, as the SEA model
# quantizes them, and `measured_ideal` ideal ones (the paper finds double differentiation "inapplicable in
# practice due to sensor noise" (Sec. V-B), while its simulated Fig. 4 shows it working).
FIG4_CONTROLLERS = {
    "none": {"compensation": "none"},
    "measured": {"compensation": "measured"},
    "measured_ideal": {"compensation": "measured", "measured_encoder_resolution": 0.0},
    "estimated": {"compensation": "estimated"},
    "predicted": {"compensation": "predicted"},
}


def Fig4Trials(durations=FIG4_DURATIONS, methods=FIG4_METHODS, distance: float = 2.0) -> dict:
    """Scenario texts of the Fig. 4 sweep: FlatWalk with a fixed step and only the swing duration varied."""
    trials = {}
    for duration in durations:
        for method in methods:
            override = {
                "gait": {"swing_duration": duration, "distance": distance, "step_length": 0.125},
                "controller": FIG4_CONTROLLERS[method],
                "simulation_duration": 200.0,
            }
            trials[f"{method}_{duration:.1f}"] = _scenario_text("FlatWalk", override)
    return trials


def RunFig4(
    out: str, sweep: Sweep | None = None, *, durations=FIG4_DURATIONS, methods=FIG4_METHODS, distance: float = 2.0
) -> dict:
    """Fig. 4 (Sec. VII-C): base error during swings against swing duration for the compensations of Sec. V."""
    plt = _pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    results = sweep.run(Fig4Trials(durations, methods, distance), out)

    def error(method, duration):
        r = results[f"{method}_{duration:.1f}"]
        if _failed(r):
            return float("nan")
        return r["base_pos_swing_mean_abs_error_m"]

    table = {m: {f"{d:.1f}": error(m, d) for d in durations} for m in methods}
    fig, ax = plt.subplots(figsize=(7, 4))
    for method in methods:
        ax.plot(
            durations,
            [1000 * error(method, d) for d in durations],
            marker="x" if method == "none" else "o",
            label=method,
        )
    ax.set_xlabel("swing duration [s]")
    ax.set_ylabel("mean |base position error| during swing [mm]")
    ax.set_title(f"Swing-leg compensation, {distance} m static walks on SEAs (cf. Fig. 4)")
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, out, "fig4_compensation.png")

    fast, slow = f"{min(durations):.1f}", f"{max(durations):.1f}"
    compensating = [m for m in methods if m != "none"]
    claims = []
    if "none" in methods:
        none_fast, none_slow = table["none"][fast], table["none"][slow]
        claims.append(
            _claim(
                "fig4_none_grows",
                "without compensation the error grows for fast swings",
                {"fast": none_fast, "slow": none_slow},
                "fast >= 2 x slow",
                none_fast >= 2 * none_slow,
            )
        )
        for m in compensating:
            claims.append(
                _claim(
                    f"fig4_{m}_beats_none",
                    f"{m} compensation beats none for fast swings",
                    {m: table[m][fast], "none": none_fast},
                    "none >= 1.5 x " + m,
                    none_fast >= 1.5 * table[m][fast],
                )
            )
        at_slow = [table[m][slow] for m in methods]
        claims.append(
            _claim(
                "fig4_slow_equal",
                "for slow swings all methods are about equal",
                {m: table[m][slow] for m in methods},
                "within 30 % of each other",
                max(at_slow) <= 1.3 * min(at_slow),
            )
        )
    for m in compensating:
        values = list(table[m].values())
        claims.append(
            _claim(
                f"fig4_{m}_flat",
                f"{m}: nearly independent of the swing duration",
                {"min": min(values), "max": max(values)},
                "varies by less than 50 %",
                max(values) <= 1.5 * min(values),
            )
        )
    return {"claims": claims, "metrics": {"base_pos_swing_mean_abs_error_m": table, "trials": results}}


def Fig5Trials() -> dict:
    """Fig. 5a: StemShift (base shift, left-front leg lifted and put down on the stem) and StemStand (four feet on
    the stem) once per force method;
    Fig. 5b: the same with and without the support-change blending of Eq. (33)."""
    trials = {}
    for method in FIG5_FORCE_METHODS:
        override = {"terrain": {"friction": FIG5A_FRICTION}, "controller": {"force_method": method}}
        trials[f"a_{method}"] = _scenario_text("StemShift", override)
        trials[f"stand_{method}"] = _scenario_text("StemStand", override)
    trials[FIG5A_LOAD_WEIGHTS_KEY] = _scenario_text(
        "StemShift",
        {
            "terrain": {"friction": FIG5A_FRICTION},
            "controller": {"force_method": "min_tangential", "foot_weighting": "load"},
        },
    )
    for support_change in FIG5_SUPPORT_CHANGES:
        trials[f"b_{support_change}"] = _scenario_text("StemShift", {"controller": {"support_change": support_change}})
    return trials


def RunFig5(out: str, sweep: Sweep | None = None) -> dict:
    """Fig. 5 (Sec. VIII-A): (a) the friction each force distribution of Sec. VI needs on the 40-degree stem,
    (b) contact forces and joint torques through support changes with the blending of Eq. (33) and without."""
    from hosc.model.naming import JOINTS, LEGS

    plt = _pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    results = sweep.run(Fig5Trials(), out, save_logs=True)
    weight = _robot_weight()

    labels = {
        "none": "tau_0 = 0",
        "min_force": "min force (26)",
        "min_tangential": "normal least squares (29)",
        "min_friction": "min friction (30)",
    }
    styles = {"none": "k:", "min_force": "r-.", "min_tangential": "b-", "min_friction": "g--"}
    required, mean_required = {}, {}
    fig, ax = plt.subplots(figsize=(8, 4))
    for method in FIG5_FORCE_METHODS:
        key = f"a_{method}"
        result = results[key]
        required[method] = float("nan") if "error" in result else result.get("required_mu_max", float("nan"))
        if "error" in result:
            continue
        logs = _logs(out, key)
        mu = np.where(logs["num_support"] >= 2, logs["mu_required"], np.nan)
        mean_required[method] = float(np.nanmean(mu))
        ax.plot(logs["diagnostics_t"], mu, styles[method], label=f"{labels[method]}: max {required[method]:.2f}")
    load_weights = results[FIG5A_LOAD_WEIGHTS_KEY]
    load_weights_required = load_weights.get("required_mu_max", float("nan"))  # an error record has none
    if "error" not in load_weights:
        logs = _logs(out, FIG5A_LOAD_WEIGHTS_KEY)
        mu = np.where(logs["num_support"] >= 2, logs["mu_required"], np.nan)
        label = f"(29), load-adapted alpha_i: max {load_weights_required:.2f}"
        ax.plot(logs["diagnostics_t"], mu, "c-", lw=0.8, label=label)
    ax.axhline(0.7, color="gray", lw=0.8, label="the walk's stem friction 0.7")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("required friction coefficient")
    ax.set_title("Required friction on the 40-degree stem, shift and left-front lift (cf. Fig. 5a)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, out, "fig5a_required_friction.png")

    jumps = {}
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for column, support_change in enumerate(FIG5_SUPPORT_CHANGES):
        key = f"b_{support_change}"
        result = results[key]
        jumps[support_change] = {
            "contact_force_jump_max_n": result.get("contact_force_jump_max_n", float("nan")),
            "torque_jump_max_nm": result.get("torque_jump_max_nm", float("nan")),
            "fell": result.get("fell"),
        }
        if "error" in result:
            continue
        logs = _logs(out, key)
        # The first ticks start the held outputs from zero; the plots start after them.
        forces_shown, torques_shown = logs["diagnostics_t"] > 0.01, logs["tau_t"] > 0.01
        for i, leg in enumerate(LEGS):
            axes[0, column].plot(
                logs["diagnostics_t"][forces_shown], logs["forces"][3 * i + 2, forces_shown], label=f"F_{leg} z"
            )
        for j in range(3):  # the left-front leg's joints, which unload and reload
            axes[1, column].plot(logs["tau_t"][torques_shown], logs["tau"][j, torques_shown], label=JOINTS[j])
        axes[0, column].set_title(
            f"{support_change}: largest tick-to-tick jump "
            f"{jumps[support_change]['contact_force_jump_max_n']:.1f} N, "
            f"{jumps[support_change]['torque_jump_max_nm']:.2f} N m"
        )
        axes[0, column].set_ylabel("commanded contact force z [N]")
        axes[1, column].set_ylabel("joint torque [N m]")
        axes[1, column].set_xlabel("time [s]")
        for ax in axes[:, column]:
            ax.legend(fontsize=7, ncol=2)
            ax.grid(alpha=0.3)
    fig.suptitle("Support changes on the stem with Eq. (33) and switched at once (cf. Fig. 5b)")
    _save(fig, out, "fig5b_support_change.png")

    standing = {
        method: results[f"stand_{method}"].get("required_mu_max", float("nan")) for method in FIG5_FORCE_METHODS
    }
    low = max(required["min_tangential"], required["min_friction"])
    high = min(required["none"], required["min_force"])
    eq33, abrupt = jumps["eq33"], jumps["abrupt"]
    claims = [
        _claim(
            "fig5a_normals_halve_friction",
            "on the stem, min_friction (30) and min_tangential (29) need at most half the friction of tau_0 = 0 "
            "and of min_force (26)",
            {**required, "ratio": low / high},
            "max(min_tangential, min_friction) <= 0.5 x min(none, min_force), largest over the run",
            low <= 0.5 * high,
        ),
        _claim(
            "fig5a_normals_halve_friction_on_four_feet",
            "standing on four feet on the stem, the same comparison",
            standing,
            "max(min_tangential, min_friction) <= 0.5 x min(none, min_force)",
            max(standing["min_tangential"], standing["min_friction"])
            <= 0.5 * min(standing["none"], standing["min_force"]),
        ),
        _claim(
            "fig5b_eq33_smooth",
            "with Eq. (33) no commanded contact force jumps by 2 % of m g or more from one tick to the next",
            {"jump_n": eq33["contact_force_jump_max_n"], "fraction_of_mg": eq33["contact_force_jump_max_n"] / weight},
            f"< {FIG5B_MAX_JUMP_FRACTION} m g ({FIG5B_MAX_JUMP_FRACTION * weight:.1f} N), without a fall",
            eq33["contact_force_jump_max_n"] < FIG5B_MAX_JUMP_FRACTION * weight and eq33["fell"] is False,
        ),
        _claim(
            "fig5b_abrupt_jumps",
            "switching the support at once makes visible force and torque jumps",
            {
                "jump_n": abrupt["contact_force_jump_max_n"],
                "fraction_of_mg": abrupt["contact_force_jump_max_n"] / weight,
                "torque_jump_nm": abrupt["torque_jump_max_nm"],
                "eq33_torque_jump_nm": eq33["torque_jump_max_nm"],
            },
            f">= {FIG5B_VISIBLE_JUMP_FRACTION} m g, and torque jump >= 2 x that with Eq. (33)",
            abrupt["contact_force_jump_max_n"] >= FIG5B_VISIBLE_JUMP_FRACTION * weight
            and abrupt["torque_jump_max_nm"] >= 2 * eq33["torque_jump_max_nm"],
        ),
    ]
    notes = [
        f"5a: StemShift with the stem's friction raised to {FIG5A_FRICTION} so that no method slides and all go "
        "through the same motion; the figure is the largest commanded tangential/normal force ratio about the true "
        "surface normals over the ticks with two or more support feet.",
        "StemStand (four feet, 3 s) with the same friction and methods gives the four-feet claim.",
        f"Outside the claims: (29) with the geometric weights alpha_i adapted to the feet's loads (StemWalk's "
        f"controller.foot_weighting: load) needs {load_weights_required:.3f} at most on StemShift, "
        f"{max(load_weights_required, required['min_friction']) / high:.3f} of min(none, min_force) with (30).",
        "5b: StemShift at the stem's friction 0.7 with controller.support_change eq33 and abrupt; jumps after "
        "the first 0.2 s.",
    ]
    return {
        "claims": claims,
        "metrics": {
            "required_mu_max": required,
            "required_mu_mean": mean_required,
            "required_mu_max_standing": standing,
            "ratio_of_maxima": low / high,
            "required_mu_max_min_tangential_load_weights": load_weights_required,
            "ratio_of_maxima_min_tangential_load_weights": max(load_weights_required, required["min_friction"]) / high,
            "support_change": jumps,
            "m_g_n": weight,
            "trials": results,
        },
        "notes": notes,
    }


def _fig7_trials(distance: float = FIG7_DISTANCE) -> dict:
    walk = {"gait": {"distance": distance}}
    return {
        # Fig. 7's simulation: ideal torque sources and the true state; without SEAs the swing legs are torque
        # controlled too (the hybrid mode needs the actuators' position loops).
        "idealized": _scenario_text("FlatWalk", {**walk, "actuators": "ideal", "controller": {"mode": "torque"}}),
        # The SEAs and the hybrid mode, still with the true state: between the two.
        "sea_ground_truth": _scenario_text("FlatWalk", walk),
        # Fig. 7's robot: SEAs, noisy sensors and the state estimator, and a controller model 5 % too heavy.
        "realistic": _scenario_text(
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

    plt = _pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    results = sweep.run(_fig7_trials(distance), out, save_logs=True)
    styles = {"idealized": "b-", "sea_ground_truth": "g--", "realistic": "r:"}
    logs = {key: _logs(out, key) for key, result in results.items() if "error" not in result}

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
    _save(fig, out, "fig7a_base_trajectory.png")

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
    _save(fig, out, "fig7b_swing_foot.png")

    def base(key):
        return logs[key]["state"][4:7] if key in logs else np.full((3, 1), np.nan)

    rms = _rms_difference(base("idealized"), base("realistic"))
    rms_sea = _rms_difference(base("sea_ground_truth"), base("realistic"))
    summary = {
        key: {
            name: result.get(name)
            for name in ("fell", "sim_time_s", "distance_m", "swing_foot_rms_error_m", "base_pos_rms_error_m", "error")
            if name in result
        }
        for key, result in results.items()
    }
    completed = not _failed(results["idealized"]) and not _failed(results["realistic"])
    claims = [
        _claim(
            "fig7a_base_trajectories_agree",
            "the idealized and the realistic simulation of the same controller agree in base trajectory",
            {"rms_m": rms, "realistic_fell": results["realistic"].get("fell"), "rms_sea_ground_truth_m": rms_sea},
            f"RMS difference < {FIG7_MAX_BASE_RMS} m over the whole walk, both complete it",
            completed and rms < FIG7_MAX_BASE_RMS,
        ),
        _claim(
            "fig7b_swing_foot_tracking",
            "the swing feet track their references in both (RMS reported)",
            {key: results[key].get("swing_foot_rms_error_m") for key in ("idealized", "realistic")},
            "reported; both walks complete",
            completed,
        ),
    ]
    notes = [
        f"A {distance} m walk with FlatWalk's gait.",
        "idealized: ideal torque actuators, ground-truth state, exact model (torque mode: the hybrid mode needs "
        "the SEAs' position loops); sea_ground_truth: SEAs and hybrid mode with the true state; realistic: SEAs, "
        f"hybrid mode, noisy sensors and the OC-EKF, controller model mass x {FIG7_MODEL_MASS_SCALE}.",
    ]
    return {"claims": claims, "metrics": {"runs": summary, "base_rms_difference_m": rms}, "notes": notes}


def _stance_slips(times: np.ndarray, foot: np.ndarray, swings: np.ndarray, leg: int) -> list[float]:
    """For each stance of the leg (between its swings, from LANDING_SETTLE after touchdown): the largest
    distance of the foot from where the stance began."""
    own = swings[swings[:, 2] == leg]
    starts = [0.0] + [t1 + LANDING_SETTLE for t1 in own[:, 1]]
    ends = list(own[:, 0]) + [np.inf]
    slips = []
    for start, end in zip(starts, ends, strict=True):
        inside = np.flatnonzero((times >= start) & (times <= end))
        if len(inside) < 2:
            continue
        displacement = foot[inside] - foot[inside[0]]
        slips.append(float(np.max(np.linalg.norm(displacement, axis=1))))
    return slips


def RunFig9(out: str, sweep: Sweep | None = None) -> dict:
    """Fig. 9 (Sec. VIII-C): StemWalk at friction 0.7 with the flat-ground force assumption (world z normals)
    against the surface-normal least squares (29); the left-front foot's position over time for both."""
    from hosc.model.naming import LEGS

    plt = _pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    trials = {
        normals: _scenario_text("StemWalk", {"controller": {"normals": normals}}) for normals in ("flat", "terrain")
    }
    results = sweep.run(trials, out, save_logs=True)
    leg = LEGS.index("LF")
    figures = {}
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    styles = {"flat": "r:", "terrain": "b-"}
    for normals, result in results.items():
        if "error" in result:
            figures[normals] = {"error": result["error"]}
            continue
        logs = _logs(out, normals)
        swings = logs["swings"]
        slips = _stance_slips(logs["t"], logs["feet"][:, leg], swings, leg)
        cycle_end = swings[4 * FIG9_GAIT_CYCLES - 1, 1] if len(swings) >= 4 * FIG9_GAIT_CYCLES else np.inf
        figures[normals] = {
            "fell": result["fell"],
            "fall_time_s": result["sim_time_s"] if result["fell"] else None,
            "two_gait_cycles_end_s": float(cycle_end),
            "lf_slip_per_stance_max_m": max(slips) if slips else None,
            "foot_slip_max_m": result.get("foot_slip_max_m"),
            "distance_m": result.get("distance_m"),
            "distance_planned_m": result.get("distance_planned_m"),
        }
        label = "flat-ground assumption" if normals == "flat" else "surface normals (29)"
        for i, axis in enumerate("xyz"):
            axes[i].plot(logs["t"], logs["feet"][:, leg, i], styles[normals], label=label)
            axes[i].set_ylabel(f"LF foot {axis} [m]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Left-front foot on the tree stem, friction 0.7 (cf. Fig. 9)")
    _save(fig, out, "fig9_left_front_foot.png")

    flat, terrain = figures["flat"], figures["terrain"]
    flat_fails = "error" not in flat and (
        (flat["fell"] and flat["fall_time_s"] <= flat["two_gait_cycles_end_s"])
        or (flat["lf_slip_per_stance_max_m"] or 0.0) > FIG9_FLAT_SLIP
    )
    terrain_walks = (
        "error" not in terrain
        and not terrain["fell"]
        and terrain["distance_m"] >= ROBUSTNESS_MIN_DISTANCE_FRACTION * terrain["distance_planned_m"]
        and terrain["lf_slip_per_stance_max_m"] < FIG9_TERRAIN_SLIP
    )
    claims = [
        _claim(
            "fig9_flat_assumption_fails",
            "with the flat-ground assumption the left-front foot slips or the robot falls within two gait cycles",
            flat,
            f"LF slips > {FIG9_FLAT_SLIP} m in a stance, or falls before the end of the {4 * FIG9_GAIT_CYCLES}th swing",
            flat_fails,
        ),
        _claim(
            "fig9_normals_walk_on",
            "with the surface-normal least squares (29) it walks on along the stem",
            terrain,
            f"no fall, >= 90 % of the planned distance, LF slip < {FIG9_TERRAIN_SLIP} m per stance",
            terrain_walks,
        ),
    ]
    return {"claims": claims, "metrics": {"runs": figures}, "notes": []}


def RobustnessTrials(seeds: int) -> tuple[dict, dict]:
    """Scenario texts and drawn perturbations of the campaign: `seeds` trials per scenario, each with its own
    random seed (sensor noise and the estimator), sensor noise scale, controller model mass, terrain friction
    and (on the stem) stem radius, drawn from a generator seeded by the trial's index."""
    from hosc.scenario import load_scenario

    trials, parameters = {}, {}
    for name in ROBUSTNESS_SCENARIOS:
        nominal = load_scenario(scenario_name=name)
        for k in range(seeds):
            rng = np.random.default_rng([k, list(ROBUSTNESS_SCENARIOS).index(name)])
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
            override = {
                "random_seed": drawn["random_seed"],
                "estimator": "ekf",
                "sensors": {field: getattr(nominal.sensors, field) * noise for field in NOISE_FIELDS},
                "controller": {"model_mass_scale": drawn["model_mass_scale"]},
                "terrain": terrain,
            }
            key = f"{name}_{k:03d}"
            trials[key] = _scenario_text(name, override)
            parameters[key] = drawn
    return trials, parameters


def _succeeded(result: dict) -> bool:
    return not _failed(result) and result.get("distance_m", 0.0) >= ROBUSTNESS_MIN_DISTANCE_FRACTION * result.get(
        "distance_planned_m", np.inf
    )


def RunRobustness(out: str, sweep: Sweep | None = None) -> dict:
    """Monte-Carlo campaign over seeds, sensor noise, +-10 % body mass in the controller model, terrain friction
    and stem radius, with the state estimator in the loop: the success rate of FlatWalk and StemWalk with its
    95 % Wilson interval."""
    plt = _pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    trials, parameters = RobustnessTrials(sweep.seeds)
    results = sweep.run(trials, out)
    rates, claims = {}, []
    fig, axes = plt.subplots(1, len(ROBUSTNESS_SCENARIOS), figsize=(11, 4), squeeze=False)
    for ax, (name, required) in zip(axes[0], ROBUSTNESS_SCENARIOS.items(), strict=True):
        keys = [key for key in trials if key.startswith(f"{name}_")]
        successes = sum(_succeeded(results[key]) for key in keys)
        low, high = WilsonInterval(successes, len(keys))
        rates[name] = {
            "trials": len(keys),
            "successes": successes,
            "success_rate": successes / len(keys) if keys else float("nan"),
            "wilson_95": [low, high],
            "errors": sum("error" in results[key] for key in keys),
        }
        claims.append(
            _claim(
                f"robustness_{name}",
                f"{name} succeeds under the perturbations (no fall, 90 % of the distance)",
                rates[name],
                f"success rate >= {required:.0%} over >= {ROBUSTNESS_MIN_TRIALS} trials",
                rates[name]["success_rate"] >= required and len(keys) >= ROBUSTNESS_MIN_TRIALS,
            )
        )
        masses = [parameters[key]["model_mass_scale"] for key in keys]
        noise = [parameters[key]["sensor_noise_scale"] for key in keys]
        ok = [_succeeded(results[key]) for key in keys]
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
    _save(fig, out, "robustness.png")
    table = {key: {**parameters[key], "success": _succeeded(results[key]), **results[key]} for key in trials}
    notes = [
        f"{sweep.seeds} trials per scenario (--seeds); the estimator (OC-EKF) runs in every trial. Perturbations: "
        f"sensor noise x U{ROBUSTNESS_NOISE_SCALE}, controller model mass x U{ROBUSTNESS_MASS_SCALE}, friction x "
        f"U{ROBUSTNESS_FRICTION_SCALE}, stem radius x U{ROBUSTNESS_STEM_RADIUS_SCALE}.",
    ]
    return {"claims": claims, "metrics": {"success": rates, "trials": table}, "notes": notes}


def ScalingTrials(count: int = SCALING_TRIALS, duration: float = SCALING_DURATION) -> dict:
    return {f"stand_{k:02d}": _scenario_text("Stand", {"simulation_duration": duration}) for k in range(count)}


def RunScaling(out: str, sweep: Sweep | None = None, *, count: int = SCALING_TRIALS) -> dict:
    """The same sweep of `count` short runs with one local worker and with two, one after the other in this run:
    wall times, their ratio, and the machine's load average around each (other work on it slows the second
    worker down)."""
    import shutil

    os.makedirs(out, exist_ok=True)
    trials = ScalingTrials(count)
    timing = {}
    for workers in (1, 2):
        folder = os.path.join(out, f"workers_{workers}")
        shutil.rmtree(folder, ignore_errors=True)  # a measurement, not a result to resume
        load_before = os.getloadavg()[0]
        start = time.perf_counter()
        results = RunSweep(trials, folder, workers=workers, label=f"scaling, {workers} worker(s)")
        timing[workers] = {
            "wall_time_s": time.perf_counter() - start,
            "failed": sum("error" in r for r in results.values()),
            "trial_wall_time_sum_s": sum(r.get("wall_time_s", 0.0) for r in results.values()),
            "load_average_1min_before": load_before,
            "load_average_1min_after": os.getloadavg()[0],
        }
    speedup = timing[1]["wall_time_s"] / timing[2]["wall_time_s"]
    claims = [
        _claim(
            "scaling_two_workers",
            f"a {count}-trial sweep with 2 workers finishes at least {SCALING_MIN_SPEEDUP}x faster than with 1",
            {"speedup": speedup, "wall_1_s": timing[1]["wall_time_s"], "wall_2_s": timing[2]["wall_time_s"]},
            f">= {SCALING_MIN_SPEEDUP}",
            speedup >= SCALING_MIN_SPEEDUP and timing[1]["failed"] == 0 and timing[2]["failed"] == 0,
        )
    ]
    notes = [
        f"{count} Stand runs of {SCALING_DURATION} s simulated each, local worker processes; {os.cpu_count()} "
        "CPUs; the load averages say what else ran on the machine."
    ]
    return {"claims": claims, "metrics": {"timing": timing, "speedup": speedup, "cpus": os.cpu_count()}, "notes": notes}


RUNNERS = {
    "fig4": RunFig4,
    "fig5": RunFig5,
    "fig6": RunFig6,
    "fig7": RunFig7,
    "fig9": RunFig9,
    "robustness": RunRobustness,
    "scaling": RunScaling,
}


def RunExperiment(name: str, out: str, sweep: Sweep) -> dict:
    """Runs one experiment into `out`: results.json (strict JSON), report.md, report.html and the plots."""
    os.makedirs(out, exist_ok=True)
    start = time.perf_counter()
    results = RUNNERS[name](out, sweep)
    results.setdefault("notes", [])
    results["experiment"] = name
    results["wall_time_s"] = time.perf_counter() - start
    WriteJson(os.path.join(out, "results.json"), results)
    WriteReport(name, out, results)
    return results


def RunAll(out: str, sweep: Sweep) -> dict:
    """Every experiment, each into out/<name>, and one index (index.md, index.html) of all their claims."""
    os.makedirs(out, exist_ok=True)
    experiments = {}
    for name in ALL_EXPERIMENTS:
        try:
            experiments[name] = RunExperiment(name, os.path.join(out, name), sweep)
        except Exception as error:  # noqa: BLE001  (one broken experiment does not lose the others)
            experiments[name] = {"claims": [], "error": f"{type(error).__name__}: {error}", "notes": []}
    claims = [{**claim, "experiment": name} for name, result in experiments.items() for claim in result["claims"]]
    results = {
        "claims": claims,
        "metrics": {
            name: {"wall_time_s": r.get("wall_time_s"), "error": r.get("error")} for name, r in experiments.items()
        },
        "notes": [f"{name}: {r['error']}" for name, r in experiments.items() if "error" in r],
        "experiment": "all",
    }
    WriteJson(os.path.join(out, "results.json"), results)
    WriteReport("all", out, results, index=True)
    return results


def _measured(value) -> str:
    def rounded(v):
        if isinstance(v, float):
            return float(f"{v:.4g}")
        if isinstance(v, dict):
            return {k: rounded(x) for k, x in v.items()}
        if isinstance(v, list):
            return [rounded(x) for x in v]
        return v

    from hosc.experiments.sweep import Strict

    return json.dumps(rounded(Strict(value)))


def WriteReport(name: str, out: str, results: dict, *, index: bool = False) -> None:
    """report.md and report.html (index.md and index.html for `all`): the claims table, notes and the plots."""
    claims = results["claims"]
    held = sum(c["holds"] for c in claims)
    columns = (["experiment"] if index else []) + ["claim", "statement", "measured (hosc)", "target", "result"]

    def cells(c):
        row = [c["experiment"]] if index else []
        return row + [
            c["id"],
            c["statement"],
            _measured(c["measured"]),
            c["target"],
            "holds" if c["holds"] else "does not hold",
        ]

    if index:
        images = [
            f"{experiment}/{f}"
            for experiment in dict.fromkeys(c["experiment"] for c in claims)
            for f in sorted(os.listdir(os.path.join(out, experiment)))
            if f.endswith(".png")
        ]
    else:
        images = sorted(f for f in os.listdir(out) if f.endswith(".png"))
    title = "hosc against the paper (Hutter et al., RSS 2012)" if index else f"hosc-experiment {name}"
    summary = f"{held} of {len(claims)} claims hold."
    markdown = [f"# {title}", "", summary, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    markdown += ["| " + " | ".join(str(x).replace("|", "/") for x in cells(c)) + " |" for c in claims]
    markdown += [""] + [f"- {note}" for note in results.get("notes", [])]
    if index:
        markdown += [""] + [f"- [{e}]({e}/report.md)" for e in dict.fromkeys(c["experiment"] for c in claims)]
    markdown += [""] + [f"![{image}]({image})" for image in images] + [""]
    WriteAtomic(os.path.join(out, "index.md" if index else "report.md"), "\n".join(markdown))
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in cells(c)) + "</tr>" for c in claims)
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{summary}</p><table border='1' cellpadding='4'><tr>{head}</tr>{rows}</table>"
        + "".join(f"<p>{html.escape(note)}</p>" for note in results.get("notes", []))
        + "".join(f"<p><img src='{html.escape(image)}'></p>" for image in images)
        + "</body></html>"
    )
    WriteAtomic(os.path.join(out, "index.html" if index else "report.html"), page)
