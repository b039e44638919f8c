"""Runs an experiment, or all of them, into a folder: results.json (strict JSON), the report and the plots."""

import os
import time

from hosc.experiments.common import ALL_EXPERIMENTS, Sweep
from hosc.experiments.fig4 import RunFig4
from hosc.experiments.fig5 import RunFig5
from hosc.experiments.fig6 import RunFig6
from hosc.experiments.fig7 import RunFig7
from hosc.experiments.fig9 import RunFig9
from hosc.experiments.report import WriteReport
from hosc.experiments.robustness import RunRobustness
from hosc.experiments.scaling import RunScaling
from hosc.experiments.solvers import RunSolvers
from hosc.experiments.speed import RunSpeed
from hosc.experiments.sweep import WriteJson
from hosc.experiments.terrain import RunTerrain
from hosc.experiments.trot import RunTrot

RUNNERS = {
    "speed": RunSpeed,
    "fig4": RunFig4,
    "fig5": RunFig5,
    "fig6": RunFig6,
    "fig7": RunFig7,
    "fig9": RunFig9,
    "robustness": RunRobustness,
    "terrain": RunTerrain,
    "solvers": RunSolvers,
    "trot": RunTrot,
    "scaling": RunScaling,
}


def RunExperiment(name: str, out: str, sweep: Sweep) -> dict:
    """Runs one experiment into `out`: results.json (strict JSON), report.md, report.html and the plots."""
    os.makedirs(out, exist_ok=True)
    start = time.perf_counter()
    before = dict(sweep.counts)
    results = RUNNERS[name](out, sweep)
    results.setdefault("notes", [])
    results["experiment"] = name
    results["wall_time_s"] = time.perf_counter() - start
    # How many of its trials this run found finished from an earlier one (resumed: not timed in wall_time_s).
    trials, resumed = (sweep.counts.get(k, 0) - before.get(k, 0) for k in ("trials", "resumed"))
    results["run"] = {**_RunDescription(sweep), "trials": trials, "resumed": resumed}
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
        "run": _RunDescription(sweep),
    }
    WriteJson(os.path.join(out, "results.json"), results)
    WriteReport("all", out, results, index=True)
    return results


def _RunDescription(sweep: Sweep) -> dict:
    """When, where and how an experiment (or `all`) ran, for docs/results.md."""
    import datetime
    import importlib.metadata
    import platform

    return {
        "date": datetime.date.today().isoformat(),
        "cpus": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "drake": importlib.metadata.version("drake"),
        "workers": "Dask" if sweep.client is not None else sweep.workers,
        "seeds": sweep.seeds,
        **({} if sweep.campaigns is None else {"campaigns": list(sweep.campaigns)}),
        "commit": SourceCommit(),
    }


def SourceCommit() -> str:
    """The git commit of the hosc source tree that runs (short hash, "with local changes" when its tracked files
    differ from it), or the package's version where hosc is not a git checkout."""
    import importlib.metadata
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

    def git(*arguments: str) -> str:
        return subprocess.run(
            ["git", "-C", root, *arguments], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()

    try:
        commit = git("rev-parse", "--short=12", "HEAD")
        changed = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return f"hosc {importlib.metadata.version('hosc')} (not a git checkout)"
    return f"{commit} with local changes" if changed else commit
