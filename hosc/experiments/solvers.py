"""The two formulations of the controller: the cascade (Algorithm 1, then the force distribution of Sec. VI) against
the contact-constrained hierarchy hqp (docs/hqp.md), on every walking scenario, on the robustness campaign's draws
and on FlatWalk and StemWalk with less friction.

Each trial runs once per formulation, with nothing else changed: the walking scenarios of models/scenarios.yaml
(plan kind walk) on ground truth; the robustness campaign's draws (RobustnessDraw: `seeds` per scenario, the state
estimator in the loop), and RoughWalk's draw 44 whatever `seeds` is; FlatWalk with controller.mu_safety 0.4, on
friction 0.4 with that bound, and FlatWalk and StemWalk on friction 0.5. Measured per trial: falls, the largest
slip of a foot within one stance, the largest friction ratio the commanded forces needed (required_mu_max) and the
one the simulator's contacts had (friction_ratio_max, and over the loaded contacts friction_ratio_loaded_max), the
ticks with saturated torques, the controller's tick time, and hqp's counts of bounded levels, relaxed ticks and
failed QPs. The claims are the targets set for hqp:
what hqp must do where the cascade's limits after the fact are not enough.
"""

import os

import numpy as np

from hosc.experiments.common import (
    HQP_COUNTS,
    WALK_FIGURES,
    Claim,
    CourseFigures,
    Pyplot,
    SaveFigure,
    ScenarioText,
    Sweep,
    TrialsSummary,
    TrialsTable,
    WalkedTheCourse,
)
from hosc.experiments.robustness import ROBUSTNESS_SCENARIOS, RobustnessDraw, RobustnessTrials

# Walking scenarios left out, with why: Teleop and TrotTeleop wait 600 s for a hand's speed commands and step in
# place without them (their gaits are FlatWalk's and Trot's, which are walked).
SOLVERS_LEFT_OUT = {
    "Teleop": "600 s of stepping in place, waiting for a hand's speed commands",
    "TrotTeleop": "600 s of trotting in place, waiting for a hand's speed commands",
}
# The bound on the commanded friction ratio in the low-friction trials (controller.mu_safety), and those trials:
# name -> (scenario, what is changed in it besides the formulation).
SOLVERS_MU_SAFETY = 0.4
SOLVERS_VARIANTS = {
    "FlatWalk_mu_safety_0.4": ("FlatWalk", {"controller": {"mu_safety": SOLVERS_MU_SAFETY}}),
    "FlatWalk_friction_0.4": (
        "FlatWalk",
        {"terrain": {"friction": 0.4}, "controller": {"mu_safety": SOLVERS_MU_SAFETY}},
    ),
    "FlatWalk_friction_0.5": ("FlatWalk", {"terrain": {"friction": 0.5}}),
    "StemWalk_friction_0.5": ("StemWalk", {"terrain": {"friction": 0.5}}),
}
# The targets set for hqp (issue #32):
# - at mu_safety 0.4 the simulator's contacts need at most this friction ratio (the commanded 0.4 and what the
#   compliant contacts, the late feet and the torque limits' clipping add to it); friction_ratio_loaded_max is
#   shown beside it: the touchdowns' impacts, which press a few newtons before the controller loads the foot,
#   reach the contact's own friction coefficient whatever is commanded;
SOLVERS_FRICTION_RATIO_BOUND = 0.45
# - on friction 0.4 at that bound a foot slides at most this far within one stance [m];
SOLVERS_SLIP_BOUND = 0.002
# - the robustness campaign's RoughWalk draw 44 walks, and RoughWalk's campaign over this many draws succeeds at
#   least at this rate (99 of 100).
SOLVERS_ROUGH_DRAW = 44
SOLVERS_CAMPAIGN_TRIALS = 100
SOLVERS_CAMPAIGN_RATE = 0.99


def WalkingScenarios() -> tuple[str, ...]:
    """The named scenarios whose plan is a walk, in the file's order, but SOLVERS_LEFT_OUT."""
    from hosc.scenario import default_scenario_file, load_scenario, scenario_names

    names = scenario_names(default_scenario_file())
    return tuple(
        name for name in names if name not in SOLVERS_LEFT_OUT and load_scenario(scenario_name=name).plan.kind == "walk"
    )


def _with_formulation(override: dict, formulation: str) -> dict:
    return {**override, "controller": {**override.get("controller", {}), "formulation": formulation}}


