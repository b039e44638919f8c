"""Fig. 4 (Sec. VII-C): the base's tracking error during swings against the swing duration, for each swing-leg
compensation of Sec. V."""

import os

from hosc.experiments.common import Claim, Failed, Pyplot, SaveFigure, ScenarioText, Sweep
from hosc.experiments.fig6 import FIG4_CONTROLLERS

FIG4_DURATIONS = (0.2, 0.4, 0.6, 0.8, 1.0)  # s
FIG4_METHODS = ("none", "measured", "measured_ideal", "estimated", "predicted")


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
    out: str, sweep: Sweep | None = None, *, durations=FIG4_DURATIONS, methods=FIG4_METHODS, distance: float = 2.0
) -> dict:
    """Fig. 4 (Sec. VII-C): base error during swings against swing duration for the compensations of Sec. V."""
    plt = Pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    results = sweep.run(Fig4Trials(durations, methods, distance), out)

    def error(method, duration):
        r = results[f"{method}_{duration:.1f}"]
        if Failed(r):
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
    SaveFigure(fig, out, "fig4_compensation.png")

    fast, slow = f"{min(durations):.1f}", f"{max(durations):.1f}"
    compensating = [m for m in methods if m != "none"]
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
            )
        )
    for m in compensating:
        values = list(table[m].values())
        claims.append(
            Claim(
                f"fig4_{m}_flat",
                f"{m}: nearly independent of the swing duration",
                {"min": min(values), "max": max(values)},
                "varies by less than 50 %",
                max(values) <= 1.5 * min(values),
            )
        )
    return {"claims": claims, "metrics": {"base_pos_swing_mean_abs_error_m": table, "trials": results}}
