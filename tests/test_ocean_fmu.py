"""The Ocean FMU through fmpy: same series as the physics module, errors as messages, rollback."""
import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from fmu_util import errors, simulate_logged
from vrtcosim_fmus.ocean import physics as P


def reference(**kw):
    m = P.OceanModel(P.OceanParams(**kw))
    m.validate()
    m.initialize(0.0, {})
    return m


def test_validates_with_units_and_no_feedthrough(ocean_fmu):
    assert fmpy.validation.validate_fmu(str(ocean_fmu)) == []
    md = fmpy.read_model_description(str(ocean_fmu))
    var = {v.name: v for v in md.modelVariables}
    assert var["current_velocity"].unit == "m/s" and var["current_acceleration"].unit == "m/s2"
    assert var["wind_speed"].unit == "m/s" and var["omega_min"].unit == "rad/s" and var["depth"].unit == "m"
    assert var["current_std"].causality == "calculatedParameter" and var["current_std"].unit == "m/s"
    for name in ("mode", "seed", "n_components"):
        assert var[name].type == "Integer" and var[name].causality == "parameter"
    assert all(u.dependencies == [] for u in md.outputs)  # no inputs: the ocean never closes a loop
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 600.0, 0.1)


def test_default_run_is_the_physics_series(ocean_fmu):
    """600 s at the default 0.1 s step: every sample equals the closed-form sum at that time."""
    res = fmpy.simulate_fmu(str(ocean_fmu), output_interval=0.1)
    assert res["time"][-1] == pytest.approx(600.0)
    m = reference()
    ref = m.evaluate(res["time"])
    for name in ("current_velocity", "current_acceleration", "surface_elevation"):
        np.testing.assert_allclose(res[name], ref[name], rtol=0, atol=1e-12)
    # 600 s is ~100 wave periods: the record's std is near the spectrum's (loose: 1 record, see test_ocean)
    assert np.std(res["current_velocity"]) == pytest.approx(m.derived()["current_std"], rel=0.15)


def test_series_is_independent_of_the_step(ocean_fmu):
    a = fmpy.simulate_fmu(str(ocean_fmu), stop_time=7.0, output_interval=0.001, start_values={"seed": 4})
    b = fmpy.simulate_fmu(str(ocean_fmu), stop_time=7.0, output_interval=0.007, start_values={"seed": 4})
    assert len(b) == 1001
    np.testing.assert_allclose(a["time"][::7], b["time"], rtol=0, atol=1e-12)
    for name in ("current_velocity", "current_acceleration"):
        np.testing.assert_allclose(a[name][::7], b[name], rtol=0, atol=1e-12)


def test_constant_and_sine_modes_through_fmu(ocean_fmu):
    c = fmpy.simulate_fmu(str(ocean_fmu), stop_time=5.0, output_interval=0.5,
                          start_values={"mode": 1, "mean_current": 0.05, "wind_speed": 0.0})
    assert np.all(c["current_velocity"] == 0.05) and np.all(c["current_acceleration"] == 0.0)
    s = fmpy.simulate_fmu(str(ocean_fmu), stop_time=5.0, output_interval=0.5,
                          start_values={"mode": 2, "sine_amplitude": 0.03, "sine_omega": 1.3})
    np.testing.assert_allclose(s["current_velocity"], 0.03 * np.sin(1.3 * s["time"]), atol=1e-15)
    np.testing.assert_allclose(s["current_acceleration"], 0.039 * np.cos(1.3 * s["time"]), atol=1e-15)


@pytest.mark.parametrize("start,msg", [
    ({"wind_speed": 0.0}, "'wind_speed' = 0.0 must be > 0 in Pierson-Moskowitz mode"),
    ({"omega_min": 2.0, "omega_max": 1.0}, "'omega_max' = 1.0 must be > omega_min"),
    ({"n_components": 0}, "'n_components' = 0 must be between 1 and"),
    ({"depth": -2.0}, "'depth' = -2.0 must be >= 0"),
    ({"mode": 7}, "'mode' = 7 must be 0 (Pierson-Moskowitz), 1 (constant) or 2 (single sine)"),
])
def test_bad_parameter_is_reported(ocean_fmu, start, msg):
    res, msgs = simulate_logged(ocean_fmu, stop_time=1.0, output_interval=0.1, start_values=start)
    text = errors(msgs)
    assert "bad parameter" in text and msg in text, text
    assert not any(s == "FATAL" for s, _ in msgs)
    assert np.all(np.isfinite(res["current_velocity"]))  # never a silent NaN


def _open(fmu_path, tmp_path, name):
    md = fmpy.read_model_description(str(fmu_path))
    unzip = fmpy.extract(str(fmu_path), str(tmp_path / name))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="Ocean", instanceName=name)
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def test_calculated_parameters(ocean_fmu, tmp_path):
    fmu, vr = _open(ocean_fmu, tmp_path, "calc")
    names = ["current_std", "current_acceleration_std", "band_energy_fraction", "peak_omega",
             "velocity_peak_omega", "significant_wave_height"]
    got = dict(zip(names, fmu.getReal([vr[n] for n in names])))
    want = reference().derived()
    for n in names:
        assert got[n] == pytest.approx(want[n], rel=1e-12), n
    fmu.terminate()
    fmu.freeInstance()


def test_rollback_and_serialized_state(ocean_fmu, tmp_path):
    fmu, vr = _open(ocean_fmu, tmp_path, "a")
    out = [vr["current_velocity"], vr["current_acceleration"], vr["surface_elevation"]]
    t, h = 0.0, 0.1
    for _ in range(100):
        fmu.doStep(t, h)
        t += h
    state = fmu.getFMUstate()
    blob = fmu.serializeFMUstate(state)

    def advance(f, n, t):
        rows = []
        for _ in range(n):
            f.doStep(t, h)
            t += h
            rows.append(f.getReal(out))
        return rows

    a = advance(fmu, 30, t)
    fmu.setFMUstate(state)
    assert advance(fmu, 30, t) == a  # bit-identical after rollback
    other, _ = _open(ocean_fmu, tmp_path, "b")
    restored = other.deSerializeFMUstate(blob)
    other.setFMUstate(restored)
    assert advance(other, 30, t) == a  # and in another instance, from the serialized bytes
    for f, s in ((fmu, state), (other, restored)):
        f.freeFMUstate(s)
        f.terminate()
        f.freeInstance()
