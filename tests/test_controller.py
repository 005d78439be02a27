"""Controller physics (no FMI): PD law, exact discretisation, observer, low-pass, reference, steady map."""
import json
import math

import numpy as np
import pytest
import scipy.linalg

from vrtcosim_fmus.controller.physics import (
    DEFAULT_K_FORCE,
    ControllerModel,
    ControllerParams,
    equivalent_force_gain,
    expm,
    foh_discretization,
    lowpass_foh,
    thrust_of_voltage,
    voltage_for_force,
)
from vrtcosim_fmus.vehicle.physics import drag_step

# default design (shared context): C_v = rho pi^3/16 (5 D)^2 D^2 with D = 15 mm, C_d = 1/2 rho 4 d^2 1.2
C_V = 1000 * math.pi ** 3 / 16 * 0.075 ** 2 * 0.015 ** 2
C_D = 54.0
MASS = 1000 * math.pi * 0.15 ** 3
RT = 1e-12  # relative round-off budget of an 8x8 (14x14 augmented) matrix exponential chain over <= 2000 steps


def make(**kw):
    m = ControllerModel(ControllerParams(**kw))
    m.validate()
    return m


def inp(x=0.0, sp=0.0, T=0.0):
    return {"position": x, "position_setpoint": sp, "thrust": T}


def drive(m, h, n, x_of_t, sp_of_t=lambda t: 0.0, T_of_t=lambda t: 0.0, t0=0.0):
    """Step the model n times; the inputs passed to step(t, h) are the samples at t+h.  Returns times, outputs."""
    m.initialize(t0, inp(x_of_t(t0), sp_of_t(t0), T_of_t(t0)))
    ts, outs = [t0], [m.outputs(inp(x_of_t(t0), sp_of_t(t0), T_of_t(t0)))]
    t = t0
    for k in range(n):
        t1 = t0 + (k + 1) * h
        u = inp(x_of_t(t1), sp_of_t(t1), T_of_t(t1))
        m.step(t, h, u)
        t = t1
        ts.append(t)
        outs.append(m.outputs(u))
    return np.array(ts), {k: np.array([o[k] for o in outs]) for k in outs[0]}


# ----------------------------------------------------------------------------- numerics

def test_expm_matches_scipy_and_closed_form():
    rng = np.random.default_rng(1)
    for scale in (1e-3, 1.0, 30.0):
        A = rng.normal(size=(9, 9)) * scale
        np.testing.assert_allclose(expm(A), scipy.linalg.expm(A), rtol=1e-11, atol=1e-13 * np.abs(scipy.linalg.expm(A)).max())
    w = 7.3  # rotation: exp([[0, w], [-w, 0]]) = [[cos, sin], [-sin, cos]]
    np.testing.assert_allclose(expm(np.array([[0, w], [-w, 0]])),
                               [[math.cos(w), math.sin(w)], [-math.sin(w), math.cos(w)]], atol=1e-13)


def test_foh_is_exact_for_a_ramp_input():
    # tau y' = u - y with u = t: y = t - tau (1 - e^{-t/tau}) from y(0) = 0
    tau, h = 0.125, 0.3
    Phi, G0, G1 = foh_discretization(np.array([[-1 / tau]]), np.array([[1 / tau]]), h)
    y = 0.0
    for k in range(10):
        y = Phi[0, 0] * y + G0[0, 0] * k * h + G1[0, 0] * (k + 1) * h
        t = (k + 1) * h
        assert y == pytest.approx(t - tau * (1 - math.exp(-t / tau)), rel=RT)
    for hh in (1e-7, 1e-4, 0.01, 3.0):  # the scalar closed form used by the quadratic observer agrees
        a, b0, b1 = lowpass_foh(hh, tau)
        Phi, G0, G1 = foh_discretization(np.array([[-1 / tau]]), np.array([[1 / tau]]), hh)
        np.testing.assert_allclose([a, b0, b1], [Phi[0, 0], G0[0, 0], G1[0, 0]], rtol=1e-12, atol=1e-17)