def SolversTrials(seeds: int, campaigns: tuple | None = None) -> tuple[dict, dict]:
    """Scenario texts and what each trial is: `{scenario}_{formulation}` for the walking scenarios,
    `{variant}_{formulation}` for SOLVERS_VARIANTS, `{scenario}_{k:03d}_{formulation}` for the robustness draws
    (the campaign's trial of that key walked with that formulation), `seeds` per scenario and RoughWalk's draw
    SOLVERS_ROUGH_DRAW; the draws of the `campaigns` scenarios only (all of ROBUSTNESS_SCENARIOS by default), draw
    SOLVERS_ROUGH_DRAW whatever they are."""
    from hosc.control.config import FORMULATIONS
    from hosc.scenario import load_scenario

    trials, parameters = {}, {}
    walks = WalkingScenarios()
    for formulation in FORMULATIONS:
        for name in walks:
            key = f"{name}_{formulation}"
            trials[key] = ScenarioText(name, _with_formulation({}, formulation))
            parameters[key] = {"set": "walk", "scenario": name, "formulation": formulation}
        for variant, (name, override) in SOLVERS_VARIANTS.items():
            key = f"{variant}_{formulation}"
            trials[key] = ScenarioText(name, _with_formulation(override, formulation))
            parameters[key] = {"set": "variant", "scenario": name, "variant": variant, "formulation": formulation}
        campaign, drawn = RobustnessTrials(seeds, {"formulation": formulation}, campaigns)
        if SOLVERS_ROUGH_DRAW >= seeds or (campaigns is not None and "RoughWalk" not in campaigns):
            draw = f"RoughWalk_{SOLVERS_ROUGH_DRAW:03d}"
            nominal = load_scenario(scenario_name="RoughWalk")
            campaign[draw], drawn[draw] = RobustnessDraw(
                "RoughWalk", SOLVERS_ROUGH_DRAW, nominal, {"formulation": formulation}
            )
        for draw, text in campaign.items():
            key = f"{draw}_{formulation}"
            name, k = draw.rsplit("_", 1)
            trials[key] = text
            parameters[key] = {
                "set": "campaign" if int(k) < seeds and (campaigns is None or name in campaigns) else "draw",
                "scenario": name,
                "draw": int(k),
                "formulation": formulation,
                **drawn[draw],
            }
    return trials, parameters


def SolversGroups(parameters: dict) -> dict:
    """The trials by group and formulation: each walking scenario and variant alone, each scenario's campaign draws
    together (`campaign_{scenario}`), and RoughWalk's draw SOLVERS_ROUGH_DRAW alone as well."""
    groups = {}
    for key, p in parameters.items():
        if p["set"] in ("walk", "variant"):
            names = [p.get("variant", p["scenario"])]
        else:
            names = [f"campaign_{p['scenario']}"] if p["set"] == "campaign" else []
            if p["scenario"] == "RoughWalk" and p["draw"] == SOLVERS_ROUGH_DRAW:
                names.append(f"RoughWalk_draw_{SOLVERS_ROUGH_DRAW:03d}")
        for name in names:
            groups.setdefault(name, {}).setdefault(p["formulation"], []).append(key)
    return groups


def _walk(result: dict) -> dict:
    """What a claim shows of one walk: whether it walked the course, fell or failed, and its figures."""
    figures = (
        *CourseFigures(result),
        "foot_slip_max_m",
        "required_mu_max",
        "friction_ratio_max",
        "friction_ratio_loaded_max",
    )
    shown = {"walked": WalkedTheCourse(result), **{name: result.get(name) for name in ("fell", "error", *figures)}}
    return {name: value for name, value in shown.items() if value is not None}


def _within(result: dict, name: str, bound: float) -> bool:
    """Whether the trial's figure is a number at most `bound` (not when it is missing, null or NaN)."""
    value = result.get(name)
    return isinstance(value, int | float) and value <= bound


