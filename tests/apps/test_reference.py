"""docs/reference.md lists exactly the commands' flags, the scenario fields, the named scenarios and the metrics
keys that the code defines."""

import pathlib
import re

import pytest

from hosc.apps import bench, experiment, run
from hosc.metrics import METRICS
from hosc.scenario import default_scenario_file, scenario_field_paths, scenario_names

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _section(title: str) -> str:
    text = (ROOT / "docs" / "reference.md").read_text()
    match = re.search(rf"^#+ {re.escape(title)}\n(.*?)(?=^#+ |\Z)", text, re.S | re.M)
    assert match, f"docs/reference.md has no section '{title}'"
    return match.group(1)


def _first_column(title: str) -> list[str]:
    """The backticked names in the first column of the section's table."""
    return re.findall(r"^\| `([^`]+)` \|", _section(title), re.M)


def _flags(parser) -> list[str]:
    names = []
    for action in parser._actions:
        if action.option_strings == ["-h", "--help"]:
            continue
        name = action.option_strings[0] if action.option_strings else action.dest.upper()
        names.append(name)
    return names


@pytest.mark.parametrize("command, module", [("hosc-run", run), ("hosc-bench", bench), ("hosc-experiment", experiment)])
def test_the_reference_lists_every_flag_of_each_command_and_no_other(command, module):
    listed = [name.split(" ")[0] for name in _first_column(command)]
    assert listed == _flags(module._parser())


def test_the_reference_lists_every_scenario_field_and_no_other():
    listed = _first_column("Scenario fields")
    assert sorted(listed) == sorted(scenario_field_paths())
    assert len(listed) == len(set(listed))


def test_the_reference_lists_the_named_scenarios():
    assert _first_column("Named scenarios") == scenario_names(default_scenario_file())


def test_the_reference_lists_every_metric_and_no_other():
    listed = _first_column("Metrics")
    assert sorted(listed) == sorted(METRICS)
    assert len(listed) == len(set(listed))
