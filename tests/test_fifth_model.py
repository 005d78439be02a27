"""A fifth model added the way docs/architecture.md says: registered from outside the product.

The model (``tests/models/position_sensor/``: a noisy position sensor) is registered by
``VRTCOSIM_MODELS=sensor_models`` with its folder on ``PYTHONPATH``, exactly as a user's package
would; the product keeps its four FMUs.
"""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import vrtcosim_fmus
from vrtcosim.units import models as M

HERE = Path(__file__).resolve().parent
FIXTURE = HERE / "models"


def _env(extra_path=(), models="sensor_models") -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(FIXTURE), *map(str, extra_path), env.get("PYTHONPATH", "")])
    env["VRTCOSIM_MODELS"] = models
    return env


def _cli(args, env, cwd=None):
    return subprocess.run([sys.executable, "-m", "vrtcosim", *args], env=env, cwd=cwd, capture_output=True,
                          text=True, timeout=240)


@pytest.fixture
def registered(monkeypatch):
    """This process sees the fixture model too (the same mechanism: the variable and the path)."""
    monkeypatch.syspath_prepend(str(FIXTURE))
    monkeypatch.setenv("VRTCOSIM_MODELS", "sensor_models")
    yield M.registry()
    monkeypatch.delenv("VRTCOSIM_MODELS")
    M.registry()


def test_registry_holds_the_fixture_model_after_the_product(registered):
    assert list(registered)[:4] == list(vrtcosim_fmus.MODELS)
    m = registered["sensor"]
    assert (m.identifier, m.fmu_file, m.folder) == ("PositionSensor", "PositionSensor.fmu",
                                                    FIXTURE / "position_sensor")
    assert M.model_of("sensor") == "sensor" and M.model_of("sensor2") == "sensor"
    cls = M.slave_class("sensor")
    assert [v.name for v in cls.SPEC] == ["noise_level", "seed", "position", "measured_position", "noise"]


def test_the_product_keeps_its_four_models():
    assert M.product_models() == ("thruster", "vehicle", "controller", "ocean")
    assert "sensor" not in M.MODELS  # not registered in this process without the variable


def test_design_names_stay_and_the_new_model_is_namespaced(registered):
    from vrtcosim.design import BINDINGS, Design, apply_values

    assert BINDINGS["seed"] == (("ocean", "seed"),)  # the sensor's seed is not the ocean's
    assert not any(model == "sensor" for targets in BINDINGS.values() for model, _ in targets)
    with pytest.raises(ValueError, match="'sensor.seed' is not bound to a design quantity"):
        apply_values(Design(), {"sensor.seed": 3})


def _sensor_system(fmu_dir: Path):
    """The default system with the sensor declared between vehicle and controller."""
    from vrtcosim.design import default_system

    system = default_system(fmu_dir, stop=0.5)
    system.add_unit("sensor", fmu=str(fmu_dir / "PositionSensor.fmu"), model="sensor",
                    parameters={"noise_level": 0.01, "seed": 1})
    order = ["ocean", "thruster", "vehicle", "sensor", "controller"]
    system.units = {n: system.units[n] for n in order}
    system.connections = [c for c in system.connections if c.dst != "controller.position"]
    system.connect("vehicle.position", "sensor.position")
    system.connect("sensor.measured_position", "controller.position")
    return system


