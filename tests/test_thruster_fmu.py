"""The built Thruster.fmu through fmpy: validation, structure, physics, errors, rollback.

Physics references are analytic (eq. 2, its integral) or the pure-python model, which
test_thruster.py checks against independent references; the FMU must reproduce them to
round-off (rtol 1e-12), since it runs the same closed forms.
"""
import math
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

from vrtcosim_fmus.thruster.physics import ThrusterModel  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CV = 1000.0 * math.pi ** 3 / 16.0 * 0.075 ** 2 * 0.015 ** 2
TAU = 0.38


class Log:
    """fmpy logger callback collecting (status, message)."""

    def __init__(self):
        self.messages = []

    def __call__(self, env, instance, status, category, message):
        self.messages.append((status, message.decode() if isinstance(message, bytes) else str(message)))

    def text(self, min_status=3):
        return "\n".join(m for s, m in self.messages if s >= min_status)


def test_validates_and_structure(thruster_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(thruster_fmu)) == []
    md = read_model_description(str(thruster_fmu))
    de = md.defaultExperiment
    assert tuple(float(x) for x in (de.startTime, de.stopTime, de.stepSize)) == (0.0, 1.0, 0.001)
    deps = {o.variable.name: sorted(d.name for d in (o.dependencies or [])) for o in md.outputs}
    assert deps["mean_thrust"] == [] and deps["thrust_step_average"] == [] and deps["impulse"] == []
    for name in ("thrust", "steady_thrust", "frequency", "saturated", "direction"):
        assert deps[name] == ["voltage"]
    units = {v.name: v.unit for v in md.modelVariables if v.type == "Real"}
    assert units["voltage"] == "V" and units["thrust"] == "N" and units["C_v"] == "N/Hz2"
    assert units["K_MC"] == "Hz/V" and units["impulse"] == "N.s"
    assert all(units.values())


def test_default_experiment_settles(thruster_fmu):
    """Bare run (input 5 V = 20 Hz): mean thrust is eq. 2 at every output point, and the
    step-averaged thrust sums to the integral of eq. 2 plus the pulsation's part."""
    r = simulate_fmu(str(thruster_fmu))
    t = r["time"]
    f = 20.0
    Tss = CV * f * f
    assert np.allclose(r["mean_thrust"], Tss * (1 - np.exp(-t * f / TAU)), rtol=1e-12, atol=1e-15)
    assert r["frequency"][-1] == 20.0 and r["steady_thrust"][-1] == pytest.approx(Tss, rel=1e-14)
    i95 = np.searchsorted(t, 3 * TAU / f - 1e-12)
    assert r["mean_thrust"][i95] >= 0.95 * Tss > r["mean_thrust"][i95 - 3]
    h = np.diff(t)
    imp = np.sum(r["thrust_step_average"][1:] * h)
    assert imp == pytest.approx(r["impulse"][-1], rel=1e-12)
    # 1 s = 20 whole cycles: the pulsation integrates out except in the transient, so the impulse
    # is within the transient's share of the integral of eq. 2 (Tss (t - tau*/f (1 - e^-...)))
    mean_imp = Tss * (1.0 - TAU / f * (1 - math.exp(-f / TAU)))
    model = ThrusterModel()
    model.initialize(0.0, {"voltage": 5.0})
    for k in range(1000):
        model.step(k * 1e-3, 1e-3, {"voltage": 5.0})
    assert r["impulse"][-1] == pytest.approx(model.impulse, rel=1e-12)
    assert abs(r["impulse"][-1] - mean_imp) < Tss * TAU / f
    assert r["thrust"].min() >= 0.0 and r["thrust"].max() == pytest.approx(4 * Tss, rel=2e-2)


@pytest.mark.parametrize("h", [1e-3, 0.0173, 0.25])
def test_fmu_exact_impulse_for_any_step(thruster_fmu, h):
    """Different communication steps give the same impulse at a common time and the same
    state (exact integration), including steps incommensurate with the 50 ms period."""
    t_end = 0.0173 * 29  # 0.5017 s, a multiple of every h above except 0.25 (then shortened)
    r = simulate_fmu(str(thruster_fmu), stop_time=t_end, output_interval=h)
    model = ThrusterModel()
    model.initialize(0.0, {"voltage": 5.0})
    model.step(0.0, float(r["time"][-1]), {"voltage": 5.0})
    assert r["impulse"][-1] == pytest.approx(model.impulse, rel=1e-11)
    assert r["mean_thrust"][-1] == pytest.approx(model.Tbar[0], rel=1e-12)
    assert np.sum(r["thrust_step_average"][1:] * np.diff(r["time"])) == pytest.approx(model.impulse, rel=1e-11)


