"""The README's two commands are exactly what CI runs."""

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    setup = re.search(r"## 1\. Set up and run.*?```\n(.*?)\n```", text, re.S).group(1).strip()
    test = re.search(r"## 2\. Test.*?```\n(.*?)\n```", text, re.S).group(1).strip()
    return setup, test


def test_ci_runs_the_readme_setup_and_test_commands_verbatim():
    setup, test = _readme_commands()
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert setup in ci_lines
    assert test in ci_lines
    assert "hosc-run" in setup and "pytest" in test