def SolversClaims(results: dict, parameters: dict) -> list:
    """The targets set for hqp, each read off the hqp trials (with the cascade's figures beside them)."""

    def hqp_claim(claim_id: str, statement: str, variant: str, target: str, holds, figures: tuple) -> dict:
        key = f"{variant}_hqp"
        measured = {"hqp": _walk(results[key]), "cascade": _walk(results[f"{variant}_cascade"])}
        return Claim(
            claim_id, statement, measured, target, holds(results[key]), trials={key: results[key]}, figures=figures
        )

    def walks(claim_id: str, statement: str, variant: str) -> dict:
        statement += " walks the course with hqp (no fall, 90 % of the distance); the cascade's walk beside it"
        return hqp_claim(claim_id, statement, variant, "walks the course", WalkedTheCourse, WALK_FIGURES)

    draw = f"RoughWalk_{SOLVERS_ROUGH_DRAW:03d}"
    claims = [
        walks(
            f"solvers_hqp_RoughWalk_draw_{SOLVERS_ROUGH_DRAW:03d}_walks",
            f"the robustness campaign's RoughWalk draw {SOLVERS_ROUGH_DRAW} (trial {draw})",
            draw,
        )
    ]
    keys = [k for k, p in parameters.items() if p["set"] == "campaign" and p["scenario"] == "RoughWalk"]
    by_formulation = {
        formulation: [k for k in keys if parameters[k]["formulation"] == formulation]
        for formulation in ("hqp", "cascade")
    }
    summary = {
        formulation: {
            name: value
            for name, value in TrialsSummary(results, group).items()
            if name in ("trials", "successes", "success_rate", "wilson_95")
        }
        for formulation, group in by_formulation.items()
    }
    claims.append(
        Claim(
            "solvers_hqp_RoughWalk_campaign",
            "RoughWalk's robustness campaign walked with hqp succeeds (no fall, 90 % of the distance)",
            summary,
            f"success rate >= {SOLVERS_CAMPAIGN_RATE:.0%} over >= {SOLVERS_CAMPAIGN_TRIALS} trials "
            f"(at least {round(SOLVERS_CAMPAIGN_RATE * SOLVERS_CAMPAIGN_TRIALS)} of {SOLVERS_CAMPAIGN_TRIALS})",
            summary["hqp"]["success_rate"] >= SOLVERS_CAMPAIGN_RATE,
            trials={k: results[k] for k in by_formulation["hqp"]},
            figures=WALK_FIGURES,
            may_fall=True,
            seeds=len(by_formulation["hqp"]),
            min_trials=SOLVERS_CAMPAIGN_TRIALS,
        )
    )
    claims.append(
        hqp_claim(
            "solvers_hqp_FlatWalk_mu_safety_0.4_friction",
            f"FlatWalk with hqp and controller.mu_safety {SOLVERS_MU_SAFETY} commands at most that friction ratio, "
            f"and its contacts in the simulator need at most {SOLVERS_FRICTION_RATIO_BOUND}",
            "FlatWalk_mu_safety_0.4",
            f"required_mu_max <= {SOLVERS_MU_SAFETY} and friction_ratio_max <= {SOLVERS_FRICTION_RATIO_BOUND}",
            lambda result: (
                _within(result, "required_mu_max", SOLVERS_MU_SAFETY)
                and _within(result, "friction_ratio_max", SOLVERS_FRICTION_RATIO_BOUND)
            ),
            ("required_mu_max", "friction_ratio_max"),
        )
    )
    claims.append(
        hqp_claim(
            "solvers_hqp_FlatWalk_friction_0.4_slip",
            f"FlatWalk with hqp at controller.mu_safety {SOLVERS_MU_SAFETY} on terrain friction 0.4 walks the course "
            f"with at most {1e3 * SOLVERS_SLIP_BOUND:.0f} mm of slip of a foot within one stance",
            "FlatWalk_friction_0.4",
            f"walks the course and foot_slip_max_m <= {SOLVERS_SLIP_BOUND}",
            lambda result: WalkedTheCourse(result) and _within(result, "foot_slip_max_m", SOLVERS_SLIP_BOUND),
            (*WALK_FIGURES, "foot_slip_max_m"),
        )
    )
    for name in ("FlatWalk", "StemWalk"):
        claims.append(
            walks(f"solvers_hqp_{name}_friction_0.5_walks", f"{name} on terrain friction 0.5", f"{name}_friction_0.5")
        )
    return claims


def _cell(values: list, scale: float = 1.0, digits: int = 2) -> str:
    """Figures as `a / b` (a dash for one that is missing or not finite)."""
    return " / ".join(
        f"{scale * v:.{digits}f}" if isinstance(v, int | float) and np.isfinite(v) else "-" for v in values
    )


SOLVERS_TABLE_COLUMNS = (
    "group",
    "formulation",
    "runs",
    "falls",
    "walked",
    "slip median / max [mm]",
    "required mu median / max",
    "friction ratio max / loaded",
    "saturated ticks median / max",
    "tick median / p99 max [us]",
    "hqp bounded / relaxed ticks / failed QPs",
)


def SolversTable(summary: dict) -> dict:
    """The figures of every group and formulation as a table for the reports."""
    rows = []
    for group, formulations in summary.items():
        for formulation, s in formulations.items():
            rows.append(
                [
                    group,
                    formulation,
                    str(s["trials"]),
                    str(s["falls"] + s["errors"]) + (f" ({s['errors']} failed)" if s["errors"] else ""),
                    str(s["successes"]),
                    _cell([s["slip_median_m"], s["slip_max_m"]], 1e3, 1),
                    _cell([s["required_mu_median"], s["required_mu_max"]])
                    + (f" ({s['required_mu_unbounded']} unbounded)" if s["required_mu_unbounded"] else ""),
                    _cell([s["friction_ratio_max"], s["friction_ratio_loaded_max"]]),
                    _cell([s["torque_saturated_ticks_median"], s["torque_saturated_ticks_max"]], digits=0),
                    _cell([s["tick_median_us"], s["tick_p99_max_us"]], digits=0),
                    " / ".join(str(s[name]) for name in HQP_COUNTS),
                ]
            )
    return {
        "title": "Figures per group of trials and formulation",
        "columns": list(SOLVERS_TABLE_COLUMNS),
        "rows": rows,
    }


