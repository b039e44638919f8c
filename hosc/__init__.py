"""hosc: hybrid operational space control (Hutter et al., RSS 2012) for StarlETH in Drake.

The public API::

    import hosc
    scenario = hosc.load_scenario(scenario_name="FlatWalk", scenario_text="{simulation_duration: 3.0}")
    simulation = hosc.MakeSimulation(scenario)  # the built diagram and its handles
    context = simulation.diagram.CreateDefaultContext()
    simulation.SetInitialState(context)
    metrics = hosc.RunTrial(hosc.dump_scenario(scenario))  # or a whole run in one call

Importing hosc is cheap: Drake is loaded when one of these is first used.
"""

import importlib

from hosc.blas import LimitBlasThreads

__version__ = "0.1.0"

# Name -> module of the public API, loaded on first use (PEP 562).
_API = {
    "Scenario": "hosc.scenario",
    "load_scenario": "hosc.scenario",
    "dump_scenario": "hosc.scenario",
    "MakeSimulation": "hosc.diagrams.simulation",
    "MakeScenarioTasks": "hosc.diagrams.simulation",
    "Simulation": "hosc.diagrams.simulation",
    "RunTrial": "hosc.experiments.trial",
}
__all__ = ["LimitBlasThreads", *_API]


def __getattr__(name: str):
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'hosc' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_API])
