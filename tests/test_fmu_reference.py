"""Today's units against the reference trajectories stored before the step-cost work.

Every output of every scenario (tests/fmu_reference.py) within 1e-12 of its channel's largest
magnitude; the FMUs equal the physics units bit for bit; the Ocean over 24 h against a
numpy.longdouble evaluation of the same sum, and independent of the communication step.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_reference import DATA, run, scenarios

REF = np.load(DATA)


@pytest.mark.parametrize("name", sorted(scenarios()))
def test_outputs_match_the_stored_reference(name):
    t, y, outs = run(name)
    t_ref, y_ref, names = REF[name + "/t"], REF[name + "/y"], list(REF[name + "/names"])
    assert outs == names
    assert np.array_equal(t, t_ref)
    assert y.shape == y_ref.shape and y.shape[0] > 50
    scale = np.max(np.abs(y_ref), axis=0)
    err = np.max(np.abs(y - y_ref), axis=0)
    bad = {n: (float(e), float(s)) for n, e, s in zip(outs, err, scale) if e > 1e-12 * s}
    assert not bad, f"outputs off the reference (max |dy|, max |y_ref|): {bad}"


def _fmu_run(path, unit, params, h, n, inputs):
    from vrtcosim.units.api import NS
    from vrtcosim.units.fmu import FmuUnit
    from vrtcosim.units.python import slave_class

    spec = slave_class(unit).SPEC
    ins = [v.name for v in spec if v.causality == "input"]
    outs = [v.name for v in spec if v.causality == "output"]
    u = FmuUnit(unit, path)
    u.setup(params, 0, None)
    u.bind(ins, outs)
    for k, v in inputs(0, 0.0).items():
        u.set_value(k, v)
    u.exit_initialization()
    h_ns = int(round(h * NS))
    rows = []
    for k in range(n):
        vals = inputs(k, (k * h_ns + h_ns) / NS)
        if ins:
            u.set_inputs([vals.get(i, 0.0) for i in ins])
        u.step(k * h_ns, h_ns)
        rows.append(list(u.get_outputs()))
    u.terminate()
    u.free()
    return np.array(rows)


@pytest.mark.parametrize("name", ["thruster_random_slug", "vehicle_random_inertia", "controller_observer_1ms",
                                  "ocean_default_1ms"])
def test_fmu_equals_physics_unit_bit_for_bit(name, built_fmus):
    unit, params, h, n, inputs, _ = scenarios()[name]
    n = min(n, 3000)
    y_fmu = _fmu_run(built_fmus[unit], unit, params, h, n, inputs)
    _, y_phys, _ = run(name, (unit, params, h, n, inputs, n))
    assert y_fmu.shape == y_phys.shape
    assert np.array_equal(y_fmu, y_phys)


def _longdouble_current(model, t):
    ld = np.longdouble
    om, ph, amp = (np.asarray(a, dtype=ld) for a in (model.omega, model.phase, model.amp_u))
    arg = np.asarray(t, dtype=ld)[:, None] * om[None, :] + ph[None, :]
    return np.cos(arg) @ amp + ld(model.p.mean_current)


def test_ocean_over_24_hours_against_longdouble():
    from vrtcosim_fmus.ocean.physics import OceanModel

    m = OceanModel.from_dict({})
    m.validate()
    m.initialize(0.0)
    sigma = math.sqrt(m.synthesized_variance())
    r = np.random.Generator(np.random.PCG64(3))
    t = np.sort(np.concatenate([r.uniform(0.0, 86400.0, 300), 86400.0 - 0.001 * np.arange(300)]))
    got = []
    for tk in t:
        m.step(float(tk), 0.0)
        got.append(m.outputs()["current_velocity"])
    ref = _longdouble_current(m, t)
    err = np.max(np.abs(np.asarray(got, dtype=np.longdouble) - ref))
    assert float(err) < 1e-9 * sigma


def test_ocean_series_identical_for_any_step():
    from vrtcosim_fmus.ocean.physics import OceanModel

    def series(h_ns, n):
        m = OceanModel.from_dict({"seed": 4})
        m.validate()
        m.initialize(0.0)
        out = {}
        for k in range(n):
            t, h = k * h_ns / 1e9, h_ns / 1e9
            m.step(t, h)
            o = m.outputs()
            out[t + h] = (o["current_velocity"], o["current_acceleration"], o["surface_elevation"])
        return out

    a = series(1_000_000, 3000)  # 1 ms
    b = series(7_000_000, 400)  # 7 ms
    c = series(100_000_000, 30)  # 100 ms
    common = sorted(set(a) & set(b))
    assert len(common) > 100
    assert all(a[t] == b[t] for t in common)
    assert all(a[t] == c[t] for t in set(a) & set(c))
    # a restart in the middle (state restored) gives the same values
    m = OceanModel.from_dict({"seed": 4})
    m.validate()
    m.initialize(0.0)
    for k in range(500):
        m.step(k * 1e-3, 1e-3)
    st = m.get_state()
    m2 = OceanModel.from_dict({"seed": 4})
    m2.validate()
    m2.set_state(st)
    for k in range(500, 900):
        m2.step(k * 1_000_000 / 1e9, 1e-3)
        o = m2.outputs()
        assert (o["current_velocity"], o["current_acceleration"], o["surface_elevation"]) == a[k * 1_000_000 / 1e9 + 1e-3]
