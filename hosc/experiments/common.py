"""What every experiment shares: how it runs its trials (Sweep), claims, plots and the trials' logs."""

import dataclasses as dc
import json
import math
import os

import numpy as np

from hosc.experiments.sweep import RunSweep

EXPERIMENTS = ("speed", "fig4", "fig5", "fig6", "fig7", "fig9", "robustness", "terrain", "scaling", "all")
# What `all` runs, in this order: speed first, on a machine the sweeps have not loaded yet; scaling last (both
# measure the machine, not the paper). terrain is not in it: it goes beyond the paper, and at the default --seeds
# its 360 walks take hours on two cores (run it on its own; with fewer --seeds than MIN_TRIALS_OVER_SEEDS it gives
# its figures, and its claims fail for too few trials).
ALL_EXPERIMENTS = ("speed", "fig4", "fig5", "fig6", "fig7", "fig9", "robustness", "scaling")
# The experiments that reproduce the paper's figures: their outcomes are the paper's claims. The others (robustness,
# terrain, scaling) go beyond the paper and are counted apart.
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
    seeds: int = MIN_TRIALS_OVER_SEEDS  # Monte-Carlo trials per scenario (robustness) or course and method (terrain)

    def run(self, trials: dict, out: str, **kwargs) -> dict:
        return RunSweep(trials, out, workers=self.workers, client=self.client, **kwargs)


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
) -> dict:
    """A claim as results.json holds it. It holds only if `holds` is true and nothing makes its figures unusable;
    what does is listed in its `reasons`:

    - a trial it reads (`trials`, results by key) that failed (an error), or fell unless `may_fall` (the falls are
      what it counts: a success rate, Fig. 9's flat-ground walk); of a trial that fell where that is allowed only
      the fall is read;
    - one of `figures` that a trial it reads lacks or has not finite;
    - a figure in `measured` that is not finite (NaN, infinite), which no comparison may skip;
    - for a claim over seeds, fewer than MIN_TRIALS_OVER_SEEDS trials (`seeds`: how many it reads).
    """
    if label not in CLAIM_LABELS:
        raise ValueError(f"claim {claim_id}: label={label!r} is not allowed; allowed: {', '.join(CLAIM_LABELS)}")
    reasons = [
        reason for key, result in (trials or {}).items() for reason in _TrialReasons(key, result, figures, may_fall)
    ]
    reasons += [f"{name} is {value}" for name, value in _NonFinite(measured, "measured")]
    if seeds is not None and seeds < MIN_TRIALS_OVER_SEEDS:
        reasons.append(f"{seeds} trials; a claim over seeds needs at least {MIN_TRIALS_OVER_SEEDS}")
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


# A walk's success: no fall, no error and this fraction of the planned distance walked.
WALK_MIN_DISTANCE_FRACTION = 0.9
WALK_FIGURES = ("distance_m", "distance_planned_m")  # what WalkedTheCourse reads of a trial that did not fall


def WalkedTheCourse(result: dict) -> bool:
    return not Failed(result) and result.get("distance_m", 0.0) >= WALK_MIN_DISTANCE_FRACTION * result.get(
        "distance_planned_m", np.inf
    )


def TrialLogs(out: str, key: str) -> dict:
    with np.load(os.path.join(out, "trials", f"{key}.npz")) as data:
        return dict(data)


def RobotWeight() -> float:
    from hosc.model.robot_model import RobotModel

    return RobotModel().total_mass() * GRAVITY
