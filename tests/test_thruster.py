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
    PAPER,
    SLUG,
    ThrusterModel,
    ThrusterParams,
    advance,
    impulse,
    mean_impulse,
    slug_cv,
    slug_waveform,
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
    for V, sat in ((10.0, 1.0), (-10.0, 1.0), (6.0, 1.0), (5.999, 0.0), (-3.0, 0.0)):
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


# --------------------------------------------- scalar short-step path (speed)
from vrtcosim_fmus.thruster import physics as P  # noqa: E402


def _random_short_cases(rng, n):
    """(T0, x0, f, h, tau, eta) covering every branch and the panel edges: rising (from rest,
    partly risen, T0 = Tss exactly and 1 ulp-ish below), falling (far above, just above Tss),
    stopped (f = 0); steps from 10 us to one cycle, starting/ending on or next to the
    expulsion kinks and quarter points, straddling them, crossing tau*/2 lag-grid points."""
    out = []
    for i in range(n):
        eta = [4.0, 4.0, 4.0, 2.0, 3.0, 6.5][i % 6]
        tau = [TAU, TAU, 0.1, 2.0][i % 4]
        r = 2.0 / eta
        m = max(2, math.ceil(4.0 * r))
        f = float(rng.uniform(0.2, 24.0))
        Tss = CV * f * f
        branch = i % 8
        if branch == 0:
            T0 = 0.0
        elif branch == 1:
            T0 = Tss * float(rng.uniform(0.0, 1.0))
        elif branch == 2:
            T0 = Tss
        elif branch == 3:
            T0 = Tss * (1.0 - 1e-12)
        elif branch == 4:
            T0 = Tss * (1.0 + 1e-12)
        elif branch == 5:
            T0 = Tss * float(rng.uniform(1.0, 30.0))
        else:  # stopped, residual thrust from up to 24 Hz
            T0, f = CV * float(rng.uniform(0.05, 24.0)) ** 2, 0.0
        kinks = [j * r / m for j in range(m + 1)] + [1.0]
        x0 = float(rng.uniform(0.0, 1.0))
        if i % 3 == 0:  # start on (or a hair beside) a kink
            x0 = (kinks[int(rng.integers(0, m + 1))] + float(rng.choice([0.0, 1e-13, -1e-13]))) % 1.0
        # phase-clock rate at t = 0 (f, or the residual pulsation sqrt(T0/C_v) when stopped)
        rate = f if f > 0 else math.sqrt(T0 / CV)
        if i % 5 == 0:  # end on (or a hair beside) a kink ahead, as a phase advance dx
            k_end = float(rng.choice(kinks[1:])) + math.floor(x0)
            dx = k_end - x0 if k_end > x0 else k_end + 1.0 - x0
            dx *= 1.0 + float(rng.choice([0.0, 1e-12, -1e-12]))
        else:
            dx = 10.0 ** float(rng.uniform(-5.0, math.log10(0.999)))
        dx = min(dx, 0.999)
        if f > 0:
            h = dx / f
        else:  # invert the stopped clock 2 tau log(1 + y0 t/2tau) = dx
            h = 2.0 * tau / rate * math.expm1(dx / (2.0 * tau))
        out.append((T0, x0, f, h, tau, eta))
    return out


