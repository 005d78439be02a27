"""Thruster physics (fmus/thruster/physics.py) without FMI, against analytic solutions.

Tolerances: the model is closed-form (lag, phase, mean impulse) or Gauss-Legendre
quadrature documented at ~1e-13 relative (slug impulse), so "exact" comparisons use
rtol 1e-11..1e-12 (a few hundred round-offs accumulated over hundreds of steps).
References are written independently here (own waveform, own coth/Riccati closed
forms, scipy quad / solve_ivp), not by calling the model's helpers.
"""
import json
import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from vrtcosim_fmus.thruster.physics import (
    PAPER, SLUG, ThrusterModel, ThrusterParams, advance, impulse, mean_impulse, slug_cv, slug_waveform,
    thrust_series,
)

TAU = 0.38
ETA = 4.0
CV = 1000.0 * math.pi ** 3 / 16.0 * 0.075 ** 2 * 0.015 ** 2  # eq. 1 with the default D, L


def ref_w(x, eta=ETA):
    """Independent slug waveform, x in cycles."""
    x = x % 1.0
    r = 2.0 / eta
    return eta * math.sin(math.pi * x / r) ** 2 if x < r else 0.0


def model(**kw):
    v0 = kw.pop("_v0", 0.0)
    m = ThrusterModel(ThrusterParams(**kw))
    m.validate()
    m.initialize(0.0, {"voltage": v0})
    return m


def run(m, V, h, n):
    for i in range(n):
        m.step(i * h, h, {"voltage": V})
    return m


# ------------------------------------------------------------------ eq. 1
def test_cv_default_and_steady_thrust():
    m = ThrusterModel()
    # common design numbers: C_v = 2.452e-3 N/Hz2, 0.98 N at 20 Hz (5 V), T_max = 1.41 N at 6 V
    assert m.C_v == pytest.approx(CV, rel=1e-15)
    assert m.C_v == pytest.approx(2.4526e-3, rel=1e-4)
    assert m.stroke_length == pytest.approx(0.075)
    out = m.outputs({"voltage": 5.0})
    assert out["frequency"] == 20.0
    assert out["steady_thrust"] == pytest.approx(0.98106, rel=1e-4)
    assert m.max_thrust == pytest.approx(CV * 24.0 ** 2)
    assert slug_cv(1000.0, 0.015, 0.075) == pytest.approx(CV, rel=1e-15)


@pytest.mark.parametrize("kind", [SLUG, PAPER])
@pytest.mark.parametrize("x0", [0.0, 0.13, 0.77])
def test_cycle_mean_equals_eq1(kind, x0):
    """At steady state the thrust averaged over one pulsation period is C_v f^2 (eq. 1)."""
    m = ThrusterModel(ThrusterParams(waveform=kind, start_steady=True))
    m.initialize(0.0, {"voltage": 4.0})
    m.phase[0] = x0
    f = 16.0
    m.step(0.0, 1.0 / f, {"voltage": 4.0})
    assert m.step_average == pytest.approx(CV * f * f, rel=1e-12)
    # independent: the waveform itself has mean 1 (slug) / 0 (sine), via quad
    if kind == SLUG:
        assert quad(lambda x: ref_w(x), 0, 1, points=[0.5])[0] == pytest.approx(1.0, rel=1e-12)


def test_waveform_shapes():
    x = np.linspace(0.0, 1.0, 100001)
    w = slug_waveform(2 * np.pi * x, ETA)
    assert w.min() >= 0.0 and w.max() == pytest.approx(ETA, rel=1e-8)  # peak eta, never pulls
    assert np.allclose(w, [ref_w(v) for v in x], rtol=0, atol=1e-12)
    # eq. 5 as printed swings to Tbar - eta Tss = -3 Tss at steady state
    m = ThrusterModel(ThrusterParams(waveform=PAPER, start_steady=True))
    m.initialize(0.0, {"voltage": 5.0})
    m.phase[0] = 0.75  # sin = -1
    assert m.outputs({"voltage": 5.0})["thrust"] == pytest.approx(-3.0 * CV * 400.0, rel=1e-12)


