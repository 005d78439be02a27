"""The documentation that is generated from the code must match it."""
from pathlib import Path

from vrtcosim.fmu_build.docs_gen import all_tables

ROOT = Path(__file__).resolve().parent.parent


def test_variable_tables_are_current():
    assert (ROOT / "docs" / "variables.md").read_text() == all_tables(), \
        "docs/variables.md is stale: run `python -m vrtcosim.fmu_build.docs_gen > docs/variables.md`"


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    cmd = "pip install -e '.[dev]' && python -m pytest -q"
    assert cmd in readme and cmd in ci


def test_readme_python_examples_run(built_fmus):
    """The README's Python snippets run as written (FMU folder and stop times shortened for the test)."""
    import re

    fmu_dir = str(next(iter(built_fmus.values())).parent)
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert blocks
    for code in blocks:
        code = code.replace('"build/fmus', f'"{fmu_dir}').replace("stop=30.0", "stop=0.5").replace("stop=10.0", "stop=0.5")
        ns = {}
        exec(compile(code, "README.md", "exec"), ns)
        assert "res" in ns and len(ns["res"]) > 1


def test_every_readme_command_line_parses():
    """Each ``vrtcosim ...`` line of the README's tour is accepted by the console script's parser as written."""
    import re
    import shlex

    from vrtcosim.cli import make_parser

    readme = (ROOT / "README.md").read_text()
    lines = [ln.split("  #")[0].strip() for block in re.findall(r"```bash\n(.*?)```", readme, re.S)
             for ln in block.splitlines()]
    commands = [part.strip() for ln in lines for part in ln.split("&&") if part.strip().startswith("vrtcosim ")]
    assert len(commands) >= 15, commands
    parser = make_parser()
    for cmd in commands:
        argv = shlex.split(cmd)[1:]
        try:
            args = parser.parse_args(argv)
        except SystemExit as e:
            raise AssertionError(f"README: {cmd!r} is refused by the parser (exit {e.code})") from None
        assert args.command == argv[0], cmd