def test_discretization_is_cached_per_step_size():
    m = make()
    m.initialize(0.0, inp())
    for k in range(5):
        m.step(k * 0.01, 0.01, inp())
    m.step(0.05, 0.02, inp())
    assert sorted(m._cache) == [0.01, 0.02]


# ----------------------------------------------------------------------------- PD law

def test_pd_constant_error_gives_K_e():
    m = make(K=3.0)
    ts, o = drive(m, 0.01, 50, lambda t: 0.1, lambda t: 0.4)  # e = 0.3 m from t0: at rest, no kick
    np.testing.assert_allclose(o["voltage"], 3.0 * 0.3, rtol=1e-13)
    np.testing.assert_allclose(o["position_error"], 0.3, rtol=1e-15)


@pytest.mark.parametrize("h", [1e-3, 1e-2, 0.1])
def test_pd_ramp_error_is_analytic_at_every_step_size(h):
    # e = r t  ->  V = K (r t + T_D r (1 - e^{-t/T_f})) for D(s) = K (1 + T_D s/(1 + T_f s)), exact under FOH
    K, TD, Tf, r = 4.0, 0.75, 0.05, 0.1
    m = make(K=K, T_D=TD, derivative_filter=Tf)
    ts, o = drive(m, h, int(round(2.0 / h)), lambda t: -r * t)
    expect = K * (r * ts + TD * r * (1 - np.exp(-ts / Tf)))
    np.testing.assert_allclose(o["voltage"], expect, rtol=RT, atol=1e-15)
    assert o["voltage"][-1] < 6.0  # below V_max: not clipped


def test_voltage_is_clipped_and_force_demand_is_not():
    m = make(K=4.0)
    ts, o = drive(m, 0.01, 10, lambda t: 0.0, lambda t: 5.0)  # K e = 20 V > V_max = 6 V
    np.testing.assert_allclose(o["voltage"], 6.0)
    np.testing.assert_allclose(o["force_demand"], C_V * (4 * 20.0) ** 2, rtol=1e-12)
    ts, o = drive(m, 0.01, 10, lambda t: 0.0, lambda t: -5.0)
    np.testing.assert_allclose(o["voltage"], -6.0)
    m = make(law=1, K_force=2.0)  # observer law: F = 2 N/m * 5 m > T_max = 1.41 N
    ts, o = drive(m, 0.01, 10, lambda t: 0.0, lambda t: 5.0)
    np.testing.assert_allclose(o["voltage"], 6.0)
    np.testing.assert_allclose(o["force_demand"], 10.0, rtol=1e-12)


def test_no_derivative_kick_at_t0_when_inputs_change_before_the_first_step():
    m = make(K=4.0)
    m.initialize(0.0, inp())
    o = m.outputs(inp(x=0.2, sp=0.5))  # master sets the inputs after initialisation
    assert o["voltage"] == pytest.approx(4.0 * 0.3, rel=1e-14)
    assert o["velocity_estimate"] == 0.0


# ----------------------------------------------------------------------------- reference (eq. 11)