# --------------------------------------------------------------- eqs. 2-3
@pytest.mark.parametrize("V", [1.3, 5.0, 6.0])
def test_rise_from_rest_is_eq2(V):
    f = 4.0 * V
    Tss = CV * f * f
    m = model()
    h = 1e-3
    t = 0.0
    for target in (0.005, 0.02, 0.057, 0.2):
        n = round((target - t) / h)
        for i in range(n):
            m.step(t, h, {"voltage": V})
            t += h
        exact = Tss * (1.0 - math.exp(-t * f / TAU))
        assert m.outputs({"voltage": V})["mean_thrust"] == pytest.approx(exact, rel=1e-12)


def test_95_percent_at_three_time_constants():
    f = 20.0
    Tss = CV * f * f
    m = model()
    m.step(0.0, 3 * TAU / f, {"voltage": 5.0})
    assert m.Tbar[0] == pytest.approx(Tss * (1 - math.exp(-3.0)), rel=1e-14)
    assert m.Tbar[0] >= 0.95 * Tss
    m = model()
    m.step(0.0, math.log(20.0) * TAU / f, {"voltage": 5.0})  # the exact 95 % time, 2.996 tau*/f
    assert m.Tbar[0] == pytest.approx(0.95 * Tss, rel=1e-13)


@pytest.mark.parametrize("V0,V1", [(0.0, 5.0), (6.0, 2.0), (6.0, 0.0), (3.0, -4.0), (-5.0, 0.5)])
def test_exact_any_step(V0, V1):
    """500 steps of 1 ms give the same state as one step of 0.5 s (exact, not Euler)."""
    a = ThrusterModel(ThrusterParams(start_steady=True))
    a.initialize(0.0, {"voltage": V0})
    b = ThrusterModel(ThrusterParams(start_steady=True))
    b.initialize(0.0, {"voltage": V0})
    a.phase = [0.3, 0.6]
    b.phase = [0.3, 0.6]
    run(a, V1, 1e-3, 500)
    b.step(0.0, 0.5, {"voltage": V1})
    for k in (0, 1):
        assert a.Tbar[k] == pytest.approx(b.Tbar[k], rel=1e-11, abs=1e-15)
        d = (a.phase[k] - b.phase[k] + 0.5) % 1.0 - 0.5
        assert abs(d) < 1e-10
    assert a.impulse == pytest.approx(b.impulse, rel=1e-11, abs=1e-15)


# ------------------------------------------------------ step-averaged impulse
def _ref_rise_thrust(t, f, eta=ETA, kind=SLUG, x0=0.0):
    Tss = CV * f * f
    Tb = Tss * (1.0 - math.exp(-t * f / TAU))
    x = x0 + f * t
    if kind == SLUG:
        return Tb * ref_w(x, eta)
    return Tb + eta * Tss * math.sin(2 * math.pi * x)


def _ref_impulse(fun, t_end, kinks):
    pts = sorted(k for k in kinks if 0 < k < t_end)
    edges = [0.0] + pts + [t_end]
    return sum(quad(fun, a, b, epsabs=0, epsrel=1e-13, limit=200)[0] for a, b in zip(edges[:-1], edges[1:]))


