"""The Vehicle FMU through fmpy: same physics as the module, errors as messages, rollback."""
import math

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from fmu_util import errors, simulate_logged

CD = 54.0  # kg/m for the default design (see test_vehicle.py)


def test_validates(vehicle_fmu):
    assert fmpy.validation.validate_fmu(str(vehicle_fmu)) == []
    md = fmpy.read_model_description(str(vehicle_fmu))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["position"] == "m" and units["thrust"] == "N" and units["drag_constant"] == "kg/m"
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps["position"] == [] and deps["velocity"] == []  # no direct feedthrough: breaks every loop
    assert deps["acceleration"] == ["thrust", "current_velocity", "current_acceleration"]


def test_terminal_velocity_through_fmu(vehicle_fmu):
    res = fmpy.simulate_fmu(str(vehicle_fmu), stop_time=30.0, output_interval=0.05,
                            start_values={"thrust": 0.8})
    assert res["velocity"][-1] == pytest.approx(math.sqrt(0.8 / CD), rel=1e-9)


def test_coast_down_through_fmu(vehicle_fmu):
    res = fmpy.simulate_fmu(str(vehicle_fmu), stop_time=5.0, output_interval=0.01,
                            start_values={"v0": 0.25, "thrust": 0.0})
    k = CD / (1000 * math.pi * 0.15 ** 3)
    t = res["time"]
    np.testing.assert_allclose(res["velocity"], 0.25 / (1 + k * 0.25 * t), rtol=1e-9)
    np.testing.assert_allclose(res["position"], np.log1p(k * 0.25 * t) / k, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("name,value", [("mass", -1.0), ("diameter", 0.0)])
def test_bad_parameter_is_reported(vehicle_fmu, name, value):
    res, msgs = simulate_logged(vehicle_fmu, stop_time=1.0, start_values={name: value})
    text = errors(msgs)
    assert f"'{name}'" in text and "must be > 0" in text
    assert not any(s == "FATAL" for s, _ in msgs)
    assert np.all(np.isfinite(res["position"]))  # never a silent NaN


def test_nan_input_is_reported(vehicle_fmu):
    inp = np.array([(0.0, 0.5), (0.5, float("nan"))], dtype=[("time", float), ("thrust", float)])
    res, msgs = simulate_logged(vehicle_fmu, stop_time=1.0, input=inp)
    assert "input 'thrust' is nan" in errors(msgs)
    assert np.all(np.isfinite(res["position"]))
    assert res["time"][-1] < 1.0  # the run stopped at the bad input


def test_rollback_restores_state(vehicle_fmu, tmp_path):
    md = fmpy.read_model_description(str(vehicle_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = fmpy.extract(str(vehicle_fmu), str(tmp_path / "x"))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="Vehicle", instanceName="v")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([vr["thrust"]], [1.0])
    t = 0.0
    for _ in range(50):
        fmu.doStep(t, 0.01)
        t += 0.01
    state = fmu.getFMUstate()
    out = [vr["position"], vr["velocity"]]

    def advance(n, t):
        for _ in range(n):
            fmu.doStep(t, 0.01)
            t += 0.01
        return fmu.getReal(out)

    a = advance(30, t)
    fmu.setFMUstate(state)
    b = advance(30, t)
    assert a == b  # bit-identical after rollback
    fmu.freeFMUstate(state)
    fmu.terminate()
    fmu.freeInstance()