def test_short_step_path_matches_array_path():
    """The scalar short-step impulse (the path co-simulation steps take) equals the array
    path on the same panels to round-off.  Both sum the same 10-node rule on the same panels
    with the same formulas; they differ only in math vs numpy exp/sin/log1p (1 ulp) and the
    summation order, a few 1e-16 relative per node, and the slug integrand is >= 0 so panels
    do not cancel: rtol 1e-12.  Two ill-conditioned corners, where EITHER implementation is
    only good to round-off of the thrust level, are bounded by 1e-15 eta max(T0, Tss) h
    (the step-average thrust to 1e-15 eta T) instead:
    * a sliver of expulsion: a step overlapping an expulsion by delta cycles has an impulse
      ~ (pi delta/r)^2 delta/dx of that scale, and a 1-ulp change of the phase moves it by
      ~1e-16/delta of itself, > 1e-12 for delta < 1e-4, i.e. impulse < ~1e-12 of the scale;
    * a step from rest shorter than 1e-3 tau/f: Tss + (T0 - Tss) e^(-f t/tau) cancels to
      ~1e-16 tau/(f t) relative.
    Everything else is held to rtol 1e-12 alone (it is at ~1e-14 and below)."""
    rng = np.random.default_rng(20240611)
    worst = 0.0
    n_lag = n_multi = n_rel = 0
    for T0, x0, f, h, tau, eta in _random_short_cases(rng, 4000):
        a = P._slug_impulse_short(T0, x0, f, h, CV, tau, eta)
        assert a is not None, (T0, x0, f, h, tau, eta)
        b = P._slug_impulse_arrays(T0, x0, f, h, CV, tau, eta)
        assert a >= 0.0 and b >= 0.0
        scale = eta * max(T0, CV * f * f) * h  # impulse at the peak thrust over the whole step
        if b >= 1e-12 * scale and not (T0 == 0.0 and f * h < 1e-3 * tau):
            worst = max(worst, abs(a - b) / b)
            n_rel += 1
        else:
            assert abs(a - b) <= 1e-15 * scale, (T0, x0, f, h, tau, eta, a, b)
        n_lag += (f > 0 and T0 != CV * f * f and f * h > tau / 2)
        n_multi += (x0 + f * h > 0.5) if f > 0 else 0
    assert worst <= 1e-12, worst
    # the cases did straddle lag-grid points and kinks; most are held to the relative bound
    # (the rest are mostly steps inside the ingestion, impulse 0 in both)
    assert n_lag > 100 and n_multi > 500 and n_rel > 2500


def test_short_step_path_against_quad():
    """Independent check of the short path: scipy quad of an independently written
    integrand (rising eq. 2, falling coth form, stopped 1/(1 + y0 t/2tau)^2), split at
    the expulsion kinks.  rtol 1e-11 (quad's own accuracy at epsrel 1e-13 on <= a few
    smooth pieces; the model's rule is ~1e-13)."""
    rng = np.random.default_rng(7)
    for T0, x0, f, h, tau, eta in _random_short_cases(rng, 120):
        y0 = math.sqrt(T0 / CV)
        Tss = CV * f * f
        if T0 <= Tss:
            def Tb(t):
                return Tss + (T0 - Tss) * math.exp(-f * t / tau)

            def xx(t):
                return x0 + f * t
        elif f > 0:
            def Tb(t):
                return CV * (f / math.tanh(f * t / (2 * tau) + math.atanh(f / y0))) ** 2

            def xx(t):
                return x0 + f * t
        else:
            def Tb(t):
                return CV * (y0 / (1 + y0 * t / (2 * tau))) ** 2

            def xx(t):
                return x0 + 2 * tau * math.log1p(y0 * t / (2 * tau))
        r = 2.0 / eta
        # kink times: phase k and k + r, found by bisection on the monotonic clock xx(t)
        kinks = []
        for k in (0.0, r, 1.0, 1.0 + r):
            target = math.floor(x0) + k
            if xx(0.0) < target < xx(h):
                lo, hi = 0.0, h
                for _ in range(200):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if xx(mid) < target else (lo, mid)
                kinks.append(0.5 * (lo + hi))
        # absolute floor: round-off of the thrust level (see test_short_step_path_matches_array_path)
        floor = 1e-15 * eta * max(T0, Tss) * h
        edges = [0.0] + sorted(kinks) + [h]
        ref = sum(quad(lambda t: Tb(t) * ref_w(xx(t), eta), a, b, epsabs=0.1 * floor, epsrel=1e-13, limit=200)[0]
                  for a, b in zip(edges[:-1], edges[1:]))
        got = P._slug_impulse_short(T0, x0, f, h, CV, tau, eta)
        assert got == pytest.approx(ref, rel=1e-11, abs=floor), (T0, x0, f, h, tau, eta)
        # the step's own path: closed forms (rising, stopped) and the shorter rules (falling)
        got = P.slug_impulse(T0, x0, f, h, CV, tau, eta)
        assert got == pytest.approx(ref, rel=1e-11, abs=floor), ("slug_impulse", T0, x0, f, h, tau, eta)
    # pieces where the closed form cancels: next to an expulsion's start or end, tiny steps,
    # nearly decayed and nearly settled units, a rise from (almost) rest
    cases = []
    for _ in range(150):
        eta = float(rng.choice([2.0, 4.0, 5.5]))
        r = 2.0 / eta
        tau = float(rng.uniform(0.1, 0.6))
        f = float(rng.choice([0.0, rng.uniform(1.0, 24.0)]))
        edge = float(rng.choice([0.0, r, 1.0])) + float(rng.choice([-1.0, 1.0])) * 10.0 ** rng.uniform(-7, -2)
        x0 = edge % 1.0
        h = 10.0 ** float(rng.uniform(-6.0, -2.0))
        Tss = CV * f * f
        T0 = float(rng.choice([1e-9, 1e-4, 0.3, 0.999999, 1.000001, 2.0])) * (Tss if f > 0 else CV * 400.0)
        cases.append((T0, x0, f, h, tau, eta))
    for T0, x0, f, h, tau, eta in cases:
        ref = _quad_reference(T0, x0, f, h, tau, eta)
        floor = 1e-15 * eta * max(T0, CV * f * f) * h
        got = P.slug_impulse(T0, x0, f, h, CV, tau, eta)
        assert got == pytest.approx(ref, rel=1e-11, abs=floor), ("edge", T0, x0, f, h, tau, eta)