@pytest.mark.parametrize("kind", [SLUG, PAPER])
@pytest.mark.parametrize("h", [1e-3, 7e-3, 0.0173, 0.5])
def test_step_average_integrates_to_exact_impulse(kind, h):
    """sum(thrust_step_average * h) = quad of the instantaneous thrust, for steps not
    commensurate with the 50 ms pulsation period too."""
    V, f, t_end = 5.0, 20.0, 0.5
    n = math.ceil(t_end / h - 1e-9)
    m = model(waveform=kind)
    total = 0.0
    t = 0.0
    for i in range(n):
        hi = min(h, t_end - t)
        m.step(t, hi, {"voltage": V})
        total += m.outputs({"voltage": V})["thrust_step_average"] * hi
        t += hi
    kinks = [k / (2 * f) for k in range(int(2 * f * t_end) + 2)]
    ref = _ref_impulse(lambda s: _ref_rise_thrust(s, f, kind=kind), t_end, kinks)
    assert total == pytest.approx(ref, rel=1e-11)
    assert m.impulse == pytest.approx(ref, rel=1e-11)


@pytest.mark.parametrize("f1", [0.0, 8.0])
def test_decay_impulse_against_closed_form(f1):
    """Falling branch: impulse vs quad of an independently written Riccati solution."""
    y0, x0 = 24.0, 0.35
    T0 = CV * y0 * y0

    def thrust(t):
        if f1 > 0:  # y = f coth(f t/(2 tau) + acoth(y0/f)), phase at f
            a0 = math.atanh(f1 / y0)
            y = f1 / math.tanh(f1 * t / (2 * TAU) + a0)
            x = x0 + f1 * t
        else:  # y = y0/(1 + y0 t/(2 tau)), phase clock = integral of y
            y = y0 / (1 + y0 * t / (2 * TAU))
            x = x0 + 2 * TAU * math.log1p(y0 * t / (2 * TAU))
        return CV * y * y * ref_w(x)

    for h in (0.0123, 0.3):
        I = impulse(T0, x0, f1, h, CV, TAU, ETA, SLUG, True)
        ref = _ref_impulse(thrust, h, list(np.linspace(0, h, 400)[1:-1]))
        assert I == pytest.approx(ref, rel=1e-10)
        # and the mean part against its own analytic integral
        Im = mean_impulse(T0, f1, h, CV, TAU)
        thr_mean = (lambda t: CV * (f1 / math.tanh(f1 * t / (2 * TAU) + math.atanh(f1 / y0))) ** 2) if f1 > 0 \
            else (lambda t: CV * (y0 / (1 + y0 * t / (2 * TAU))) ** 2)
        assert Im == pytest.approx(quad(thr_mean, 0, h, epsabs=0, epsrel=1e-13)[0], rel=1e-12)


def test_impulse_additive_and_huge_steps():
    """Impulse over [0, a+b] = over [0, a] + over [a, b]; a 1000 s step stays exact."""
    for V0, V1 in ((0.0, 5.0), (6.0, 0.3), (6.0, 0.0)):
        a = ThrusterModel(ThrusterParams(start_steady=True))
        a.initialize(0.0, {"voltage": V0})
        b = ThrusterModel(ThrusterParams(start_steady=True))
        b.initialize(0.0, {"voltage": V0})
        a.step(0.0, 1000.0, {"voltage": V1})
        b.step(0.0, 400.123, {"voltage": V1})
        b.step(400.123, 599.877, {"voltage": V1})
        assert a.impulse == pytest.approx(b.impulse, rel=1e-11)
        assert np.isfinite(a.impulse)
        # and pulsation only redistributes the impulse within a cycle
        f1 = 4.0 * V1
        Im = mean_impulse(CV * (4 * V0) ** 2, f1, 1000.0, CV, TAU)
        if f1 > 0:
            assert abs(a.impulse - Im) <= ETA * CV * f1 * f1 / f1


