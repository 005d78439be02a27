"""All four FMUs in one process: validation, unique module names, rollback, no crash at exit."""
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
from fmpy.fmi2 import FMU2Slave

ROOT = Path(__file__).resolve().parent.parent


def test_all_validate_with_units_and_structure(built_fmus):
    for unit, path in built_fmus.items():
        assert fmpy.validation.validate_fmu(str(path)) == [], unit
        md = fmpy.read_model_description(str(path))
        assert md.defaultExperiment is not None and float(md.defaultExperiment.stopTime) > 0, unit
        assert md.coSimulation.canGetAndSetFMUstate, unit
        for v in md.modelVariables:
            assert v.description, f"{unit}.{v.name} has no description"
            if v.type == "Real":
                assert v.unit, f"{unit}.{v.name} has no unit"
        # every output declares its dependencies explicitly
        assert all(u.dependencies is not None for u in md.outputs), unit


def test_module_names_are_unique_across_fmus(built_fmus):
    """pythonfmu FMUs share one interpreter: no two FMUs may ship the same top-level module."""
    seen = {}
    for unit, path in built_fmus.items():
        with zipfile.ZipFile(path) as z:
            # importable names: top-level modules (*.py) and packages (folders) under resources/
            tops = {n.split("/")[1].removesuffix(".py") for n in z.namelist()
                    if n.startswith("resources/") and (n.count("/") >= 2 or n.endswith(".py"))}
        tops -= {"pythonfmu"}  # the identical embedded pythonfmu copy is shared on purpose
        for t in tops:
            assert t not in seen, f"{t} is shipped by both {seen[t]} and {unit}"
            seen[t] = unit


class _Inst:
    def __init__(self, path, tmp, name):
        self.md = fmpy.read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.valueReference for v in self.md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        unzip = fmpy.extract(str(path), str(tmp / name))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()


def test_four_fmus_in_one_process_with_rollback(built_fmus, tmp_path):
    """Instantiate all four together (twice each), step a crude loop, roll every unit back, re-step: bit-identical."""
    extra = [_Inst(p, tmp_path, f"{u}_extra") for u, p in built_fmus.items()]  # a second instance of each
    insts = {u: _Inst(p, tmp_path, u) for u, p in built_fmus.items()}
    th, ve, co, oc = (insts[u] for u in ("thruster", "vehicle", "controller", "ocean"))
    co.fmu.setReal([co.vr["position_setpoint"]], [0.05])
    h = 0.002

    def loop(t, n):
        rows = []
        for _ in range(n):
            oc.fmu.doStep(t, h)
            th.fmu.doStep(t, h)
            thrust = th.fmu.getReal([th.vr["thrust_step_average"]])[0]
            ve.fmu.setReal([ve.vr["thrust"], ve.vr["current_velocity"]],
                           [thrust, oc.fmu.getReal([oc.vr["current_velocity"]])[0]])
            ve.fmu.doStep(t, h)
            co.fmu.setReal([co.vr["position"], co.vr["thrust"]], [ve.fmu.getReal([ve.vr["position"]])[0], thrust])
            co.fmu.doStep(t, h)
            th.fmu.setReal([th.vr["voltage"]], co.fmu.getReal([co.vr["voltage"]]))
            t += h
            rows.append([x for i in insts.values() for x in i.fmu.getReal(i.outputs)])
        return t, np.array(rows)

    t, _ = loop(0.0, 200)
    states = {u: i.fmu.getFMUstate() for u, i in insts.items()}
    _, a = loop(t, 150)
    for u, i in insts.items():
        i.fmu.setFMUstate(states[u])
    _, b = loop(t, 150)
    assert np.all(np.isfinite(a))
    assert np.array_equal(a, b), "rollback did not restore all hidden state"
    assert np.ptp(a[:, 0]) > 0 or np.ptp(a, axis=0).max() > 0  # something actually moved
    for u, i in insts.items():
        i.fmu.freeFMUstate(states[u])
    for i in [*insts.values(), *extra]:
        i.fmu.terminate()
        i.fmu.freeInstance()


def test_fmpy_cli_runs_do_not_crash(built_fmus):
    """The short version of benchmarks/stress_fmpy.py (the full one runs each FMU 20 times)."""
    fmu_dir = Path(built_fmus["vehicle"]).parent
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "stress_fmpy.py"), "--runs", "2",
                        "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "0 of" in p.stdout


def test_pythonfmu_exit_patch_applied(built_fmus):
    """The Linux binary's finalizePythonInterpreter is a bare `ret` (see vrtcosim.fmu_build.pythonfmu_patch)."""
    from vrtcosim.fmu_build.pythonfmu_patch import RET, SYMBOL, _symbol_file_offset

    for unit, path in built_fmus.items():
        with zipfile.ZipFile(path) as z:
            so = [n for n in z.namelist() if n.startswith("binaries/linux64/") and n.endswith(".so")]
            assert so, unit
            elf = z.read(so[0])
        assert elf[_symbol_file_offset(elf, SYMBOL)] == RET[0], unit


def test_stale_fmus_are_rebuilt(tmp_path, built_fmus):
    """An FMU records the hash of its source; ensure_fmus rebuilds one whose source changed."""
    import shutil

    from vrtcosim.fmu_build.build import build_info, ensure_fmus, is_current, source_hash

    assert build_info(built_fmus["vehicle"])["source_sha256"] == source_hash("vehicle")
    assert is_current(built_fmus["vehicle"], "vehicle")
    d = tmp_path / "fmus"
    d.mkdir()
    stale = d / "Vehicle.fmu"
    shutil.copy(built_fmus["ocean"], stale)  # the wrong source: its hash does not match the vehicle's
    assert not is_current(stale, "vehicle")
    said = []
    ensure_fmus(d, units=["vehicle"], log=said.append)
    assert is_current(stale, "vehicle") and "rebuilding" in said[0]
