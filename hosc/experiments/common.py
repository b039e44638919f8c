"""What every experiment shares: how it runs its trials (Sweep), claims, plots and the trials' logs."""

import dataclasses as dc
import json
import math
import os

import numpy as np

from hosc.experiments.sweep import RunSweep

EXPERIMENTS = (
    "speed",
    "fig4",
    "fig5",
    "fig6",
    "fig7",
    "fig9",
    "robustness",
    "terrain",
    "solvers",
    "trot",
    "scaling",
    "all",
)
# What `all` runs, in this order: speed first, on a machine the sweeps have not loaded yet; scaling last (both
# measure the machine, not the paper). terrain, solvers and trot are not in it: they go beyond the paper, and at the
# default --seeds their 360, 264 and 94 walks take hours on two cores (run each on its own; with fewer --seeds than
# their claims over seeds need they give their figures, and those claims fail for too few trials).
ALL_EXPERIMENTS = ("speed", "fig4", "fig5", "fig6", "fig7", "fig9", "robustness", "scaling")
# The experiments that reproduce the paper's figures: their outcomes are the paper's claims. The others (robustness,
# terrain, solvers, scaling) go beyond the paper and are counted apart.
PAPER_FIGURES = ("fig4", "fig5", "fig6", "fig7", "fig9")
GRAVITY = 9.81  # m/s^2
# A claim over seeds (a success rate, a paired comparison) reads at least this many trials, the rule of the
# robustness campaign; also the default --seeds.
MIN_TRIALS_OVER_SEEDS = 40


@dc.dataclass
class Sweep:
    """How an experiment runs its trials: `workers` local processes, or on the Dask `client` if given."""

    workers: int = 1
    client: object = None
    # Monte-Carlo trials per scenario (robustness, and solvers per formulation) or course and method (terrain)
    seeds: int = MIN_TRIALS_OVER_SEEDS
    # The robustness scenarios whose campaigns solvers runs (None: every one of ROBUSTNESS_SCENARIOS)
    campaigns: tuple | None = None
    # The trials its sweeps were given and those of them already finished in their folders (resumed, not run).
    counts: dict = dc.field(default_factory=lambda: {"trials": 0, "resumed": 0})

    def run(self, trials: dict, out: str, **kwargs) -> dict:
        return RunSweep(trials, out, workers=self.workers, client=self.client, counts=self.counts, **kwargs)


# What a claim's figure is: an outcome of the method, or a calibration (a figure the model's parameters were tuned
# to reach, which holds by construction and is listed apart from the outcomes).
OUTCOME, CALIBRATION = "outcome", "calibration"
CLAIM_LABELS = (OUTCOME, CALIBRATION)


def Claim(
    claim_id: str,
    statement: str,
    measured,
    target: str,
    holds,
    *,
    label: str = OUTCOME,
    trials: dict | None = None,
    figures: tuple = (),
    may_fall: bool = False,
    seeds: int | None = None,
    min_trials: int = MIN_TRIALS_OVER_SEEDS,
) -> dict:
    """A claim as results.json holds it. It holds only if `holds` is true and nothing makes its figures unusable;
    what does is listed in its `reasons`:

    - a trial it reads (`trials`, results by key) that failed (an error), or fell unless `may_fall` (the falls are
      what it counts: a success rate, Fig. 9's flat-ground walk); of a trial that fell where that is allowed only
      the fall is read;
    - one of `figures` that a trial it reads lacks or has not finite;
    - a figure in `measured` that is not finite (NaN, infinite), which no comparison may skip;
    - for a claim over seeds, fewer than `min_trials` trials (`seeds`: how many it reads; MIN_TRIALS_OVER_SEEDS
      unless the claim's target names more).
    """
    if label not in CLAIM_LABELS:
        raise ValueError(f"claim {claim_id}: label={label!r} is not allowed; allowed: {', '.join(CLAIM_LABELS)}")
    if min_trials < MIN_TRIALS_OVER_SEEDS:
        raise ValueError(
            f"claim {claim_id}: min_trials={min_trials} is not allowed; allowed: an integer >= {MIN_TRIALS_OVER_SEEDS}"
        )
    reasons = [
        reason for key, result in (trials or {}).items() for reason in _TrialReasons(key, result, figures, may_fall)
    ]
    reasons += [f"{name} is {value}" for name, value in _NonFinite(measured, "measured")]
    if seeds is not None and seeds < min_trials:
        reasons.append(f"{seeds} trials; a claim over seeds needs at least {min_trials}")
    return {
        "id": claim_id,
        "statement": statement,
        "measured": measured,
        "target": target,
        "holds": bool(holds) and not reasons,
        "label": label,
        "reasons": reasons,
    }


def _TrialReasons(key: str, result: dict, figures: tuple, may_fall: bool) -> list[str]:
    if "error" in result:
        return [f"{key} failed: {result['error']}"]
    fell = result.get("fell")
    if fell is None:
        return [f"{key} has no figure fell"]
    if fell:
        if may_fall:
            return []
        return [f"{key} fell at {result.get('sim_time_s', float('nan')):.2f} s ({result.get('fall_reason', '?')})"]
    reasons = []
    for name in figures:
        value = result.get(name)
        if value is None:
            reasons.append(f"{key} has no figure {name}")
        elif not math.isfinite(value):
            reasons.append(f"{key}: {name} is {value}")
    return reasons


