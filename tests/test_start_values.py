"""The FMUs' start values are the default system: a host that ignores the SSP's bindings runs it too.

fmpy's SSP runner, fmu-manipulation-toolbox's container and ecos without ``--parameterSet`` use the
FMUs' start values only.  So every binding of the default export must equal the FMU's start value
bit for bit (as written in modelDescription.xml and as the instantiated FMU reports it), and the
exported SSP with its bindings removed must run the same system.

The bindings whose values changed to get there: ``controller.position_setpoint`` (start 0.075 m, the
stand-alone demonstration, now 0.0 as the design's holding station; the demonstration is
``examples/controller_input.csv``), and the written start values of ``K`` and ``K_force``, which
pythonfmu printed with ``%.16g`` (53.33333333333334, 12.55754205552143: one ulp from the value the
FMU holds) and the build now writes with ``repr`` (53.333333333333336, 12.557542055521425).
"""
from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from vrtcosim.interop import peers

ROOT = Path(__file__).resolve().parent.parent
SIGNALS = ["vehicle.position", "thruster.thrust_step_average", "controller.voltage", "ocean.current_velocity"]


def export(fmu_dir: Path, out: Path, *args: str) -> Path:
    cmd = [sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())", "export-ssp",
           "--out", str(out), "--fmu-dir", str(fmu_dir), "--algorithm", "jacobi", *args]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, f"export-ssp failed: {p.stderr.strip()[-2000:]}"
    return out


@pytest.fixture(scope="module")
def default_ssp(built_fmus, fmu_dir, tmp_path_factory) -> Path:
    return export(fmu_dir, tmp_path_factory.mktemp("ssp") / "default.ssp")


def strip_bindings(ssp: Path, out: Path) -> Path:
    """A copy of ``ssp`` without any ssd:ParameterBindings and without its .ssv files (start values only)."""
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith(".ssv"):
                continue
            if item.filename == "SystemStructure.ssd":
                text = data.decode("utf-8")
                text, n = re.subn(r"<ssd:ParameterBindings>.*?</ssd:ParameterBindings>\s*", "", text, flags=re.S)
                assert n >= 4, "expected a binding per component"
                data = text.encode("utf-8")
            zout.writestr(item.filename, data)
    return out


def _typed(kind: str, text: str):
    if kind == "Real":
        return float(text)
    if kind == "Integer":
        return int(text)
    if kind == "Boolean":
        return text in ("true", "1")
    return text


def test_every_binding_of_the_default_export_is_the_fmus_start_value(default_ssp, built_fmus):
    view = peers.read_ssp(default_ssp)
    assert set(view.bindings) == {"ocean", "thruster", "vehicle", "controller"}
    checked = 0
    for comp, values in view.bindings.items():
        fmu = built_fmus[comp]
        md = fmpy.read_model_description(str(fmu))
        svs = {v.name: v for v in md.modelVariables}
        written = {}
        for var, bound in values.items():
            sv = svs[var]
            start = _typed(sv.type, sv.start)
            written[var] = start
            assert type(start) is type(bound), (comp, var, sv.type, bound)
            # bit for bit: repr of a float is its exact round-trip value
            assert repr(start) == repr(bound), f"{comp}.{var}: bound {bound!r}, modelDescription start {sv.start}"
            checked += 1
        # and the value the instantiated FMU holds before anything is set
        unzip = fmpy.extract(str(fmu))
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=comp)
        slave.instantiate()
        try:
            for var, bound in values.items():
                sv = svs[var]
                get = {"Real": slave.getReal, "Integer": slave.getInteger, "Boolean": slave.getBoolean}[sv.type]
                held = get([sv.valueReference])[0]
                if sv.type == "Boolean":
                    held = bool(held)
                assert repr(held) == repr(bound), f"{comp}.{var}: bound {bound!r}, the FMU holds {held!r}"
        finally:
            slave.freeInstance()
    assert checked > 50  # every model's bindings, not a handful
    assert view.bindings["controller"]["position_setpoint"] == 0.0


