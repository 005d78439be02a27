"""ruff, as configured in pyproject.toml, is clean on every folder of Python the project ships or runs."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ["master", "fmus", "tests", "benchmarks", "examples"]


def _ruff():
    exe = shutil.which("ruff")
    if exe:
        return [exe]
    try:
        import ruff  # noqa: F401  (the wheel ships the binary; `python -m ruff` finds it)
    except ImportError:
        return None
    return [sys.executable, "-m", "ruff"]


def test_ruff_check_is_clean():
    cmd = _ruff()
    if cmd is None:
        pytest.skip("ruff is not installed (it is in the dev extra: pip install -e '.[dev]')")
    r = subprocess.run([*cmd, "check", "--no-cache", *FOLDERS], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_configuration_selects_pyflakes_and_import_sorting(tmp_path):
    """The check above is not vacuous: an unused import, a star import and unsorted imports are caught."""
    cmd = _ruff()
    if cmd is None:
        pytest.skip("ruff is not installed (it is in the dev extra: pip install -e '.[dev]')")
    bad = tmp_path / "bad.py"
    bad.write_text("import sys\nimport os\nfrom math import *\n\nprint(pi)\n")
    r = subprocess.run([*cmd, "check", "--no-cache", "--config", str(ROOT / "pyproject.toml"), str(bad)],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 1
    for rule in ("F401", "F403", "I001"):
        assert rule in r.stdout, (rule, r.stdout)
