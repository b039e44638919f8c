"""Fig. 9 (Sec. VIII-C): walking on the tree stem with the surface normals against the flat-ground assumption."""

import os

import numpy as np

from hosc.experiments.common import (
    WALK_FIGURES,
    WALK_MIN_DISTANCE_FRACTION,
    Claim,
    Pyplot,
    SaveFigure,
    ScenarioText,
    Sweep,
    TrialLogs,
)

# Fig. 9: the stem walk at friction 0.7 with the flat-ground force assumption and with the true normals (29).
FIG9_FLAT_SLIP = 0.05  # m: "slips" (the acceptance's bound)
FIG9_TERRAIN_SLIP = 0.01  # m per stance: "walks on"
FIG9_GAIT_CYCLES = 2
LANDING_SETTLE = 0.05  # s after a touchdown before the stance's slip is measured from the foot's position


def StanceSlips(
    times: np.ndarray, foot: np.ndarray, swings: np.ndarray, leg: int, until: float = np.inf
) -> list[float]:
    """For each stance of the leg (between its swings, from LANDING_SETTLE after touchdown) up to time `until`:
    the largest distance of the foot from where the stance began."""
    own = swings[swings[:, 2] == leg]
    starts = [0.0] + [t1 + LANDING_SETTLE for t1 in own[:, 1]]
    ends = [min(end, until) for end in [*own[:, 0], np.inf]]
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

    plt = Pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    trials = {
        normals: ScenarioText("StemWalk", {"controller": {"normals": normals}}) for normals in ("flat", "terrain")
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
        logs = TrialLogs(out, normals)
        swings = logs["swings"]
        # With the flat-ground assumption the robot "fails after one full step sequence" (Fig. 9): that walk is
        # judged over its first two gait cycles (four swings each), to the end of the eighth swing.
        cycles_end = swings[4 * FIG9_GAIT_CYCLES - 1, 1] if len(swings) >= 4 * FIG9_GAIT_CYCLES else float("nan")
        feet = logs["feet"][:, leg]
        within = StanceSlips(logs["t"], feet, swings, leg, until=cycles_end)
        slips = StanceSlips(logs["t"], feet, swings, leg)
        figures[normals] = {
            "fell": result.get("fell"),
            "fall_time_s": result.get("sim_time_s", float("nan")) if result.get("fell") else None,
            "two_gait_cycles_end_s": float(cycles_end),
            "lf_slip_within_two_cycles_max_m": max(within) if within else float("nan"),
            "lf_slip_per_stance_max_m": max(slips) if slips else float("nan"),
            "foot_slip_max_m": result.get("foot_slip_max_m"),
            # NaN where the trial has none: the claim then fails, naming it.
            "distance_m": result.get("distance_m", float("nan")),
            "distance_planned_m": result.get("distance_planned_m", float("nan")),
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
    SaveFigure(fig, out, "fig9_left_front_foot.png")
    return {"claims": _Fig9Claims(results, figures), "metrics": {"runs": figures}, "notes": []}


def _Fig9Claims(results: dict, figures: dict) -> list:
    """Fig. 9's claims from each walk's figures; the flat-ground walk's fall is what its claim may measure."""
    flat, terrain = figures["flat"], figures["terrain"]
    if "error" in flat:
        flat_measured, flat_fails = {}, False
    else:
        read = ("fell", "fall_time_s", "two_gait_cycles_end_s", "lf_slip_within_two_cycles_max_m")
        flat_measured = {key: flat[key] for key in read}
        fell_early = flat["fell"] and flat["fall_time_s"] <= flat["two_gait_cycles_end_s"]
        flat_fails = fell_early or flat["lf_slip_within_two_cycles_max_m"] > FIG9_FLAT_SLIP
    if "error" in terrain:
        terrain_measured, terrain_walks = {}, False
    else:
        terrain_measured = {
            key: terrain[key] for key in ("fell", "lf_slip_per_stance_max_m", "distance_m", "distance_planned_m")
        }
        terrain_walks = (
            terrain["distance_m"] >= WALK_MIN_DISTANCE_FRACTION * terrain["distance_planned_m"]
            and terrain["lf_slip_per_stance_max_m"] < FIG9_TERRAIN_SLIP
        )
    return [
        Claim(
            "fig9_flat_assumption_fails",
            "with the flat-ground assumption the left-front foot slips or the robot falls within two gait cycles",
            flat_measured,
            f"LF slips > {FIG9_FLAT_SLIP} m in a stance, or the robot falls, before the end of the "
            f"{4 * FIG9_GAIT_CYCLES}th swing",
            flat_fails,
            trials={"flat": results["flat"]},
            may_fall=True,
        ),
        Claim(
            "fig9_normals_walk_on",
            "with the surface-normal least squares (29) it walks on along the stem",
            terrain_measured,
            f"no fall, >= 90 % of the planned distance, LF slip < {FIG9_TERRAIN_SLIP} m per stance over the walk",
            terrain_walks,
            trials={"terrain": results["terrain"]},
            figures=WALK_FIGURES,
        ),
    ]