def _NonFinite(value, name: str) -> list[tuple[str, float]]:
    """The non-finite numbers in a claim's measured figures, with their names (None is no figure: skipped)."""
    if isinstance(value, dict):
        return [found for key, v in value.items() for found in _NonFinite(v, f"{name}.{key}")]
    if isinstance(value, list | tuple):
        return [found for i, v in enumerate(value) for found in _NonFinite(v, f"{name}[{i}]")]
    if isinstance(value, float | np.floating) and not math.isfinite(value):
        return [(name, float(value))]
    return []


def Pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def SaveFigure(fig, out: str, name: str) -> None:
    fig.tight_layout()
    fig.savefig(os.path.join(out, name), dpi=120)
    Pyplot().close(fig)


def ScenarioText(name: str, override: dict) -> str:
    from hosc.scenario import dump_scenario, load_scenario

    return dump_scenario(load_scenario(scenario_name=name, scenario_text=json.dumps(override)))


def Failed(result: dict) -> bool:
    return "error" in result or bool(result.get("fell", True))


# A walk's or a trot's success: no fall, no error and this fraction of the planned distance walked.
WALK_MIN_DISTANCE_FRACTION = 0.9
# What WalkedTheCourse reads of a trial that did not fall: a static walk's base travel along x and its plan's, and
# a trot's distance travelled (by its reference, along its path) and its gait's.
WALK_FIGURES = ("distance_m", "distance_planned_m")
TROT_FIGURES = ("trot_distance_m", "trot_distance_planned_m")


def CourseFigures(result: dict) -> tuple[str, str]:
    """The names of a trial's distance walked and planned: TROT_FIGURES for a trot's run, else WALK_FIGURES."""
    return TROT_FIGURES if "trot_distance_planned_m" in result else WALK_FIGURES


def WalkedTheCourse(result: dict) -> bool:
    """No fall, no error and WALK_MIN_DISTANCE_FRACTION of the planned distance (CourseFigures)."""
    distance, planned = CourseFigures(result)
    return not Failed(result) and result.get(distance, 0.0) >= WALK_MIN_DISTANCE_FRACTION * result.get(planned, np.inf)


def TrialsTable(parameters: dict, results: dict) -> dict:
    """Each trial's parameters, its success (WalkedTheCourse) and its metrics, by key: results.json's `trials`."""
    return {
        key: {**drawn, "success": WalkedTheCourse(results[key]), **results[key]} for key, drawn in parameters.items()
    }


def TrialLogs(out: str, key: str) -> dict:
    with np.load(os.path.join(out, "trials", f"{key}.npz")) as data:
        return dict(data)


def RobotWeight() -> float:
    from hosc.model.robot_model import RobotModel

    return RobotModel().total_mass() * GRAVITY


def _finite(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _median(values: list) -> float:
    return float(np.median(values)) if values else float("nan")


def _max(values: list) -> float:
    return float(np.max(values)) if values else float("nan")


# What formulation hqp counts in a run (zero for the cascade): levels its limits bound, ticks on which they were
# relaxed, level QPs that did not end optimal.
HQP_COUNTS = ("hqp_bounded_ticks", "hqp_relaxed_ticks", "hqp_qp_failures")


def TrialsSummary(results: dict, keys: list) -> dict:
    """The figures of a group of trials (`keys` of `results`): the walks' success rate (WalkedTheCourse) with its
    95 % Wilson interval, falls and errors; the median and largest per-stance slip, the median and largest
    required friction and the largest friction ratio in the simulator over the trials that did not fall; the
    median and largest count of ticks with saturated torques, the controller's median tick time (median over the
    trials) and its largest p99, and hqp's counts summed, over the trials that ran (fallen ones too)."""
    from hosc.experiments.sweep import WilsonInterval

    walked = [key for key in keys if not Failed(results[key])]
    ran = [key for key in keys if "error" not in results[key]]

    def figures(name: str, group: list) -> list:
        return [results[key][name] for key in group if _finite(results[key].get(name))]

    # A run whose forces pulled on the ground at some tick needed unbounded friction (inf, null in the trial's
    # strict JSON): counted apart from the finite figures.
    friction = figures("required_mu_max", walked)
    successes = sum(WalkedTheCourse(results[key]) for key in keys)
    low, high = WilsonInterval(successes, len(keys))
    saturated = figures("torque_saturated_ticks", ran)
    return {
        "trials": len(keys),
        "successes": successes,
        "success_rate": successes / len(keys) if keys else float("nan"),
        "wilson_95": [low, high],
        "falls": sum(bool(results[key].get("fell", False)) for key in keys),
        "errors": len(keys) - len(ran),
        "distance_median_m": _median([results[key].get(CourseFigures(results[key])[0], 0.0) for key in keys]),
        "slip_median_m": _median(figures("foot_slip_max_m", walked)),
        "slip_max_m": _max(figures("foot_slip_max_m", walked)),
        "required_mu_median": _median(friction),
        "required_mu_max": _max(friction),
        "required_mu_unbounded": len(walked) - len(friction),
        "friction_ratio_max": _max(figures("friction_ratio_max", walked)),
        "friction_ratio_loaded_max": _max(figures("friction_ratio_loaded_max", walked)),
        "torque_saturated_ticks_median": _median(saturated),
        "torque_saturated_ticks_max": _max(saturated),
        "tick_median_us": _median(figures("controller_tick_median_us", ran)),
        "tick_p99_max_us": _max(figures("controller_tick_p99_us", ran)),
        **{name: int(sum(figures(name, ran))) for name in HQP_COUNTS},
    }
