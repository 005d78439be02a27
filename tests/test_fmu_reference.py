"""Today's units against the reference trajectories stored before the step-cost work.

Every output of every scenario (tests/fmu_reference.py) within its tolerance of the stored value,
relative to the channel's largest magnitude; the FMUs equal the physics units bit for bit; the
Ocean over 24 h against a numpy.longdouble evaluation of the same sum, and independent of the
communication step.

The tolerances (tests/data/fmu_reference_tolerance.json, written by
``python tests/fmu_reference.py --tolerances``) are 10x the largest deviation measured over every
floating-point variant the measuring CPU runs (OpenBLAS kernels, numpy's SIMD targets), never
below 1e-12 nor above 1e-9.  Measured on an AMD EPYC (AVX2; Prescott, Nehalem, Sandybridge and
Haswell kernels, numpy with and without its AVX2 targets):

  scenario                          largest deviation   spread between variants   tolerance
  thruster_*, vehicle_*, ocean_sine      0                  0                       1e-12
  controller_pd_1ms                      3.9e-14            0                       1e-12
  controller_observer_1ms                1.5e-13            0                       1.5e-12
  controller_observer_linear_10ms        7.3e-12            0                       7.3e-11
  controller_reference_5ms               5.7e-13            0                       5.7e-12
  ocean_default_100ms                    1.4e-13            8.1e-16                 1.4e-12
  ocean_default_1ms, ocean_other_sea     1.5e-14            6.5e-16                 1e-12

The controller's deviations are not the CPU's: its constant matrices come from an exponential in
plain floats with correctly rounded sums (no BLAS), identical on every variant (with the BLAS products
and solve it had before, the spread between variants was 2.9e-12 here and 2.6e-12 on an AVX-512
Xeon); what remains is the change of that arithmetic since the file was stored, carried forward by the observer's loop
(controller_observer_linear_10ms: the linearised observer with the paper's time constant and a
10 ms step, the loop with the least damping per step).  The ocean's spread is numpy's SIMD cos
and BLAS's dot product: below 1e-15.  test_the_reference_holds_under_every_variant re-runs these
tests under each variant this CPU can execute.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cpu_variants import cpu_model, variants
from fmu_reference import CEILING, DATA, FLOOR, TOLERANCE, run, scenarios

REF = np.load(DATA)
TOL = json.loads(TOLERANCE.read_text())["scenarios"]


@pytest.mark.parametrize("name", sorted(scenarios()))
def test_outputs_match_the_stored_reference(name):
    t, y, outs = run(name)
    t_ref, y_ref, names = REF[name + "/t"], REF[name + "/y"], list(REF[name + "/names"])
    assert outs == names
    assert np.array_equal(t, t_ref)
    assert y.shape == y_ref.shape and y.shape[0] > 50
    scale = np.max(np.abs(y_ref), axis=0)
    err = np.max(np.abs(y - y_ref), axis=0)
    tol = [TOL[name][n]["tolerance"] for n in outs]
    assert all(FLOOR <= t <= CEILING for t in tol)
    bad = {n: (float(e), float(s), t) for n, e, s, t in zip(outs, err, scale, tol) if e > t * (s if s > 0 else 1.0)}
    assert not bad, f"outputs off the reference (max |dy|, max |y_ref|, relative tolerance): {bad}"


def test_every_scenario_and_output_has_a_measured_tolerance():
    for name in scenarios():
        names = [str(n) for n in REF[name + "/names"]]
        assert sorted(TOL[name]) == sorted(names), name


@pytest.mark.slow
@pytest.mark.parametrize("variant", [v[0] for v in variants()])
def test_the_reference_holds_under_every_variant(variant):
    """The comparisons with stored floats, re-run in a fresh process under another kernel or SIMD target."""
    env, why = next((e, w) for n, e, w in variants() if n == variant)
    if why:
        pytest.skip(f"{variant} cannot run on this CPU ({cpu_model()}): {why}")
    here = Path(__file__).resolve().parent
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                        str(here / "test_fmu_reference.py"), "-k", "stored_reference or longdouble"],
                       env={**os.environ, **env}, capture_output=True, text=True, cwd=here.parent, timeout=600)
    tail = r.stdout.strip().splitlines()[-1:]
    assert r.returncode == 0, f"{variant} ({env}): {r.stdout[-3000:]}{r.stderr[-2000:]}"
    assert tail and " passed" in tail[0] and "failed" not in tail[0], tail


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