@pytest.mark.parametrize("h", [1e-3, 1e-2])
def test_builtin_reference_and_its_pd_response_are_exact(h):
    A, w, K, TD, Tf = 0.15, 2.0, 4.0, 0.75, 0.05
    m = make(use_reference=True, ref_amplitude=A, ref_omega=w, K=K, T_D=TD, derivative_filter=Tf)
    ts, o = drive(m, h, int(round(3.0 / h)), lambda t: 0.0, lambda t: 123.0)  # setpoint input is ignored
    np.testing.assert_allclose(o["reference"], A * np.sin(w * ts), rtol=0, atol=1e-15)
    np.testing.assert_allclose(o["position_error"], A * np.sin(w * ts), rtol=0, atol=1e-15)
    # derivative filter T_f w' = e - w, w(0) = e(0) = 0, e = A sin(wt):
    a = w * Tf
    wf = A / (1 + a * a) * (np.sin(w * ts) - a * np.cos(w * ts) + a * np.exp(-ts / Tf))
    e = A * np.sin(w * ts)
    expect = K * (e + TD * (e - wf) / Tf)
    np.testing.assert_allclose(o["voltage"], expect, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- velocity filter, exactness

def test_velocity_estimate_of_a_ramp_is_analytic():
    # F(s) = wv^2/(s+wv)^2: ramp r t from rest -> v^ = r (1 - (1 + wv t) e^{-wv t})
    r, wv = 0.2, 40.0
    for h in (1e-3, 1e-2):
        m = make(velocity_filter_bandwidth=wv)
        ts, o = drive(m, h, int(round(1.0 / h)), lambda t: r * t)
        # round-off: ~1000 products with |state| <= 0.2 -> ~1e-13; a^ = wv^2 (x - p) - 2 wv q amplifies by wv^2
        np.testing.assert_allclose(o["velocity_estimate"], r * (1 - (1 + wv * ts) * np.exp(-wv * ts)),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(o["acceleration_estimate"], r * wv * wv * ts * np.exp(-wv * ts),
                                   rtol=0, atol=1e-12 * wv * wv)


def test_linear_system_state_is_step_size_independent_for_ramps():
    # position and setpoint ramps, constant thrust: FOH/ZOH are exact, so h = 1, 10, 100 ms agree to round-off
    states = []
    for h in (1e-3, 1e-2, 0.1):
        m = make(observer_form=1, law=1)
        drive(m, h, int(round(1.0 / h)), lambda t: 0.05 * t, lambda t: 0.3 - 0.1 * t, lambda t: 0.4)
        states.append(m.xi.copy())
    # round-off: the thrust-filter rate r' has the scale wv |T| = 16 N/s and relaxes to 0 -> absolute 1e-11
    np.testing.assert_allclose(states[0], states[1], rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(states[0], states[2], rtol=1e-11, atol=1e-11)


# ----------------------------------------------------------------------------- low-pass (eq. 20)

def _amplitude(ts, y, w):
    X = np.column_stack([np.sin(w * ts), np.cos(w * ts), np.ones_like(ts)])
    c, *_ = np.linalg.lstsq(X, y, rcond=None)
    return math.hypot(c[0], c[1])


@pytest.mark.parametrize("paper", [False, True])
def test_lowpass_minus_3db_point(paper):
    # linear form, x = 0: u^ = L(s) (-F(s) T / C2), so |u^| / (|F(j wc)| |T| / C2) = |L(j wc)|:
    # 1/sqrt(2) for tau = 1/wc (-3 dB at wc), 1/sqrt(1 + 0.4125^2) for the paper's tau = 0.4125/wc.
    # The thrust is held over each 1 ms step (staircase): amplitude factor sinc(wc h/2) = 1 - 1e-5, hence rel 1e-4.
    wc, wv, h = 8.0, 40.0, 1e-3
    m = make(observer_form=1, filter_cutoff=wc, velocity_filter_bandwidth=wv, paper_time_constant=paper)
    ts, o = drive(m, h, 8000, lambda t: 0.0, T_of_t=lambda t: math.sin(wc * t))
    sel = ts > 4.0  # transients (tau <= 0.125 s, 2/wv = 0.05 s) gone
    gain = _amplitude(ts[sel], o["current_estimate"][sel], wc) * m.C2 / (1 / (1 + (wc / wv) ** 2))
    expect = 1 / math.sqrt(2) if not paper else 1 / math.sqrt(1 + 0.4125 ** 2)
    assert gain == pytest.approx(expect, rel=1e-4)
    assert m.derived()["filter_time_constant"] == pytest.approx((0.4125 if paper else 1.0) / wc)


# ----------------------------------------------------------------------------- observer (eq. 17)

def _open_loop(m, T_of_t, uc, tend, h):
    """True quadratic-drag plant (exact vehicle integration) with thrust averaged over each step; returns u^ record."""
    M, Cd = MASS, C_D
    x = v = 0.0
    m.initialize(0.0, inp(0.0, 0.0, T_of_t(0.0)))
    t, us = 0.0, []
    for k in range(int(round(tend / h))):
        T = T_of_t(t + h / 2)  # midpoint = step average for the smooth signals used here to O(h^2)
        vr, d = drag_step(v - uc, T / M, Cd / M, h)
        x += d + uc * h
        v = vr + uc
        m.step(t, h, inp(x, 0.0, T))
        t += h
        us.append(m.outputs(inp(x, 0.0, T))["current_estimate"])
    return np.array(us), v


@pytest.mark.parametrize("T,uc", [(0.5, 0.1), (0.5, -0.1), (-0.3, 0.1), (0.0, 0.1)])
def test_quadratic_observer_recovers_a_constant_current(T, uc):
    # steady state: v = u_c + sign(T) sqrt(|T|/C_d), a = 0; the velocity filter is exact on the constant-velocity
    # ramp and the inverse is exact, so u^ -> u_c up to the decay of the start transient (drag time constant
    # M/(2 C_d |v_r|) ~ 1 s, 30 s run: e^-30) -> 1e-9.  With T = 0 the vehicle only coasts towards the water
    # velocity (v_r ~ M/(C_d t) = 6.5 mm/s at 30 s); the estimate then lags by ~ |v_r'| (2/wv + tau) -> 1e-6.
    m = make(observer_form=0)
    us, v = _open_loop(m, lambda t: T, uc, 30.0, 1e-3)
    assert us[-1] == pytest.approx(uc, abs=1e-9 if T != 0.0 else 1e-6)


def test_linear_observer_exact_at_trim_and_biased_away_from_it():
    vtrim, uc = 0.08, 0.05
    m = make(observer_form=1, trim_velocity=vtrim)
    us, v = _open_loop(m, lambda t: C_D * vtrim ** 2, uc, 30.0, 1e-3)  # v_r = v_trim: secant C2 is exact
    assert us[-1] == pytest.approx(uc, abs=1e-9)
    T = 0.5  # away from trim: u^ = v - C_d v_r|v_r|/C2 = u_c + v_r - v_r^2/v_trim (secant)
    m = make(observer_form=1, trim_velocity=vtrim)
    us, v = _open_loop(m, lambda t: T, uc, 30.0, 1e-3)
    vr = math.sqrt(T / C_D)
    assert us[-1] == pytest.approx(uc + vr - vr * vr / vtrim, abs=1e-9)
    m = make(observer_form=1, trim_velocity=vtrim, linearization=1)  # tangent C2 = 2 C_d v_trim
    us, v = _open_loop(m, lambda t: T, uc, 30.0, 1e-3)
    assert us[-1] == pytest.approx(uc + vr - vr * vr / (2 * vtrim), abs=1e-9)


def test_observer_rejects_thruster_pulsation():
    # eq. 5-like pulsation T = T0 (1 + 4 sin 2 pi 20 t): the same F on thrust and position makes M a^ - T^ the
    # filtered drag, so the pulsation cancels; what is left is the drag's nonlinearity acting on the ripple of
    # v_r, delta = 4 T0 / (M 2 pi f), second order: |u^ - u_c| <~ delta^2 / v_r.
    T0, f, uc = 0.5, 20.0, 0.1
    m = make(observer_form=0)
    us, v = _open_loop(m, lambda t: T0 * (1 + 4 * math.sin(2 * math.pi * f * t)), uc, 25.0, 1e-3)
    delta = 4 * T0 / (MASS * 2 * math.pi * f)
    err = np.abs(us[-5000:] - uc).max()
    assert err < delta ** 2 / math.sqrt(T0 / C_D)  # ~2.3e-5 m/s; measured ~7e-6


# ----------------------------------------------------------------------------- closed loop (eq. 18)

def _station_keeping(law, uc, K, tend=60.0, h=0.01, **kw):
    """Gauss-Seidel loop as the master runs it: thruster (steady map, ZOH of V(t)) -> vehicle -> controller."""
    Kf = equivalent_force_gain(K, C_V, 4.0, C_D, 0.08)
    m = make(law=law, K=K, K_force=Kf, **kw)
    x = v = 0.0
    m.initialize(0.0, inp())
    V = m.outputs(inp())["voltage"]
    t = 0.0
    for k in range(int(round(tend / h))):
        T = thrust_of_voltage(V, C_V, 4.0)
        vr, d = drag_step(v - uc, T / MASS, C_D / MASS, h)
        x += d + uc * h
        v = vr + uc
        u = inp(x, 0.0, T)
        m.step(t, h, u)
        t += h
        o = m.outputs(u)
        V = o["voltage"]
    return x, o


def test_observer_law_cancels_a_constant_current_pd_does_not():
    K, uc = 4.0 / 0.15, 0.05  # the paper's K = 4 for a maneuver amplitude A = d = 0.15 m
    # PD: at rest K e = V with C_v (K_MC V)^2 = C_d u_c^2 -> e = -sqrt(C_d/C_v) u_c / (K_MC K)
    x_pd, o_pd = _station_keeping(0, uc, K)
    e_ss = -math.sqrt(C_D / C_V) * uc / (4.0 * K)
    assert o_pd["position_error"] == pytest.approx(e_ss, rel=1e-6)  # 60 s >> settling (~10 s)
    assert o_pd["current_estimate"] == pytest.approx(uc, rel=1e-8)  # the observer runs in PD mode too
    # observer law: F_c = C_d[(0 - u^)|0 - u^| - 0] = -C_d u_c^2 balances the current exactly -> e -> 0
    x_ob, o_ob = _station_keeping(1, uc, K)
    assert abs(o_ob["position_error"]) < 1e-6 * abs(e_ss)
    assert o_ob["current_compensation"] == pytest.approx(-C_D * uc ** 2, rel=1e-6)


# ----------------------------------------------------------------------------- steady map, gains, params

def test_steady_map_round_trip():
    T_max = thrust_of_voltage(6.0, C_V, 4.0)
    assert T_max == pytest.approx(C_V * 24.0 ** 2, rel=1e-15)
    for F in np.linspace(-T_max, T_max, 41):
        assert thrust_of_voltage(voltage_for_force(F, C_V, 4.0, 6.0), C_V, 4.0) == pytest.approx(F, rel=1e-12, abs=1e-18)
    assert voltage_for_force(2 * T_max, C_V, 4.0, 6.0) == 6.0
    assert voltage_for_force(-2 * T_max, C_V, 4.0, 6.0) == -6.0


def test_default_force_gain_matches_pd_slope_at_trim():
    p = ControllerParams()
    # the unit's defaults are the design's: K = 4/A (A = 0.075 m), trim at V_max/2 with C_d v^2 = C_v (K_MC V)^2
    assert p.K == pytest.approx(4.0 / 0.075) and p.ref_amplitude == pytest.approx(0.075)
    vtrim = p.trim_velocity
    assert C_D * vtrim ** 2 == pytest.approx(C_V * (4.0 * 3.0) ** 2, rel=1e-12)
    V_trim = voltage_for_force(C_D * vtrim ** 2, C_V, 4.0, 6.0)
    assert V_trim == pytest.approx(3.0, rel=1e-12)
    dV = 1e-6
    slope = (thrust_of_voltage(V_trim + dV, C_V, 4.0) - thrust_of_voltage(V_trim - dV, C_V, 4.0)) / (2 * dV)
    assert DEFAULT_K_FORCE == pytest.approx(p.K * slope, rel=1e-8)
    d = make().derived()
    assert d["C_v"] == pytest.approx(C_V) and d["drag_constant"] == pytest.approx(C_D)
    assert d["C2"] == pytest.approx(C_D * vtrim) and d["K_force_equivalent"] == pytest.approx(DEFAULT_K_FORCE)


@pytest.mark.parametrize("name,value,text", [
    ("mass", 0.0, "'mass' = 0.0 must be > 0"), ("V_max", -1.0, "'V_max' = -1.0 must be > 0"),
    ("drag_coefficient", 0.0, "must be > 0"), ("derivative_filter", 0.0, "must be > 0"),
    ("filter_cutoff", -8.0, "must be > 0"), ("law", 2, "'law' = 2 must be 0 or 1"),
    ("observer_form", -1, "must be 0 or 1"), ("K", -4.0, "'K' = -4.0 must be >= 0"),
])
def test_bad_parameters_name_themselves(name, value, text):
    m = ControllerModel(ControllerParams(**{name: value}))
    with pytest.raises(ValueError, match=text.replace("(", r"\(")):
        m.validate()


def test_declared_dependencies_match_the_model():
    from vrtcosim_fmus.controller.slave import Controller

    spec = {v.name: v for v in Controller.SPEC if v.causality == "output"}
    inputs = ("position_setpoint", "position", "thrust")
    for kw in (dict(law=0), dict(law=1), dict(law=1, observer_form=1)):
        m = make(K=4.0, K_force=1.0, **kw)  # moderate gains: nothing saturates, so every dependency shows
        base = inp(0.02, 0.05, 0.01)  # small error and thrust: nothing saturates, so every dependency shows
        m.initialize(0.0, inp(0.02, 0.05, 0.0))
        for k in range(20):
            m.step(k * 0.01, 0.01, base)
        m.step(0.2, 0.01, base)
        o0 = m.outputs(base)
        assert abs(o0["voltage"]) < 0.5 * m.p.V_max
        for name in inputs:
            pert = dict(base)
            pert[name] += 1e-4
            o1 = m.outputs(pert)
            for out, v in spec.items():
                changed = o1[out] != o0[out]
                assert changed == (name in v.depends), (kw, out, name)
        assert "thrust" not in spec["voltage"].depends


def test_state_round_trip_is_bit_identical():
    m = make(law=1, use_reference=True)
    def u(k):
        return inp(0.01 * math.sin(0.1 * k), 0.0, 0.2 + 0.01 * k)

    m.initialize(0.0, u(0))
    for k in range(30):
        m.step(k * 0.01, 0.01, u(k + 1))
    saved = json.loads(json.dumps(m.get_state()))
    def run(mm):
        return [mm.step((30 + k) * 0.01, 0.01, u(31 + k)) or mm.outputs(u(31 + k)) for k in range(20)]

    a = run(m)
    fresh = ControllerModel(ControllerParams(law=1, use_reference=True))
    fresh.set_state(saved)
    assert run(fresh) == a


def test_zero_current_estimate_makes_law_1_the_force_command_pd():
    """With the observer held at u^ = 0 the observer law is F = K_F (x~ + T_D x~'_f) through the inverse map:
    a constant current is not compensated (the PD's offset comes back), and the default is the observer on."""
    K, uc = 4.0 / 0.15, 0.05
    assert ControllerParams().zero_current_estimate is False
    _x, o_on = _station_keeping(1, uc, K)
    m = make(law=1, zero_current_estimate=True, K_force=2.0)
    m.initialize(0.0, inp(0.01, 0.0, 0.0))
    o = m.outputs(inp(0.01, 0.0, 0.0))
    assert o["current_estimate"] == 0.0 and o["current_compensation"] == 0.0
    assert o["force_demand"] == pytest.approx(2.0 * -0.01, rel=1e-12)
    assert o["voltage"] == pytest.approx(voltage_for_force(-0.02, C_V, 4.0, 6.0), rel=1e-12)
    x_off, o_off = _station_keeping(1, uc, K, zero_current_estimate=True)
    assert o_off["current_estimate"] == 0.0 and o_off["current_compensation"] == 0.0
    assert abs(o_off["position_error"]) > 1e3 * abs(o_on["position_error"])
