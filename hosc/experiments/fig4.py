"""Fig. 4 (Sec. VII-C): the base's tracking error during swings against the swing duration, for each swing-leg
compensation of Sec. V."""

import math
import os

from hosc.actuators.sea import SeaParameters
from hosc.experiments.common import Claim, Failed, Pyplot, SaveFigure, ScenarioText, Sweep
from hosc.experiments.fig6 import FIG4_CONTROLLERS

FIG4_DURATIONS = (0.2, 0.4, 0.6, 0.8, 1.0)  # s
FIG4_METHODS = ("none", "measured", "measured_ideal", "estimated", "predicted")


def _every_joint_type(parameters: dict) -> dict:
    return {joint_type: dict(parameters) for joint_type in ("HAA", "HFE", "KFE")}


# Why the compensations add error at slow swings: controlled changes of one link at a time of the loop swing
# torque -> q_dd_k (Eq. 19) -> stance torques -> base -> swing legs, at the sweep's slowest and fastest swings, on
# shorter walks with their own `none` and `predicted` baselines. Each variant is (method, scenario override).
FIG4_DIAGNOSIS = {
    "none": ("none", {}),
    "predicted": ("predicted", {}),
    # The encoders' quantization (14-bit joint, gear encoder), which the spring torque reading inherits.
    "predicted_exact_encoders": (
        "predicted",
        {"sea": _every_joint_type({"joint_encoder_resolution": 1e-9, "gear_encoder_resolution": 1e-9})},
    ),
    # The stance legs' torque loops (about 11 Hz), three times as fast.
    "predicted_torque_loop_3x": (
        "predicted",
        {"sea": _every_joint_type({"torque_gain": 3 * SeaParameters().torque_gain})},
    ),
    # The controller's tick delay halved (800 Hz).
    "predicted_tick_800hz": ("predicted", {"controller": {"period": 0.00125}}),
    # The torque reading: with the springs' dampers' torque, exact, at the drive's sample; and the torque the
    # springs and dampers apply until the next drive step (an ideal sensor one drive period ahead).
    "predicted_sensor_spring_and_damper": ("predicted", {"sea": {"torque_sensor": "spring_and_damper"}}),
    "predicted_sensor_applied": ("predicted", {"sea": {"torque_sensor": "applied"}}),
    # Springs without dampers (d = 0), with and without the compensation.
    "none_no_damper": ("none", {"sea": _every_joint_type({"spring_damping": 0.0})}),
    "predicted_no_damper": ("predicted", {"sea": _every_joint_type({"spring_damping": 0.0})}),
}
FIG4_DIAGNOSIS_DISTANCE = 0.5  # m


def _merge(base: dict, override: dict) -> dict:
    merged = dict(base)
    for key, value in override.items():
        merged[key] = _merge(merged[key], value) if isinstance(value, dict) and key in merged else value
    return merged


def Fig4DiagnosisTrials(durations, variants=tuple(FIG4_DIAGNOSIS), distance: float = FIG4_DIAGNOSIS_DISTANCE):
    trials = {}
    for duration in durations:
        for variant in variants:
            method, override = FIG4_DIAGNOSIS[variant]
            base = {
                "gait": {"swing_duration": duration, "distance": distance, "step_length": 0.125},
                "controller": FIG4_CONTROLLERS[method],
                "simulation_duration": 200.0,
            }
            trials[f"diagnosis_{variant}_{duration:.1f}"] = ScenarioText("FlatWalk", _merge(base, override))
    return trials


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
            trials[f"{method}_{duration:.1f}"] = ScenarioText("FlatWalk", override)
    return trials