def _plot(summary: dict, out: str) -> None:
    """Per single walk (scenario or variant) and formulation: the largest stance slip, the required friction and
    the tick time (falls marked); per campaign scenario: the success rates with their Wilson intervals."""
    from hosc.control.config import FORMULATIONS

    plt = Pyplot()
    walks = [group for group in summary if not group.startswith("campaign_")]
    campaigns = [group for group in summary if group.startswith("campaign_")]
    fig, axes = plt.subplots(2, 2, figsize=(14, 8))
    width = 0.8 / len(FORMULATIONS)
    x = np.arange(len(walks))
    panels = (
        (axes[0, 0], "slip_max_m", 1e3, "largest stance slip [mm]"),
        (axes[0, 1], "required_mu_max", 1.0, "required friction (commanded)"),
        (axes[1, 0], "tick_median_us", 1.0, "controller tick, median [us]"),
    )
    for m, formulation in enumerate(FORMULATIONS):
        offset = (m - (len(FORMULATIONS) - 1) / 2) * width
        for ax, figure, scale, label in panels:
            values = [scale * summary[group][formulation][figure] for group in walks]
            ax.bar(x + offset, np.nan_to_num(values), width, label=formulation)
            for i, group in enumerate(walks):
                if summary[group][formulation]["falls"] + summary[group][formulation]["errors"]:
                    ax.text(
                        x[i] + offset,
                        0.02,
                        "fell",
                        rotation=90,
                        ha="center",
                        va="bottom",
                        fontsize=7,
                        transform=ax.get_xaxis_transform(),
                    )
            ax.set_xticks(x, walks, rotation=45, ha="right", fontsize=7)
            ax.set_ylabel(label)
        rates = [summary[group][formulation]["success_rate"] for group in campaigns]
        errors = (
            np.array(
                [
                    [
                        rate - summary[group][formulation]["wilson_95"][0],
                        summary[group][formulation]["wilson_95"][1] - rate,
                    ]
                    for group, rate in zip(campaigns, rates, strict=True)
                ]
            )
            .reshape(-1, 2)
            .T
        )
        c = np.arange(len(campaigns))
        axes[1, 1].bar(c + offset, rates, width, yerr=errors, capsize=3, label=formulation)
        axes[1, 1].set_xticks(c, [group.removeprefix("campaign_") for group in campaigns])
    axes[1, 1].set_ylim(0.0, 1.05)
    axes[1, 1].set_ylabel("robustness draws walked (95 % Wilson)")
    for ax in axes.flat:
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    SaveFigure(fig, out, "solvers.png")


def RunSolvers(out: str, sweep: Sweep | None = None) -> dict:
    """Every trial of SolversTrials with each formulation: the figures per group, a table and a plot, and the
    claims."""
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    campaigns = tuple(ROBUSTNESS_SCENARIOS) if sweep.campaigns is None else tuple(sweep.campaigns)
    trials, parameters = SolversTrials(sweep.seeds, campaigns)
    results = sweep.run(trials, out)
    groups = SolversGroups(parameters)
    summary = {
        group: {formulation: TrialsSummary(results, keys) for formulation, keys in by_formulation.items()}
        for group, by_formulation in groups.items()
    }
    claims = SolversClaims(results, parameters)
    _plot(summary, out)
    table = TrialsTable(parameters, results)
    notes = [
        f"Each trial once with each formulation: the walking scenarios on ground truth (all with plan kind walk but "
        f"{', '.join(f'{name}: {why}' for name, why in SOLVERS_LEFT_OUT.items())}); the robustness campaign's draws "
        f"({sweep.seeds} per scenario of {', '.join(campaigns)}, --seeds and --campaigns) with the state estimator, "
        f"and RoughWalk's draw {SOLVERS_ROUGH_DRAW}; "
        + "; ".join(f"{variant}: {override}" for variant, (_, override) in SOLVERS_VARIANTS.items())
        + ".",
        "walked: no fall and 90 % of the planned distance (TurnInPlace and SideStep plan no distance along x, so "
        "their walks are judged by their falls). Slip, required friction and friction ratio are over the trials "
        "that did not fall; saturated ticks, tick times and hqp's counts over every trial that ran (hqp's counts "
        "summed).",
    ]
    return {
        "claims": claims,
        "metrics": {"summary": summary, "trials": table},
        "tables": [SolversTable(summary)],
        "notes": notes,
    }
