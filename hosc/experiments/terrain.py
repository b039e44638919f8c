"""The force methods on terrain: the static walk over a slope, a staircase and a rough field, with (29) on the
true surface normals, (29) under the flat-ground assumption and (30), over seeds.

The paper motivates the surface-normal distribution with rough terrain ("For walking in rough terrain it becomes
very important to align all contact forces with the local surface normal directions") and shows it on the tree
stem only. Here each terrain kind is walked by FlatWalk's gait on ground truth, once per seed and method; a seed
draws the terrain's friction (+-10 % about 0.8) and, on the rough field, the field itself (rough_seed). Measured
per trial: success (no fall and 90 % of the planned distance), the largest slip of a foot within one stance
(the simulator's slip speed, integrated) and the largest friction ratio the commanded forces needed about the
true normals.
"""

import os

import numpy as np

from hosc.experiments.common import (
    MIN_TRIALS_OVER_SEEDS,
    WALK_FIGURES,
    Claim,
    Failed,
    Pyplot,
    SaveFigure,
    ScenarioText,
    Sweep,
    TrialsSummary,
    TrialsTable,
)

# The courses: the scenarios that walk each terrain kind (FlatWalk's gait, started 0.5-0.6 m ahead of the robot on
# level ground), with the force method and the friction of each trial over theirs.
TERRAIN_COURSES = {"slope": "SlopeWalk", "steps": "StepsWalk", "rough": "RoughWalk"}
# The force methods compared. (29) keeps the forces within the torque limits and every support foot pressing, and
# weights the feet by their loads (foot_weighting: load), which on the rough field keeps an unloading foot's
# tangential force falling with its normal force; (30) is the paper's program, with FlatWalk's other settings (the
# course's min_normal_force holds for every method).
_PRESSING_WITHIN_LIMITS = {"foot_weighting": "load", "unilateral": True, "limit_torques": True}
TERRAIN_METHODS = {
    "true_normals": {"force_method": "min_tangential", "normals": "terrain", **_PRESSING_WITHIN_LIMITS},
    "flat_normals": {"force_method": "min_tangential", "normals": "flat", **_PRESSING_WITHIN_LIMITS},
    "min_friction": {
        "force_method": "min_friction",
        "normals": "terrain",
        "foot_weighting": "fixed",
        "unilateral": False,
        "limit_torques": False,
    },
}
TERRAIN_FRICTION = 0.8
TERRAIN_FRICTION_SCALE = (0.9, 1.1)
TERRAIN_REQUIRED_SUCCESS = 0.9  # the success rate the walks must reach on every kind (RoughWalk's target)


def TerrainTrials(seeds: int) -> tuple[dict, dict]:
    """Scenario texts and drawn parameters: `seeds` trials per terrain kind and force method; the k-th trial of
    every method on a kind walks the same terrain at the same friction (paired comparisons)."""
    trials, parameters = {}, {}
    for kind, scenario_name in TERRAIN_COURSES.items():
        for k in range(seeds):
            rng = np.random.default_rng([k, list(TERRAIN_COURSES).index(kind), 20])
            friction = TERRAIN_FRICTION * float(rng.uniform(*TERRAIN_FRICTION_SCALE))
            terrain = {"friction": friction}
            if kind == "rough":
                terrain["rough_seed"] = k
            for method, controller in TERRAIN_METHODS.items():
                override = {"random_seed": 1000 + k, "terrain": terrain, "controller": controller}
                key = f"{kind}_{method}_{k:03d}"
                trials[key] = ScenarioText(scenario_name, override)
                parameters[key] = {"kind": kind, "method": method, "seed": k, "friction": friction}
    return trials, parameters