def test_the_default_ssp_without_its_bindings_runs_the_default_system(default_ssp, tmp_path):
    """fmpy's SSP runner on the exported SSP with every binding removed (start values only).

    Bounds, written before the run (60 s, the default experiment, at 1 ms):

    * against fmpy's runner given the bindings by hand: identical to the bit (the start values are the
      bindings, so nothing else can differ);
    * against our Jacobi run with fmpy's first step reproduced (every connected input 0 over [0, h]):
      1e-9 of each signal's range (fmpy accumulates time in floats; tests/test_interop.py);
    * against plain ``vrtcosim run`` under Jacobi: 1 % of each signal's range for the position, the
      voltage and the current.  Not for the thruster's step-averaged thrust: fmpy starts every
      connector at 0.0 and never reads initial outputs, so the vehicle misses the current's drag
      impulse over [0, h]; that changes the voltage by ~1e-3 of its range, and the pulsating thrust
      (peak-to-mean eta = 4, a pulse every 1/(K_MC V) s) turns that into a few per cent of the
      step-averaged thrust at the pulses' edges.  The printout shows it; the 1e-9 check above shows
      that all of it is fmpy's first step, none of it the start values.
    """
    ok, why = peers.available("fmpy-ssp")
    if not ok:
        pytest.skip(why)
    from vrtcosim.engine.execution import Manipulator
    from vrtcosim.ssp import load_ssp

    bound_run = {"vehicle.position": 0.01, "controller.voltage": 0.01, "ocean.current_velocity": 0.01}
    bound_first_step = 1e-9
    stop, h = 60.0, 1e-3
    bare = strip_bindings(default_ssp, tmp_path / "bare.ssp")
    assert peers.read_ssp(bare).bindings == {}
    theirs = peers.run_fmpy_ssp(bare, stop, h, SIGNALS, apply_bindings=False)
    given = peers.run_fmpy_ssp(default_ssp, stop, h, SIGNALS, apply_bindings=True)
    ours = peers.run_vrtcosim(default_ssp, stop, h, SIGNALS, algorithm="jacobi")
    system = load_ssp(default_ssp)
    zero_first = [Manipulator(c.dst, lambda t, v: 0.0 if t == 0.0 else v) for c in system.connections]
    like_fmpy = peers.run_vrtcosim(system, stop, h, SIGNALS, algorithm="jacobi", manipulators=zero_first)
    k = peers.common_steps(theirs, ours)
    assert len(k) >= 59000
    report = []
    for v in SIGNALS:
        ref, got = ours.at(v, k), theirs.at(v, k)
        rng = float(np.ptp(ref))
        assert rng > 0, f"{v} did not move"
        d_run = float(np.max(np.abs(got - ref)))
        d_first = float(np.max(np.abs(got - like_fmpy.at(v, k))))
        report.append(f"{v}: vs vrtcosim run {d_run:.3g} ({d_run / rng:.2%} of its range {rng:.3g}); "
                      f"vs vrtcosim with fmpy's first step {d_first:.3g} ({d_first / rng:.2g} of the range)")
        assert np.array_equal(got, given.at(v, k)), f"{v}: the start values are not the bindings"
        assert d_first <= bound_first_step * rng, report[-1]
        if v in bound_run:
            assert d_run <= bound_run[v] * rng, report[-1]
    print("fmpy's runner, bindings removed, 60 s at 1 ms:\n  " + "\n  ".join(report))


def test_controller_input_example(controller_fmu):
    """examples/controller_input.csv steps the setpoint 0 -> 0.075 m -> -0.02 m; the PD answers with the
    proportional voltage K x_d once the derivative kick has decayed (position held at 0)."""
    from fmpy.util import read_csv

    inp = read_csv(str(ROOT / "examples" / "controller_input.csv"))
    r = fmpy.simulate_fmu(str(controller_fmu), input=inp, output=["reference", "voltage", "position_error"])
    t = r["time"]
    K = 4.0 / (0.5 * 0.15)
    assert np.all(r["voltage"][t < 0.99] == 0.0)  # the start value: holding station at 0
    late = (t > 8.0) & (t < 9.99)
    assert np.allclose(r["reference"][late], 0.075)
    assert np.allclose(r["voltage"][late], min(K * 0.075, 6.0), rtol=1e-6)
    assert np.allclose(r["voltage"][t > 19.0], -K * 0.02, rtol=1e-6)


def test_ecos_without_the_parameter_set_runs_the_same_system(default_ssp):
    """ecos applies an SSP's parameter set only when it is named at init; unnamed, it runs the start values:
    the same trajectory to the bit (2 s of the default SSP at its 1 ms step)."""
    ok, why = peers.available("ecos")
    if not ok:
        pytest.skip(why)
    stop, h = 2.0, 1e-3
    named = peers.run_ecos_ssp(default_ssp, stop, h, SIGNALS, parameter_set="auto")
    unnamed = peers.run_ecos_ssp(default_ssp, stop, h, SIGNALS, parameter_set=None)
    k = peers.common_steps(named, unnamed)
    assert len(k) >= 2000
    for v in SIGNALS:
        assert np.array_equal(named.at(v, k), unnamed.at(v, k)), v
    assert np.ptp(named.at("vehicle.position", k)) > 1e-4  # the vehicle moved: not a trivial match
