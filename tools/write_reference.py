"""Writes docs/reference.md: the commands' flags, every scenario field with the comment that documents it in the
code, the named scenarios and every metrics key. tests/apps/test_reference.py checks the file against the code, so
run this after adding a field, a metric or a flag (and edit the prose around the tables by hand if needed):

    .venv/bin/python tools/write_reference.py
"""

import argparse
import dataclasses as dc
import inspect
import pathlib
import re
import typing

from hosc.metrics import METRICS
from hosc.scenario import Scenario, default_scenario_file, scenario_field_paths, scenario_names

ROOT = pathlib.Path(__file__).resolve().parents[1]
DRAKE_CONFIGS = {
    "simulator_config": "Drake's [SimulatorConfig](https://drake.mit.edu/doxygen_cxx/structdrake_1_1systems_1_1_simulator_config.html)",
    "plant_config": "Drake's [MultibodyPlantConfig](https://drake.mit.edu/doxygen_cxx/structdrake_1_1multibody_1_1_multibody_plant_config.html)",
}


def _field_comments(cls) -> dict[str, str]:
    """The comment lines above each field of a dataclass (and after it on its line), by field name."""
    comments = {}
    for klass in reversed(cls.__mro__):
        if not dc.is_dataclass(klass):
            continue
        pending = []
        for line in inspect.getsource(klass).splitlines():
            stripped = line.strip()
            if stripped.startswith("#"):
                pending.append(stripped.lstrip("#").strip())
                continue
            match = re.match(r"\s{4}(\w+): [^=]+(?:=.*)?$", line)
            if match and not stripped.startswith(("def ", "return")):
                inline = line.split("#", 1)[1].strip() if "  # " in line else ""
                text = " ".join(pending + ([inline] if inline else []))
                if text or match.group(1) not in comments:
                    comments[match.group(1)] = text
            pending = []
    return comments


def _schema_at(path: str):
    """The dataclass that declares the last component of a field path, and that component."""
    schema = Scenario
    parts = path.replace("[]", "").split(".")
    for part in parts[:-1]:
        name = part.strip("{}").split(",")[0]
        kind = typing.get_type_hints(schema)[name]
        schema = typing.get_args(kind)[0] if typing.get_origin(kind) is list else kind
    return schema, parts[-1]


def _description(path: str) -> str:
    top = path.split(".")[0]
    if top in DRAKE_CONFIGS:
        return f"{DRAKE_CONFIGS[top]} field"
    schema, name = _schema_at(path)
    if not dc.is_dataclass(schema):
        return ""
    # The comment of a config's first field often introduces the whole config; keep it.
    return _field_comments(schema).get(name, "").replace("|", "/")


def _flags(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    rows = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = action.option_strings[0] if action.option_strings else action.dest.upper()
        if action.metavar and action.option_strings:
            name += f" {action.metavar}"
        rows.append((name, (action.help or "").replace("|", "/")))
    return rows


def _parsers() -> dict[str, argparse.ArgumentParser]:
    from hosc.apps import bench, experiment, run

    return {"hosc-run": run._parser(), "hosc-bench": bench._parser(), "hosc-experiment": experiment._parser()}


def Reference() -> str:
    lines = [
        "# Reference",
        "",
        "The commands, the scenario fields and the metrics, as the code defines them (`tests/apps/test_reference.py`",
        "checks that this page lists exactly those; `tools/write_reference.py` rewrites it).",
        "",
        "## Commands",
        "",
    ]
    for command, parser in _parsers().items():
        lines += [
            f"### {command}",
            "",
            parser.description.strip().splitlines()[0],
            "",
            "| flag | meaning |",
            "|---|---|",
        ]
        lines += [f"| `{name}` | {text} |" for name, text in _flags(parser)]
        lines += [""]
    lines += [
        "Exit status of hosc-run: 0 for a completed run, 1 for a run that ended in a fall or a failure (its metrics,",
        "recording and plots are still written), 2 for bad input (with a message that names the field and what is",
        "allowed). hosc-experiment: 0 when every claim holds, 1 when one does not, 2 for bad input.",
        "",
        "`hosc-bench --json FILE` writes an object mapping each stage to `{median_us, p99_us, max_us, n}`; the"
        " optimizing force methods' stages add `solves_not_ok`, the solves that ended in an iteration limit or"
        " an infeasible program.",
        "`hosc-experiment` writes `results.json` per experiment: `claims` (a list of",
        "`{id, statement, measured, target, holds, label, reasons}`), `metrics` (the figures behind them) and"
        " `notes`. A",
        "claim's `label` is `outcome`, or `calibration` for a figure the model's parameters were tuned to reach"
        " (Fig. 6's",
        "bandwidths and rise time); the totals count the outcomes of the paper's figures and list the calibrations,",
        "robustness, terrain, solvers, trot and scaling apart. A claim holds only if none of the trials it reads"
        " failed or fell (where a",
        "fall is not what it counts) and none of its figures is missing or not finite, and a claim over seeds reads at",
        "least 40 trials (more where its target names more); `reasons` lists what kept it from holding on those"
        " grounds. An",
        "experiment may add `tables` (each `{title, columns, rows}`), which its report and docs/results.md show.",
        "",
        "## Named scenarios",
        "",
        "In `models/scenarios.yaml`; `--scenario_text` merges a YAML mapping over the named entry.",
        "",
        "| name |",
        "|---|",
    ]
    lines += [f"| `{name}` |" for name in scenario_names(default_scenario_file())]
    lines += [
        "",
        "## Scenario fields",
        "",
        "As written in YAML (`--scenario_text '{controller: {force_method: min_friction}}'`). `[]` marks a list of",
        "entries; `{HAA,HFE,KFE}` a field of each joint type. Units are in brackets.",
        "",
        "| field | meaning |",
        "|---|---|",
    ]
    previous = ""
    for path in scenario_field_paths():
        # A comment that covers several fields stands above the first of them.
        text = _description(path) or ("as in the row above" if previous else "")
        lines.append(f"| `{path}` | {text} |")
        previous = text
    lines += [
        "",
        "## Metrics",
        "",
        "The keys of `hosc-run --metrics_out` and of a trial's JSON; a run writes those that apply to it. An",
        "unbounded figure (a foot that would have to pull) is written as null.",
        "",
        "| key | meaning |",
        "|---|---|",
    ]
    lines += [f"| `{key}` | {text} |" for key, text in METRICS.items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    (ROOT / "docs" / "reference.md").write_text(Reference())