def _rows(path: Path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_fifth_model_built_declared_set_exported_reimported_run(registered, fmu_dir, built_fmus, tmp_path):
    env = _env()
    out = tmp_path / "fmus"
    out.mkdir()
    for unit in vrtcosim_fmus.UNITS:  # the session's product FMUs beside the new one
        shutil.copy2(built_fmus[unit], out / built_fmus[unit].name)
    r = _cli(["build", "--unit", "sensor", "--out", str(out)], env)
    assert r.returncode == 0, r.stderr
    assert (out / "PositionSensor.fmu").is_file()
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{i}.fmu" for i in vrtcosim_fmus.MODELS.values()] + ["PositionSensor.fmu"])

    from vrtcosim.ssp import export_ssp, load_ssp

    ssp = export_ssp(_sensor_system(out), tmp_path / "sensor.ssp")
    back = load_ssp(ssp)
    assert list(back.units) == ["ocean", "thruster", "vehicle", "sensor", "controller"]
    assert back.units["sensor"].parameters["seed"] == 1
    assert M.model_of(back.units["sensor"]) == "sensor"
    srcs = {(c.src, c.dst) for c in back.connections}
    assert {("vehicle.position", "sensor.position"), ("sensor.measured_position", "controller.position")} <= srcs
    assert not any(d == "controller.position" and s == "vehicle.position" for s, d in srcs)

    def run(seed, name):
        csv_path = tmp_path / f"{name}.csv"
        r = _cli(["run", str(ssp), "--set", f"sensor.seed={seed}", "--set", "sensor.noise_level=0.02",
                  "--set", "K_MC=5", "--stop", "0.2", "--quiet", "--out", str(csv_path),
                  "--record", "vehicle.position,sensor.measured_position,sensor.noise,controller.voltage"],
                 env, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        return _rows(csv_path)

    a, a2, b = run(7, "a"), run(7, "a2"), run(8, "b")
    assert a == a2  # the seed set by --set gives the same noise again
    noise_a = [float(r["sensor.noise"]) for r in a]
    noise_b = [float(r["sensor.noise"]) for r in b]
    assert noise_a != noise_b  # ... and another seed another sequence
    for row in a:  # the sensor sits between vehicle and controller: measured = position + noise
        assert float(row["sensor.measured_position"]) == pytest.approx(
            float(row["vehicle.position"]) + float(row["sensor.noise"]), abs=1e-12)
    spread = (sum(x * x for x in noise_a) / len(noise_a)) ** 0.5
    assert 0.01 < spread < 0.04  # noise_level 0.02 set by --set reached the FMU (21 samples)


def _six_models_module(tmp_path: Path) -> Path:
    """A registering module naming two more models (six in all): the sensor, and a copy of it named
    with an '_' in a folder without ``__init__.py``."""
    folder = tmp_path / "depth"
    folder.mkdir()
    shutil.copy2(FIXTURE / "position_sensor" / "physics.py", folder / "physics.py")
    slave = (FIXTURE / "position_sensor" / "slave.py").read_text()
    (folder / "slave.py").write_text(slave.replace("class PositionSensor(", "class DepthSensor("))
    (tmp_path / "six_models.py").write_text(textwrap.dedent(f"""
        from pathlib import Path
        from vrtcosim.units.models import Model
        VRTCOSIM_MODELS = [Model("sensor", "PositionSensor", Path({str(FIXTURE / 'position_sensor')!r})),
                           Model("depth_sensor", "DepthSensor", Path({str(folder)!r}))]
    """))
    return tmp_path


def test_import_design_and_help_with_a_sixth_model(tmp_path):
    env = _env([_six_models_module(tmp_path)], models="six_models")
    r = subprocess.run([sys.executable, "-c", "import vrtcosim.design as d; from vrtcosim.units.models import "
                        "MODELS, model_of, slave_class; print(len(MODELS), MODELS['depth_sensor'], "
                        "slave_class('depth_sensor').__name__, model_of('depth_sensor2'), model_of('sensor3'))"],
                       env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["6", "DepthSensor", "DepthSensor", "depth_sensor", "sensor"]
    for args in (["--help"], ["build", "--help"]):
        r = _cli(args, env)
        assert r.returncode == 0, r.stderr
    assert "depth_sensor" in r.stdout and "sensor" in r.stdout


def test_help_with_the_fixture_model_registered():
    r = _cli(["--help"], _env())
    assert r.returncode == 0, r.stderr
    assert "build" in r.stdout


@pytest.mark.parametrize("entry, message", [
    ('Model("Depth", "Depth", FOLDER)', "model name 'Depth' must be lower case"),
    ('Model("sensor2", "Sensor2", FOLDER)', "model name 'sensor2' must be lower case"),
    ('Model("sensor", "9x", FOLDER)', "identifier '9x' must be a C identifier"),
    ('Model("sensor", "Sensor", FOLDER.parent)', "has no slave.py"),
    ('Model("thruster", "Sensor", FOLDER)', "model name 'thruster' is already registered"),
    ('Model("sensor", "Thruster", FOLDER)', "identifier 'Thruster' is already used by model 'thruster'"),
    ('"sensor"', "holds 'sensor', not a vrtcosim.units.models.Model"),
])
def test_bad_registrations_are_one_line_errors(tmp_path, entry, message):
    (tmp_path / "bad_models.py").write_text(textwrap.dedent(f"""
        from pathlib import Path
        from vrtcosim.units.models import Model
        FOLDER = Path({str(FIXTURE / 'position_sensor')!r})
        VRTCOSIM_MODELS = [{entry}]
    """))
    r = _cli(["--help"], _env([tmp_path], models="bad_models"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "VRTCOSIM_MODELS=bad_models" in lines[0] and message in lines[0], r.stderr


def test_a_missing_registering_module_is_named():
    r = _cli(["--help"], _env(models="no_such_models"))
    assert r.returncode == 2
    assert "VRTCOSIM_MODELS=no_such_models: cannot import 'no_such_models'" in r.stderr


def test_an_entry_point_registers_the_model(tmp_path):
    """The other mechanism: a distribution's entry point in the group 'vrtcosim.models'."""
    dist = tmp_path / "sensor_pkg-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: sensor-pkg\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[vrtcosim.models]\nsensor = sensor_models\n")
    env = _env([tmp_path], models="")
    r = _cli(["build", "--help"], env)
    assert r.returncode == 0, r.stderr
    assert "sensor}" in " ".join(r.stdout.split())
    r = subprocess.run([sys.executable, "-c", "from vrtcosim.units.models import registry; "
                        "print(registry()['sensor'].origin)"], env=env, capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "entry point vrtcosim.models:sensor", r.stderr


@pytest.mark.slow
def test_the_fifth_model_as_a_physics_unit_equals_its_fmu(registered, fmu_dir, built_fmus, tmp_path):
    """The registered model runs in the master's model runner too (kind ``physics``), to the bit as its FMU."""
    import numpy as np

    from vrtcosim.design import apply_values
    from vrtcosim.engine.execution import simulate
    from vrtcosim.fmu_build.build import build_unit

    out = tmp_path / "fmus"
    for unit in vrtcosim_fmus.UNITS:
        out.mkdir(exist_ok=True)
        shutil.copy2(built_fmus[unit], out / built_fmus[unit].name)
    build_unit("sensor", out)
    system = apply_values(_sensor_system(out), {"sensor.seed": 11, "sensor.noise_level": 0.005})
    assert system.units["sensor"].parameters == {"noise_level": 0.005, "seed": 11}
    record = ["sensor.measured_position", "sensor.noise", "controller.voltage"]
    fmu = simulate(system.copy(), stop=0.05, record=record)
    system.replace_unit("sensor", kind="physics", source="sensor")
    physics = simulate(system, stop=0.05, record=record)
    for name in record:
        assert np.array_equal(fmu[name], physics[name]), name
    assert np.std(fmu["sensor.noise"]) > 0.001
