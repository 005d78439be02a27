"""The Controller FMU through fmpy: same physics as the module, declared dependencies, errors, rollback."""
import math

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from fmu_util import errors, simulate_logged

K, TD, TF = 4.0 / 0.075, 0.75, 0.05  # defaults: the paper's K = 4 over the docking amplitude A = 0.075 m


def test_validates_with_units_and_dependencies(controller_fmu):
    assert fmpy.validation.validate_fmu(str(controller_fmu)) == []
    md = fmpy.read_model_description(str(controller_fmu))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["voltage"] == "V" and units["K"] == "V/m" and units["K_force"] == "N/m"
    assert units["current_estimate"] == "m/s" and units["C2"] == "kg/s" and units["filter_cutoff"] == "rad/s"
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps["voltage"] == ["position", "position_setpoint"]  # K x~ feedthrough, never the thrust
    assert deps["position_error"] == ["position", "position_setpoint"]
    assert deps["current_estimate"] == [] and deps["velocity_estimate"] == []  # filter states only
    assert not any("thrust" in d for d in deps.values())  # so thrust -> controller -> thruster is no loop


def test_pd_ramp_through_fmu(controller_fmu):
    # fmpy applies the input at t before doStep(t, h), which the FMU treats as the sample at t+h: the
    # controller sees the ramp e = r t delayed by one step h.  FOH is exact for that piecewise-linear signal:
    # V(t) = K (r (t-h) + T_D r (1 - e^{-(t-h)/T_f})) for t >= h.
    r, h = 0.1, 0.01
    r = 0.01  # small enough that K (r t + T_D r) stays below V_max over the 2 s
    inp = np.array([(0.0, 0.0), (2.0, -r * 2.0)], dtype=[("time", float), ("position", float)])
    res = fmpy.simulate_fmu(str(controller_fmu), stop_time=2.0, step_size=h, output_interval=h, input=inp,
                            start_values={"position_setpoint": 0.0})
    t = res["time"]
    td = np.maximum(t - h, 0.0)
    expect = K * (r * td + TD * r * (1 - np.exp(-td / TF)))
    np.testing.assert_allclose(res["voltage"], expect, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(res["position_error"], r * td, rtol=1e-12, atol=1e-15)


def test_builtin_reference_through_fmu(controller_fmu):
    res = fmpy.simulate_fmu(str(controller_fmu), stop_time=5.0, output_interval=0.05,
                            start_values={"use_reference": True, "ref_amplitude": 0.3, "ref_omega": 1.5,
                                          "ref_offset": 0.1, "position_setpoint": 9.0})
    np.testing.assert_allclose(res["reference"], 0.3 * np.sin(1.5 * res["time"]) + 0.1, atol=1e-14)


def test_observer_law_compensates_an_estimated_current_through_fmu(controller_fmu):
    # vehicle held at rest (position 0) while the thruster pushes 0.135 N: the quadratic observer infers the
    # current holding it, u^ = 0 - sqrt(T/C_d) = -0.05 m/s, and the observer law's compensation is
    # F_c = C_d [(0 - u^)|0 - u^| - 0] = +C_d u^2 = T (after the transients of F and L: 20 s >> 1 s)
    T = 54.0 * 0.05 ** 2
    res = fmpy.simulate_fmu(str(controller_fmu), stop_time=20.0, output_interval=0.1,
                            start_values={"law": 1, "thrust": T, "position_setpoint": 0.0})
    assert res["current_estimate"][-1] == pytest.approx(-0.05, rel=1e-9)
    assert res["current_compensation"][-1] == pytest.approx(T, rel=1e-9)
    assert res["force_demand"][-1] == pytest.approx(T, rel=1e-9)  # zero error: F = F_c
    cv = 1000 * math.pi ** 3 / 16 * 0.075 ** 2 * 0.015 ** 2
    assert res["voltage"][-1] == pytest.approx(math.sqrt(T / cv) / 4.0, rel=1e-9)  # steady-map inverse


@pytest.mark.parametrize("name,value", [("mass", -1.0), ("mass", 0.0), ("V_max", 0.0), ("V_max", -6.0)])
def test_bad_parameter_is_reported(controller_fmu, name, value):
    res, msgs = simulate_logged(controller_fmu, stop_time=1.0, start_values={name: value})
    text = errors(msgs)
    assert f"'{name}' = {value!r} must be > 0" in text
    assert not any(s == "FATAL" for s, _ in msgs)
    assert np.all(np.isfinite(res["voltage"]))  # never a silent NaN


def test_bad_integer_parameter_is_reported(controller_fmu):
    res, msgs = simulate_logged(controller_fmu, stop_time=1.0, start_values={"law": 3})
    assert "'law' = 3 must be 0 or 1" in errors(msgs)


@pytest.mark.parametrize("name", ["position", "thrust"])
def test_nan_input_is_reported(controller_fmu, name):
    inp = np.array([(0.0, 0.1), (0.5, float("nan"))], dtype=[("time", float), (name, float)])
    res, msgs = simulate_logged(controller_fmu, stop_time=1.0, input=inp)
    assert f"input '{name}' is nan" in errors(msgs)
    assert np.all(np.isfinite(res["voltage"]))
    assert res["time"][-1] < 1.0  # the run stopped at the bad input


def test_rollback_restores_filters(controller_fmu, tmp_path):
    md = fmpy.read_model_description(str(controller_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = fmpy.extract(str(controller_fmu), str(tmp_path / "x"))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="Controller", instanceName="c")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setInteger([vr["law"]], [1])
    fmu.setBoolean([vr["use_reference"]], [True])
    fmu.exitInitializationMode()
    out = [vr[n] for n in ("voltage", "current_estimate", "velocity_estimate", "force_demand", "reference")]

    def advance(n, t):
        for k in range(n):
            fmu.setReal([vr["position"], vr["thrust"]], [0.02 * math.sin(t), 0.1 + 0.05 * math.cos(3 * t)])
            fmu.doStep(t, 0.01)
            t += 0.01
        return fmu.getReal(out), t

    _, t = advance(50, 0.0)
    state = fmu.getFMUstate()
    a, _ = advance(30, t)
    fmu.setFMUstate(state)
    b, _ = advance(30, t)
    assert a == b  # bit-identical after rollback: filters, previous samples and time restored
    assert a[1] != 0.0 and a[2] != 0.0  # the observer really has state
    fmu.freeFMUstate(state)
    fmu.terminate()
    fmu.freeInstance()