def RunFig4(
    out: str,
    sweep: Sweep | None = None,
    *,
    durations=FIG4_DURATIONS,
    methods=FIG4_METHODS,
    distance: float = 2.0,
    diagnosis=tuple(FIG4_DIAGNOSIS),
    diagnosis_durations=None,
    diagnosis_distance: float = FIG4_DIAGNOSIS_DISTANCE,
) -> dict:
    """Fig. 4 (Sec. VII-C): base error during swings against swing duration for the compensations of Sec. V, and
    the diagnosis of its slow-swing floor (the FIG4_DIAGNOSIS variants at diagnosis_durations, by default the
    slowest and the fastest swing; diagnosis=() skips it)."""
    plt = Pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    if diagnosis_durations is None:
        diagnosis_durations = (max(durations), min(durations))
    # Slowest first: the notes speak of the slowest and the fastest.
    diagnosis_durations = tuple(sorted(set(diagnosis_durations), reverse=True))
    trials = Fig4Trials(durations, methods, distance)
    if diagnosis:
        trials.update(Fig4DiagnosisTrials(diagnosis_durations, diagnosis, diagnosis_distance))
    results = sweep.run(trials, out)

    def error(method, duration):
        r = results[f"{method}_{duration:.1f}"]
        if Failed(r):
            return float("nan")
        return r["base_pos_swing_mean_abs_error_m"]

    table = {m: {f"{d:.1f}": error(m, d) for d in durations} for m in methods}
    if methods:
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
        SaveFigure(fig, out, "fig4_compensation.png")

    fast, slow = f"{min(durations):.1f}", f"{max(durations):.1f}"
    compensating = [m for m in methods if m != "none"]

    def reads(*keys):
        """What a claim reads: these trials' base error during swings."""
        return {"trials": {key: results[key] for key in keys}, "figures": ("base_pos_swing_mean_abs_error_m",)}

    claims = []
    if "none" in methods:
        none_fast, none_slow = table["none"][fast], table["none"][slow]
        claims.append(
            Claim(
                "fig4_none_grows",
                "without compensation the error grows for fast swings",
                {"fast": none_fast, "slow": none_slow},
                "fast >= 2 x slow",
                none_fast >= 2 * none_slow,
                **reads(f"none_{fast}", f"none_{slow}"),
            )
        )
        for m in compensating:
            claims.append(
                Claim(
                    f"fig4_{m}_beats_none",
                    f"{m} compensation beats none for fast swings",
                    {m: table[m][fast], "none": none_fast},
                    "none >= 1.5 x " + m,
                    none_fast >= 1.5 * table[m][fast],
                    **reads(f"{m}_{fast}", f"none_{fast}"),
                )
            )
        at_slow = [table[m][slow] for m in methods]
        claims.append(
            Claim(
                "fig4_slow_equal",
                "for slow swings all methods are about equal",
                {m: table[m][slow] for m in methods},
                "within 30 % of each other",
                max(at_slow) <= 1.3 * min(at_slow),
                **reads(*(f"{m}_{slow}" for m in methods)),
            )
        )
    for m in compensating:
        values = list(table[m].values())
        claims.append(
            Claim(
                f"fig4_{m}_flat",
                f"{m}: nearly independent of the swing duration",
                dict(table[m]),
                "varies by less than 50 %",
                max(values) <= 1.5 * min(values),
                **reads(*(f"{m}_{d:.1f}" for d in durations)),
            )
        )
    metrics = {"base_pos_swing_mean_abs_error_m": table, "trials": results}
    notes = []
    if diagnosis:
        metrics["diagnosis"] = _Diagnosis(results, diagnosis, diagnosis_durations)
        notes = _DiagnosisNotes(metrics["diagnosis"], diagnosis_durations, diagnosis_distance)
        if {"measured", "measured_ideal"} <= set(methods):
            notes.append(
                "Eq. (18) (`estimated`) reads the same torques. `measured` (V-B) double-differences the joint "
                f"encoders instead; at {slow} s swings it gives {1000 * table['measured'][slow]:.3f} mm with the "
                f"14-bit encoders and {1000 * table['measured_ideal'][slow]:.3f} mm with exact ones."
            )
        _PlotDiagnosis(plt, out, metrics["diagnosis"], diagnosis, diagnosis_durations, diagnosis_distance)
    return {"claims": claims, "metrics": metrics, "notes": notes}


def _Diagnosis(results: dict, variants, durations) -> dict:
    """Per variant and swing duration: the base error during swings, the swing joints' accelerations and the
    error of the controller's q_dd_k for them, and whether the walk fell."""
    table = {}
    for variant in variants:
        table[variant] = {}
        for duration in durations:
            r = results[f"diagnosis_{variant}_{duration:.1f}"]
            error = None if "error" in r else r.get("base_pos_swing_mean_abs_error_m")
            table[variant][f"{duration:.1f}"] = {
                # NaN for a trial that failed, or fell before any swing.
                "base_error_m": float("nan") if error is None else error,
                "swing_qdd_rms_radps2": r.get("swing_qdd_rms_radps2"),
                "swing_qdd_error_rms_radps2": r.get("swing_qdd_error_rms_radps2"),
                "fell": r.get("fell", True),
            }
    return table


def _mm(entry) -> str:
    if entry is None:
        return "not run"
    text = "no figure" if math.isnan(entry["base_error_m"]) else f"{1000 * entry['base_error_m']:.3f} mm"
    return text + " (fell)" if entry["fell"] else text