def _quad_reference(T0, x0, f, h, tau, eta):
    """scipy quad of the independently written integrand, split at the kinks (as above)."""
    y0 = math.sqrt(T0 / CV)
    Tss = CV * f * f
    if T0 <= Tss:
        Tb = lambda t: Tss + (T0 - Tss) * math.exp(-f * t / tau)  # noqa: E731
        xx = lambda t: x0 + f * t  # noqa: E731
    elif f > 0:
        Tb = lambda t: CV * (f / math.tanh(f * t / (2 * tau) + math.atanh(f / y0))) ** 2  # noqa: E731
        xx = lambda t: x0 + f * t  # noqa: E731
    else:
        Tb = lambda t: CV * (y0 / (1 + y0 * t / (2 * tau))) ** 2  # noqa: E731
        xx = lambda t: x0 + 2 * tau * math.log1p(y0 * t / (2 * tau))  # noqa: E731
    r = 2.0 / eta
    kinks = []
    for k in (0.0, r, 1.0, 1.0 + r):
        target = math.floor(x0) + k
        if xx(0.0) < target < xx(h):
            lo, hi = 0.0, h
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if xx(mid) < target else (lo, mid)
            kinks.append(0.5 * (lo + hi))
    floor = 1e-15 * eta * max(T0, Tss) * h
    edges = [0.0] + sorted(kinks) + [h]
    return sum(quad(lambda t: Tb(t) * ref_w(xx(t), eta), a, b, epsabs=0.1 * floor, epsrel=1e-13, limit=200)[0]
               for a, b in zip(edges[:-1], edges[1:]))


def _array_reference_step(m, h, V):
    """One step of the pair with the array functions only (advance, _slug_impulse_arrays)."""
    fp, fm, _, _ = m.unit_frequencies(V)
    p, C_v = m.p, m.C_v
    net = 0.0
    for k, f in ((0, fp), (1, fm)):
        T0, x0 = m.Tbar[k], m.phase[k]
        if p.pulsation and p.waveform == SLUG:
            I = P._slug_impulse_arrays(T0, x0, f, h, C_v, p.tau_star, p.eta)
        else:
            I = impulse(T0, x0, f, h, C_v, p.tau_star, p.eta, p.waveform, p.pulsation)
        Tb, c = advance(T0, f, h, C_v, p.tau_star)
        m.Tbar[k] = max(0.0, float(Tb))
        m.phase[k] = float((x0 + float(c)) % 1.0)
        net += I if k == 0 else -I
    m.impulse += net
    m.step_average = net / h


