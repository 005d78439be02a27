"""Shared fixtures: the four FMUs are built once per test session."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from vrtcosim_fmus import UNITS  # the product's models, written once


def _build(unit: str, out: Path) -> Path:
    """Build once per session (the folder is fresh per session unless VRTCOSIM_FMU_DIR is set)."""
    from vrtcosim.fmu_build.build import build_unit
    from vrtcosim.units.models import fmu_file

    path = out / fmu_file(unit)
    if path.exists():
        return path
    return build_unit(unit, out)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Folder holding the session's FMUs (VRTCOSIM_FMU_DIR reuses prebuilt ones)."""
    pre = os.environ.get("VRTCOSIM_FMU_DIR")
    if pre:
        return Path(pre)
    return tmp_path_factory.mktemp("fmus")


@pytest.fixture(scope="session")
def built_fmus(fmu_dir) -> dict:
    """{unit: Path} of all four FMUs, built and validated once per session."""
    out = {}
    for unit in UNITS:
        out[unit] = _build(unit, fmu_dir)
    return out


def fmu_fixture(unit: str):
    @pytest.fixture(scope="session")
    def _f(fmu_dir):
        return _build(unit, fmu_dir)

    return _f


thruster_fmu = fmu_fixture("thruster")
vehicle_fmu = fmu_fixture("vehicle")
controller_fmu = fmu_fixture("controller")
ocean_fmu = fmu_fixture("ocean")


@pytest.fixture(scope="session")
def hil_timing():
    """The session's measured loopback round trip and the timing bounds derived from it (tests/hil_timing.py)."""
    from hil_timing import timing

    return timing()


def pytest_report_header(config):
    """The HIL tests' timing scale, measured only when one of them is collected (see tests/hil_timing.py)."""
    args = " ".join(str(a) for a in config.args)
    if "hil" in args or "realtime" in args:
        from hil_timing import timing

        return f"hil timing: {timing()}"
    return None
