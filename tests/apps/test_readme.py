"""The README: its two commands are exactly what CI runs, its links resolve, and its Python example runs."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def _readme_commands():
    setup = re.search(r"## 1\. Set up and run.*?```\n(.*?)\n```", README, re.S).group(1).strip()
    test = re.search(r"## 2\. Test.*?```\n(.*?)\n```", README, re.S).group(1).strip()
    return setup, test


def test_ci_runs_the_readme_setup_and_test_commands_verbatim():
    setup, test = _readme_commands()
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert setup in ci_lines
    assert test in ci_lines
    assert "hosc-run" in setup and "pytest" in test


def test_every_relative_link_of_the_readme_and_the_docs_resolves():
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", page.read_text()):
            if target.startswith(("http://", "https://")):
                continue
            assert (page.parent / target).exists(), f"{page.name} links to {target}, which does not exist"


def test_every_scenario_field_the_readme_names_exists():
    from hosc.scenario import scenario_field_paths

    fields = set(scenario_field_paths())
    table = README.split("## The options people change most")[1].split("\n## ")[0]
    named = re.findall(r"^\| `([a-z_.]+)`(?:, `([a-z_.]+)`)?", table, re.M)
    assert named
    for pair in named:
        for field in filter(None, pair):
            assert field in fields, field


@pytest.mark.slow
def test_the_python_example_of_the_readme_runs():
    block = re.search(r"## Use from Python\n.*?```python\n(.*?)\n```", README, re.S).group(1)
    exec(compile(block, "README.md", "exec"), {})