def _DiagnosisNotes(table: dict, durations, distance: float) -> list[str]:
    """The diagnosis in words, with its figures. Each conclusion is stated only where the figures show it (a
    change removes the floor if it brings `predicted`'s error down to `none`'s, and leaves it if it stays within
    20 % of `predicted`'s); otherwise the figures alone are given."""
    from hosc.scenario import load_scenario

    sea = load_scenario(scenario_name="FlatWalk").sea
    slow, fast = f"{max(durations):.1f}", f"{min(durations):.1f}"

    def at(variant, duration=slow):
        return table.get(variant, {}).get(duration)

    def walked(entry):
        return entry is not None and not entry["fell"] and not math.isnan(entry["base_error_m"])

    speeds = f"{slow} s swings" if slow == fast else f"{slow} s and {fast} s swings"
    notes = [
        f"Diagnosis of the slow-swing floor ({distance} m walks at {speeds}; the base's error during swings): "
        + "; ".join(
            f"{variant}: {_mm(at(variant))}"
            + ("" if slow == fast else f" at {slow} s, {_mm(at(variant, fast))} at {fast} s")
            for variant in table
        )
        + "."
    ]
    predicted, none = at("predicted"), at("none")
    if not (walked(predicted) and walked(none)):
        return notes
    floor = predicted["base_error_m"] > none["base_error_m"]

    def leaves_floor(entry):
        return walked(entry) and entry["base_error_m"] >= 0.8 * predicted["base_error_m"]

    def removes_floor(entry):
        return walked(entry) and entry["base_error_m"] <= none["base_error_m"]

    error, acceleration = predicted["swing_qdd_error_rms_radps2"], predicted["swing_qdd_rms_radps2"]
    misses = error is not None and acceleration is not None and error > none["swing_qdd_error_rms_radps2"]
    if error is not None and acceleration is not None:
        sentence = (
            f"At {slow} s swings the prediction's q_dd_k misses the swing joints' actual accelerations by "
            f"{error:.1f} rad/s^2 RMS; they are {acceleration:.1f} rad/s^2 RMS themselves, which is what `none`'s "
            f"q_dd_k = 0 misses by ({none['swing_qdd_error_rms_radps2']:.1f})."
        )
        if misses and floor:
            sentence += (
                " Algorithm 1 turns that error into stance torques: the base's error is "
                f"{_mm(predicted)} against none's {_mm(none)}."
            )
        notes.append(sentence)
    candidates = (
        ("the encoders' quantization", "exact encoders", "predicted_exact_encoders"),
        ("the stance legs' torque bandwidth", "stance torque loops three times as fast", "predicted_torque_loop_3x"),
        ("the tick's delay", "the tick at 800 Hz", "predicted_tick_800hz"),
    )
    ran = [(cause, name, at(variant)) for cause, name, variant in candidates if at(variant) is not None]
    if ran:
        figures = ", ".join(f"{name}: {_mm(entry)}" for _, name, entry in ran) + f", against {_mm(predicted)}"
        left = [cause for cause, _, entry in ran if leaves_floor(entry)]
        if floor and len(left) == len(ran):
            notes.append(f"Not set by {' nor by '.join(left)} ({figures}).")
        else:
            notes.append(f"Single changes of the sensing and the loops: {figures}.")
    ruled_out_all = floor and len(ran) == len(candidates) and all(leaves_floor(entry) for _, _, entry in ran)
    damper, applied = at("predicted_sensor_spring_and_damper"), at("predicted_sensor_applied")
    reading_sets_it = floor and removes_floor(applied)
    if reading_sets_it:
        sentence = (
            f"Set by the torque reading: the drives measure the spring's deflection k (phi_g - q) at their "
            f"{1 / sea.period:.0f} Hz sample, blind to the spring damper's torque d (phi_g_dot - q_dot) and one drive "
            "period behind the torque the leg then feels, and the light legs (the knee's "
            f"{sea.KFE.design_link_inertia:g} kg m^2) turn small torque differences into large accelerations. With "
            f"the torque as applied until the next drive step (an ideal sensor one drive period ahead) the base's "
            f"error is {_mm(applied)}, against none's {_mm(none)}"
        )
        if damper is not None:
            sentence += f"; with the dampers' torque added at the sample, {_mm(damper)}" + (
                " (the damper's part alone leaves most of the floor)" if leaves_floor(damper) else ""
            )
        notes.append(sentence + ".")
    no_damper, none_no_damper = at("predicted_no_damper"), at("none_no_damper")
    if (
        walked(none_no_damper)
        and no_damper is not None
        and (no_damper["fell"] or no_damper["base_error_m"] >= 10 * none_no_damper["base_error_m"])
    ):
        notes.append(
            "The compensation closes a loop (swing torque -> q_dd_k -> stance torques -> base -> swing legs' "
            f"springs) that the springs' damping holds stable: without dampers (d = 0) `predicted` gives "
            f"{_mm(no_damper)} while none gives {_mm(none_no_damper)}."
        )
    if reading_sets_it and ruled_out_all and misses:
        notes.append(
            "So the floor is the physics of this sensing chain (light legs on series elastic actuators read at their "
            "drives' rate), not a defect of the controller's arithmetic; the claims above are kept as measured."
        )
    return notes


def _PlotDiagnosis(plt, out: str, table: dict, variants, durations, distance: float) -> None:
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / len(durations)
    for k, duration in enumerate(durations):
        values = [1000 * table[v][f"{duration:.1f}"]["base_error_m"] for v in variants]  # NaN: no bar
        positions = [i + (k - (len(durations) - 1) / 2) * width for i in range(len(variants))]
        ax.bar(positions, values, width, label=f"{duration:.1f} s swings")
    ax.set_xticks(range(len(variants)))
    ax.set_xticklabels([v.replace("predicted_", "pred. ").replace("_", " ") for v in variants], rotation=30, ha="right")
    ax.set_ylabel("mean |base position error| during swing [mm]")
    ax.set_yscale("log")
    ax.set_title(f"The slow-swing floor: one link of the compensation's loop changed at a time ({distance} m walks)")
    ax.legend()
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    SaveFigure(fig, out, "fig4_diagnosis.png")