# ---------------------------------------------------------------- decay
@pytest.mark.parametrize("V1", [0.0, 2.0])
def test_decay_matches_riccati_and_ode(V1):
    """V drops from 6 V: Tbar falls monotonically and finitely; closed form vs solve_ivp of
    dTbar/dt = (Tss - Tbar) max(f, sqrt(Tbar/C_v))/tau*."""
    f = 4.0 * V1
    Tss = CV * f * f
    T0 = CV * 24.0 ** 2
    sol = solve_ivp(lambda t, T: (Tss - T) * max(f, math.sqrt(max(T[0], 0.0) / CV)) / TAU, (0, 2.0), [T0],
                    method="DOP853", rtol=1e-12, atol=1e-15, dense_output=True)
    ts = np.linspace(0, 2.0, 401)
    m = ThrusterModel(ThrusterParams(start_steady=True))
    m.initialize(0.0, {"voltage": 6.0})
    prev = m.Tbar[0]
    for i in range(1, ts.size):
        m.step(ts[i - 1], ts[i] - ts[i - 1], {"voltage": V1})
        T = m.Tbar[0]
        assert math.isfinite(T) and Tss <= T <= prev
        prev = T
        assert T == pytest.approx(sol.sol(ts[i])[0], rel=1e-9)
    Tb, _ = advance(T0, f, ts, CV, TAU)
    if f == 0:  # independent closed form of the stopped thruster, y0/(1 + y0 t/2tau*)
        ref = CV * (24.0 / (1 + 24.0 * ts / (2 * TAU))) ** 2
    else:
        ref = CV * (f / np.tanh(f * ts / (2 * TAU) + math.atanh(f / 24.0))) ** 2
    assert np.allclose(Tb, ref, rtol=1e-12, atol=0)
    assert m.Tbar[0] < (0.02 if f == 0 else 1.001 * Tss) * (T0 if f == 0 else 1.0)


# ------------------------------------------------- saturation, sign, phase
def test_saturation_and_sign():
    m = model()
    for V, sat in ((10.0, 1.0), (-10.0, 1.0), (6.0, 0.0), (-3.0, 0.0)):
        out = m.outputs({"voltage": V})
        assert out["saturated"] == sat
        assert out["frequency"] == 4.0 * min(abs(V), 6.0)
        assert out["steady_thrust"] == pytest.approx(math.copysign(CV * out["frequency"] ** 2, V))
        assert out["direction"] == math.copysign(1.0, V)
    assert m.outputs({"voltage": 0.0})["direction"] == 0.0
    a, b = model(), model()
    run(a, 5.0, 1e-3, 200)
    run(b, -5.0, 1e-3, 200)
    oa, ob = a.outputs({"voltage": 5.0}), b.outputs({"voltage": -5.0})
    for k in ("thrust", "mean_thrust", "thrust_step_average", "impulse", "steady_thrust"):
        assert oa[k] == -ob[k]
    assert oa["mean_thrust"] > 0.9 and b.Tbar[0] == 0.0
    # a reversal: the +x unit decays while the -x unit rises; net = difference
    run(a, -5.0, 1e-3, 30)
    assert a.Tbar[0] > 0 and a.Tbar[1] > 0
    assert a.outputs({"voltage": -5.0})["mean_thrust"] == a.Tbar[0] - a.Tbar[1]
    # saturated command gives the V_max thrust
    c, d = model(), model()
    run(c, 9.0, 1e-3, 100)
    run(d, 6.0, 1e-3, 100)
    assert c.Tbar == d.Tbar


def test_phase_is_integral_of_f():
    """A rising ramp of V: phase = frac(sum f_k h), and the thrust has no jump at a V change."""
    m = model()
    h = 1e-3
    cycles = 0.0
    for i in range(400):
        V = 1.0 + 4.0 * i / 400
        before = m.outputs({"voltage": V})["thrust"]
        if i:
            assert before == m.outputs({"voltage": V - 0.01})["thrust"]  # slug: state-only
        m.step(i * h, h, {"voltage": V})
        cycles += 4.0 * V * h
    assert abs((m.phase[0] - cycles + 0.5) % 1.0 - 0.5) < 1e-12
    # the 2 pi f t form would differ by the phase of the ramp: not what we do
    assert abs((m.phase[0] - 20.0 * 0.4 + 0.5) % 1.0 - 0.5) > 0.1
    # a stopped thruster's residual pulses run on its own clock 2 tau* ln(1 + y0 t/2tau*)
    x0, T0 = m.phase[0], m.Tbar[0]
    m.step(0.4, 0.1, {"voltage": 0.0})
    y0 = math.sqrt(T0 / CV)
    assert abs((m.phase[0] - x0 - 2 * TAU * math.log1p(y0 * 0.1 / (2 * TAU)) + 0.5) % 1.0 - 0.5) < 1e-12


