"""What every experiment shares: how it runs its trials (Sweep), claims, plots and the trials' logs."""

import dataclasses as dc
import json
import os

import numpy as np

from hosc.experiments.sweep import RunSweep

EXPERIMENTS = ("speed", "fig4", "fig5", "fig6", "fig7", "fig9", "robustness", "terrain", "scaling", "all")
# What `all` runs, in this order: speed first, on a machine the sweeps have not loaded yet; scaling last (both
# measure the machine, not the paper). terrain is not in it: it goes beyond the paper, and at the default --seeds
# its 360 walks take hours on two cores (run it on its own, e.g. with --seeds 5).
ALL_EXPERIMENTS = ("speed", "fig4", "fig5", "fig6", "fig7", "fig9", "robustness", "scaling")
GRAVITY = 9.81  # m/s^2
ROBUSTNESS_MIN_TRIALS = 40  # the default number of Monte-Carlo trials per scenario


@dc.dataclass
class Sweep:
    """How an experiment runs its trials: `workers` local processes, or on the Dask `client` if given."""

    workers: int = 1
    client: object = None
    seeds: int = ROBUSTNESS_MIN_TRIALS  # Monte-Carlo trials per scenario (robustness)

    def run(self, trials: dict, out: str, **kwargs) -> dict:
        return RunSweep(trials, out, workers=self.workers, client=self.client, **kwargs)


def Claim(claim_id, statement, measured, target, holds):
    return {"id": claim_id, "statement": statement, "measured": measured, "target": target, "holds": bool(holds)}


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