def SummarizeTerrain(results: dict, parameters: dict) -> tuple[dict, list]:
    """Per kind and method: the trials' figures (TrialsSummary: success rate with its 95 % Wilson interval, the
    per-stance slips and required friction over the trials that did not fall, ...); and the claims."""
    summary, claims = {}, []
    for kind in TERRAIN_COURSES:
        summary[kind] = {}
        for method in TERRAIN_METHODS:
            keys = [key for key, p in parameters.items() if p["kind"] == kind and p["method"] == method]
            summary[kind][method] = TrialsSummary(results, keys)
        true = summary[kind]["true_normals"]
        seeds = {key: p for key, p in parameters.items() if p["kind"] == kind and p["method"] == "true_normals"}
        claims.append(
            Claim(
                f"terrain_{kind}_walks",
                f"the walk over the {kind} course with (29) on the true normals succeeds (no fall, 90 % of the "
                "distance)",
                {key: true[key] for key in ("trials", "successes", "success_rate", "wilson_95")},
                f"success rate >= {TERRAIN_REQUIRED_SUCCESS:.0%} over >= {MIN_TRIALS_OVER_SEEDS} trials",
                true["success_rate"] >= TERRAIN_REQUIRED_SUCCESS,
                trials={key: results[key] for key in seeds},
                figures=WALK_FIGURES,
                may_fall=True,
                seeds=len(seeds),
            )
        )
        # Paired over the seeds both walked: the true normals' largest stance slip against the flat assumption's.
        paired = {key: f"{kind}_flat_normals_{p['seed']:03d}" for key, p in seeds.items()}
        pairs = [
            (results[true_key].get("foot_slip_max_m", np.nan), results[flat_key].get("foot_slip_max_m", np.nan))
            for true_key, flat_key in paired.items()
            if not Failed(results[true_key]) and not Failed(results[flat_key])
        ]
        smaller = sum(a < b for a, b in pairs)
        claims.append(
            Claim(
                f"terrain_{kind}_normals_slip_less",
                f"on the {kind} course the true normals slip less than the flat-ground assumption (largest "
                "per-stance slip, paired by seed over the trials where neither fell)",
                {"pairs": len(pairs), "true_normals_smaller": smaller},
                f"smaller in more than half of >= {MIN_TRIALS_OVER_SEEDS} pairs",
                smaller > len(pairs) / 2,
                trials={key: results[key] for pair in paired.items() for key in pair},
                figures=("foot_slip_max_m",),
                may_fall=True,
                seeds=len(pairs),
            )
        )
    return summary, claims


def RunTerrain(out: str, sweep: Sweep | None = None) -> dict:
    """Each terrain kind with each force method over `sweep.seeds` seeds: success rates, slips and required
    friction, a plot and the claims."""
    plt = Pyplot()
    sweep = sweep if sweep is not None else Sweep()
    os.makedirs(out, exist_ok=True)
    trials, parameters = TerrainTrials(sweep.seeds)
    results = sweep.run(trials, out)
    summary, claims = SummarizeTerrain(results, parameters)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / len(TERRAIN_METHODS)
    x = np.arange(len(TERRAIN_COURSES))
    for m, method in enumerate(TERRAIN_METHODS):
        rates = [summary[kind][method]["success_rate"] for kind in TERRAIN_COURSES]
        errors = np.array(
            [
                [rate - summary[kind][method]["wilson_95"][0], summary[kind][method]["wilson_95"][1] - rate]
                for kind, rate in zip(TERRAIN_COURSES, rates, strict=True)
            ]
        ).T
        axes[0].bar(x + (m - 1) * width, rates, width, yerr=errors, capsize=3, label=method)
        slips = [1e3 * summary[kind][method]["slip_median_m"] for kind in TERRAIN_COURSES]
        axes[1].bar(x + (m - 1) * width, slips, width, label=method)
    for ax, label in zip(axes, ("success rate (95 % Wilson)", "median largest stance slip [mm]"), strict=True):
        ax.set_xticks(x, list(TERRAIN_COURSES))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    axes[0].set_ylim(0.0, 1.05)
    SaveFigure(fig, out, "terrain.png")
    table = TrialsTable(parameters, results)
    notes = [
        f"{sweep.seeds} trials per terrain kind and force method (--seeds), FlatWalk's gait on ground truth; "
        f"friction {TERRAIN_FRICTION} x U{TERRAIN_FRICTION_SCALE} per seed, the rough field drawn from the seed. "
        "Slip and required friction are over the trials that did not fall; required_mu_unbounded counts those whose "
        "forces pulled on the ground at some tick.",
    ]
    return {"claims": claims, "metrics": {"summary": summary, "trials": table}, "notes": notes}
