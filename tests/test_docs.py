"""The documentation that is generated from the code must match it."""
from pathlib import Path

from vrtcosim.docs_gen import all_tables

ROOT = Path(__file__).resolve().parent.parent


def test_variable_tables_are_current():
    assert (ROOT / "docs" / "variables.md").read_text() == all_tables(), \
        "docs/variables.md is stale: run `python -m vrtcosim.docs_gen > docs/variables.md`"


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    cmd = "pip install -e '.[dev]' && python -m pytest -q"
    assert cmd in readme and cmd in ci