def test_no_pulsation_is_mean():
    m = model(pulsation=False)
    run(m, 5.0, 1e-3, 80)
    out = m.outputs({"voltage": 5.0})
    assert out["thrust"] == out["mean_thrust"]
    f = 20.0
    t = 0.08
    exact = CV * f * f * (t - TAU / f * (1 - math.exp(-f * t / TAU)))  # integral of eq. 2
    assert m.impulse == pytest.approx(exact, rel=1e-12)


# ------------------------------------------------------------ validation
@pytest.mark.parametrize("kw,name", [
    ({"nozzle_diameter": 0.0}, "nozzle_diameter"), ({"V_max": -1.0}, "V_max"), ({"rho": -3.0}, "rho"),
    ({"stroke_ratio": 0.0}, "stroke_ratio"), ({"tau_star": 0.0}, "tau_star"), ({"K_MC": float("nan")}, "K_MC"),
    ({"eta": 1.5}, "eta"), ({"waveform": 2}, "waveform"), ({"waveform": PAPER, "eta": -1.0}, "eta"),
])
def test_bad_parameters(kw, name):
    with pytest.raises(ValueError, match=f"'{name}'"):
        ThrusterModel(ThrusterParams(**kw)).validate()


def test_bad_inputs():
    m = model()
    with pytest.raises(ValueError, match="voltage"):
        m.step(0.0, 1e-3, {"voltage": float("nan")})
    with pytest.raises(ValueError, match="step size"):
        m.step(0.0, 0.0, {"voltage": 1.0})
    with pytest.raises(ValueError, match="voltage"):
        thrust_series(ThrusterParams(), [0.0, 1.0], [1.0, float("inf")])


def test_state_roundtrip_json():
    m = model()
    run(m, 5.0, 1e-3, 37)
    run(m, -3.0, 1e-3, 11)
    s = json.loads(json.dumps(m.get_state()))
    ref = m.outputs({"voltage": 2.0})
    run(m, 2.0, 1e-3, 50)
    after = m.outputs({"voltage": 2.0})
    n = model()
    n.set_state(s)
    assert n.outputs({"voltage": 2.0}) == ref
    run(n, 2.0, 1e-3, 50)
    assert n.outputs({"voltage": 2.0}) == after


# ----------------------------------------------------- vectorized evaluator
def test_thrust_series_matches_stepping():
    """10 kHz record of a stepped voltage: vectorized closed form = model stepped at 0.1 ms."""
    fs = 10000.0
    t = np.arange(0, 6000) / fs
    V = np.where(t < 0.1, 0.0, np.where(t < 0.3, 5.0, np.where(t < 0.45, -2.5, 0.0)))
    out = thrust_series(ThrusterParams(), t, V, step_average=True)
    m = model()
    thr, mean = [], []
    for i in range(t.size):
        o = m.outputs({"voltage": V[i]})
        thr.append(o["thrust"])
        mean.append(o["mean_thrust"])
        if i + 1 < t.size:
            m.step(t[i], t[i + 1] - t[i], {"voltage": V[i]})
    assert np.allclose(out["thrust"], thr, rtol=1e-9, atol=1e-12)
    assert np.allclose(out["mean_thrust"], mean, rtol=1e-9, atol=1e-12)
    assert out["step_average"].size == t.size - 1
    assert np.sum(out["step_average"]) / fs == pytest.approx(m.impulse, rel=1e-12)
    assert out["frequency"][1500] == 20.0 and out["steady_thrust"][4000] < 0