def test_input_file_example(thruster_fmu):
    """examples/thruster_input.csv (0 -> 5 V -> 2 V -> -4 V) against the python model stepped
    with the voltage fmpy applied at each communication point (fmpy records after the step,
    so row k holds the voltage held over [t[k-1], t[k]])."""
    from fmpy.util import read_csv

    inp = read_csv(str(ROOT / "examples" / "thruster_input.csv"))
    r = simulate_fmu(str(thruster_fmu), input=inp,
                     output=["voltage", "thrust", "mean_thrust", "thrust_step_average", "direction", "frequency"])
    model = ThrusterModel()
    model.initialize(0.0, {"voltage": float(r["voltage"][0])})
    t = r["time"]
    for k in range(1, t.size):
        model.step(t[k - 1], t[k] - t[k - 1], {"voltage": float(r["voltage"][k])})
        out = model.outputs({"voltage": float(r["voltage"][k])})
        assert r["mean_thrust"][k] == pytest.approx(out["mean_thrust"], rel=1e-12, abs=1e-15)
        assert r["thrust"][k] == pytest.approx(out["thrust"], rel=1e-12, abs=1e-15)
    assert set(np.unique(np.round(r["voltage"][1:], 9))) == {0.0, 5.0, 2.0, -4.0}  # fmpy interpolates: round-off
    assert r["direction"][-1] == -1.0 and r["frequency"][-1] == 16.0
    assert r["mean_thrust"][-1] < -0.6  # -x unit settled near -C_v 16^2 = -0.628 N


@pytest.mark.parametrize("name,value", [("nozzle_diameter", 0.0), ("V_max", -1.0), ("eta", 1.0)])
def test_bad_parameter_message(thruster_fmu, name, value):
    log = Log()
    r = simulate_fmu(str(thruster_fmu), start_values={name: value}, debug_logging=True, logger=log)
    assert f"'{name}'" in log.text() and "bad parameter" in log.text()
    assert len(r) <= 2  # the first doStep is discarded: the run ends, no crash, no NaN output
    assert all(np.isfinite(r[n]).all() for n in r.dtype.names)


def test_nan_voltage_message(thruster_fmu):
    log = Log()
    inp = np.array([(0.0, 5.0), (0.3, 5.0), (0.3, np.nan), (1.0, np.nan)], dtype=[("time", float), ("voltage", float)])
    r = simulate_fmu(str(thruster_fmu), input=inp, debug_logging=True, logger=log)
    msg = log.text()
    assert "input 'voltage'" in msg and "nan" in msg and "t=0.3" in msg
    assert r["time"][-1] == pytest.approx(0.3)
    assert np.isfinite(r["thrust"]).all() and np.isfinite(r["mean_thrust"]).all()


def test_rollback_restores_hidden_state(thruster_fmu, tmp_path):
    """getFMUstate / setFMUstate: after a rollback the same steps give bit-identical outputs."""
    from fmpy import extract

    md = read_model_description(str(thruster_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = ["thrust", "mean_thrust", "thrust_step_average", "impulse", "steady_thrust", "frequency"]
    unzip = extract(str(thruster_fmu), unzipdir=str(tmp_path / "thr"))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="thr")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        h = 0.0037
        t = 0.0
        for k in range(60):
            fmu.setReal([vr["voltage"]], [5.0 if k < 40 else -3.0])  # both units carry state
            fmu.doStep(t, h)
            t += h
        state = fmu.getFMUstate()
        t_saved = t

        def advance():
            nonlocal t
            rows = []
            for k in range(40):
                fmu.setReal([vr["voltage"]], [2.0 if k < 15 else 0.0])
                fmu.doStep(t, h)
                t += h
                rows.append(fmu.getReal([vr[n] for n in outs]))
            return rows

        first = advance()
        fmu.setFMUstate(state)
        t = t_saved
        second = advance()
        assert first == second  # bit-identical
        assert first[0] != first[-1]
        fmu.freeFMUstate(state)
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_several_thruster_instances_in_one_process(thruster_fmu):
    """N thruster pairs in one system: four instances of the FMU in this process, each with its own
    parameters and voltage, each equal bit for bit to its physics unit; one freed mid-run and a
    state saved and restored on another leave the rest untouched."""
    import numpy as np

    from vrtcosim.units.fmu import FmuUnit
    from vrtcosim.units.python import PhysicsUnit

    outs = ["thrust", "thrust_step_average", "impulse", "mean_thrust"]
    params = [{}, {"K_MC": 3.0}, {"eta": 5.0, "tau_star": 0.3}, {"start_steady": True}]
    pairs = []
    for i, p in enumerate(params):
        fu, pu = FmuUnit(f"thr{i}", thruster_fmu), PhysicsUnit(f"thr{i}", "thruster")
        for u in (fu, pu):
            u.setup(p, 0, None)
            u.bind(["voltage"], outs)
            u.set_value("voltage", 1.0 + i)
            u.exit_initialization()
        pairs.append((fu, pu))
    h = 1_000_000
    saved = None
    for k in range(400):
        for i, (fu, pu) in enumerate(pairs):
            if fu is None:
                continue
            v = (1.0 + i) * np.sin(0.01 * k + i)
            for u in (fu, pu):
                u.set_inputs([v])
                u.step(k * h, h)
            assert list(fu.get_outputs()) == list(pu.get_outputs()), (i, k)
        if k == 150:
            pairs[1][0].terminate()
            pairs[1][0].free()
            pairs[1] = (None, None)
        if k == 200:
            saved = (pairs[2][0].get_state(), pairs[2][1].get_state(), k)
    fu, pu = pairs[2]
    end = list(fu.get_outputs())
    fu.set_state(saved[0])
    pu.set_state(saved[1])
    for k in range(saved[2] + 1, 400):
        v = 3.0 * np.sin(0.01 * k + 2)
        for u in (fu, pu):
            u.set_inputs([v])
            u.step(k * h, h)
    assert list(fu.get_outputs()) == list(pu.get_outputs()) == end
    for fu, _ in pairs:
        if fu is not None:
            fu.terminate()
            fu.free()