def _array_reference_outputs(m, V):
    fp, fm, d, sat = m.unit_frequencies(V)
    p, C_v = m.p, m.C_v
    thr = sum((1 if k == 0 else -1) * float(P.instantaneous_thrust(
        m.Tbar[k], C_v * f * f, 2 * math.pi * m.phase[k], p.eta, p.waveform, p.pulsation))
        for k, f in ((0, fp), (1, fm)))
    return thr


@pytest.mark.parametrize("kw", [{}, {"eta": 3.0, "tau_star": 0.2}, {"waveform": PAPER}, {"pulsation": False}])
def test_model_step_matches_array_reference(kw):
    """ThrusterModel.step/outputs (scalar fast path) against the same step written with the
    array functions, from the same state each step: random voltages (sign reversals, zero,
    saturation) held over random steps of 0.1-20 ms and a few long ones (array path in both).
    rtol 1e-12 (see test_short_step_path_matches_array_path); the abs floor 1e-15 N is for
    nets that cancel between the two units."""
    rng = np.random.default_rng(11)
    fast = model(**kw)
    ref = model(**kw)
    V = 0.0
    for i in range(1500):
        if rng.uniform() < 0.3:
            V = float(rng.choice([0.0, rng.uniform(-7.0, 7.0), rng.uniform(1.0, 6.0)]))
        h = 10.0 ** float(rng.uniform(-4.0, math.log10(0.02))) if i % 97 else float(rng.uniform(0.05, 0.6))
        ref.set_state(fast.get_state())
        fast.step(i, h, {"voltage": V})
        _array_reference_step(ref, h, V)
        for k in (0, 1):
            assert fast.Tbar[k] == pytest.approx(ref.Tbar[k], rel=1e-12, abs=1e-300)
            assert abs((fast.phase[k] - ref.phase[k] + 0.5) % 1.0 - 0.5) <= 1e-14
        scale = 1e-15 + 1e-12 * (fast.Tbar[0] + fast.Tbar[1] + CV * 24.0 ** 2 * (fast.p.waveform == PAPER))
        assert abs(fast.step_average - ref.step_average) <= 1e-12 * abs(ref.step_average) + 1e-15, (i, h, V)
        out = fast.outputs({"voltage": V})
        assert abs(out["thrust"] - _array_reference_outputs(fast, V)) <= 1e-12 * abs(out["thrust"]) + scale


@pytest.mark.parametrize("h", [5e-3, 0.02, 0.5])
def test_falling_lag_settled_an_ulp_above_steady(h):
    """A falling lag settles a few ulp above Tss (Tss + (T0 - Tss) e fac^2 rounds back up),
    where sqrt(Tbar/C_v) can round to f itself: the lag-clock inverse then divided by zero
    (ZeroDivisionError after ~80 steps of 5 ms from 6 V to 5 V).  Now the step there is the
    steady one: its impulse equals that from T0 = Tss to round-off."""
    f = 20.0
    Tss = CV * f * f
    T0 = Tss
    while not (T0 > Tss and math.sqrt(T0 / CV) == f):
        T0 = math.nextafter(T0, 1.0)
    for x0 in (0.0, 0.3, 0.7):
        I = impulse(T0, x0, f, h, CV, TAU, ETA, SLUG, True)
        assert I == pytest.approx(impulse(Tss, x0, f, h, CV, TAU, ETA, SLUG, True), rel=1e-13)
    m = ThrusterModel(ThrusterParams(start_steady=True))
    m.initialize(0.0, {"voltage": 6.0})
    for i in range(int(0.9 / h) + 2):
        m.step(i * h, h, {"voltage": 5.0})
    assert m.Tbar[0] == pytest.approx(Tss, rel=1e-14)
