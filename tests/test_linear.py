"""Linear models (eqs. 7, 8, 10, 16) against their analytic properties and the thruster physics."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vrtcosim.experiments.common import REGIMES, PhysicalDesign
from vrtcosim.experiments.linear import (
    cutoff,
    cutoff_from_samples,
    describing_gain_square_law,
    freqresp,
    g_sub,
    g_vrt,
    gain_db,
    linear_drag,
    open_loop_voltage,
    quasi_steady_velocity,
    regime_model,
)

C_V, F0, TAU, ETA = 2.4526e-3, 9.0, 0.38, 4.0


def test_eq8_is_eq7_divided_by_the_step_transform():
    """G_VRT(s) F(s) = T(s) of eq. 7 with F(s) = f0/s, at arbitrary complex s."""
    G = g_vrt(C_V, F0, TAU, ETA)
    for s in (0.3 + 0.1j, 2.0 - 5.0j, 40.0 + 1.0j):
        eq7 = C_V * (F0 ** 2 / s - F0 ** 2 / (s + F0 / TAU) + ETA * 2 * math.pi * F0 ** 3 / (s ** 2 + 4 * math.pi ** 2 * F0 ** 2))
        val = np.polyval(G.num[0][0], s) / np.polyval(G.den[0][0], s)
        assert val * F0 / s == pytest.approx(eq7, rel=1e-12)


def test_secant_and_tangent_gains_and_poles():
    sec = g_vrt(C_V, F0, TAU, ETA)
    tan = g_vrt(C_V, F0, TAU, ETA, gain="tangent")
    assert freqresp(sec, 0.0)[0].real == pytest.approx(C_V * F0, rel=1e-12)  # T_ss(f0)/f0, the chord
    assert freqresp(tan, 0.0)[0].real == pytest.approx(2 * C_V * F0, rel=1e-12)  # dT_ss/df at f0
    poles = np.sort_complex(np.asarray(sec.poles()))
    assert min(abs(poles + F0 / TAU)) < 1e-9 * F0 / TAU  # the lag pole -f0/tau*
    assert min(abs(poles - 2j * math.pi * F0)) < 1e-6  # the undamped pulsation pair
    # the describing function of the square law sits at 0.85 of the secant, far from the tangent
    assert describing_gain_square_law(F0) / F0 == pytest.approx(8 / (3 * math.pi))


def test_lag_step_response_matches_the_thruster_physics():
    """Without the pulsation term, G_VRT's response to f: 0 -> f0 is the physics' mean thrust (eq. 2)."""
    import control

    from vrtcosim_fmus.thruster.physics import advance

    G = g_vrt(C_V, F0, TAU, ETA, pulsation=False)
    t = np.linspace(0, 0.5, 501)
    _, y = control.step_response(F0 * G, t)
    Tb, _ = advance(0.0, F0, t, C_V, TAU)
    np.testing.assert_allclose(y, Tb, rtol=1e-6, atol=1e-9 * C_V * F0 ** 2)


def test_cutoff_finder_on_a_first_order_system():
    import control

    a = 2.0
    sys = control.tf([a], [1, a])
    expected = a * math.sqrt(10 ** 0.3 - 1)  # |a/(i w + a)| = 10^(-3/20)
    assert cutoff(sys) == pytest.approx(expected, rel=1e-9)
    w = np.logspace(-2, 2, 400)
    assert cutoff_from_samples(w, gain_db(sys, w)) == pytest.approx(expected, rel=1e-3)
    assert math.isnan(cutoff(sys, omega_hi=0.5))  # no crossing in range
    assert math.isnan(cutoff_from_samples([0.1, 1.0], [0.0, -1.0]))


def test_linear_drag_secant_tangent():
    assert linear_drag(54.0, 0.1) == pytest.approx(5.4)
    assert linear_drag(54.0, -0.1, "tangent") == pytest.approx(10.8)
    with pytest.raises(ValueError, match="'kind'"):
        linear_drag(54.0, 0.1, "chord")


@pytest.mark.parametrize("regime", list(REGIMES))
def test_open_loop_reaches_the_amplitude_and_cuts_off_near_C_over_m(regime):
    m = regime_model(regime, pulsation=False)
    ol = m.open_loop()
    assert abs(gain_db(ol, 1e-4)) < 1e-3  # 0 dB: the maneuver amplitude is reached at low frequency
    wc = cutoff(ol)
    # X/X_d = lag(s) C/(m s + C): the lag pole f0/tau* >> C/m only shifts the cutoff slightly
    C_over_m = m.C / m.m
    lag = m.f0 / m.tau_star
    assert C_over_m < 0.02 * lag
    assert wc == pytest.approx(C_over_m, rel=0.01)
    # exact: |C/(i w m + C)| |lag/(i w + lag)| = 10^(-3/20) at the cutoff
    x = 1 / math.sqrt(1 + (wc / C_over_m) ** 2) / math.sqrt(1 + (wc / lag) ** 2)
    assert 20 * math.log10(x) == pytest.approx(-3.0, abs=1e-8)


@pytest.mark.parametrize("regime", list(REGIMES))
def test_scaled_and_physical_spaces_give_the_same_normalized_responses(regime):
    sc = regime_model(regime, space="scaled")
    ph = regime_model(regime, space="physical")
    w = np.logspace(-2, 1, 25)
    np.testing.assert_allclose(gain_db(sc.open_loop(), w), gain_db(ph.open_loop(), w), atol=1e-9)
    np.testing.assert_allclose(gain_db(sc.closed_loop(), w), gain_db(ph.closed_loop(), w), atol=1e-9)
    # the scaled space's K acts on the normalized error: K/A volts per metre on the physical vehicle
    assert ph.physical_pd_gain == pytest.approx(sc.K / sc.system.amplitude)


def test_feedforward_is_the_exact_inverse_of_the_nonlinear_drag():
    """With the terminal-velocity trim, V = k_ff x'_d makes C_v (K V)^2 = C_d x'_d^2: same k_ff for every f0."""
    p = PhysicalDesign()
    ks = [regime_model(r, space="physical").feedforward_gain for r in REGIMES]
    assert ks == pytest.approx([math.sqrt(p.C_d / p.C_v) / p.K_MC] * 3, rel=1e-12)
    xd = np.linspace(-0.1, 0.1, 11)
    v = quasi_steady_velocity(xd, p.C_d, p.C_v, p.K_MC, ks[0])
    np.testing.assert_allclose(v, xd, rtol=1e-12, atol=1e-15)


def test_open_loop_voltage_laws_and_saturation():
    t = np.linspace(0, 10, 101)
    V = open_loop_voltage(t, 0.15, 1.0, 37.1, 6.0, law="velocity")
    np.testing.assert_allclose(V, np.clip(37.1 * 0.15 * np.cos(t), -6, 6))
    big = open_loop_voltage(t, 1.0, 1.0, 37.1, 6.0, law="velocity")
    assert np.max(np.abs(big)) == 6.0
    Vt = open_loop_voltage(t, 0.15, 1.0, 0, 6.0, law="thrust", C=3.0, C_v=C_V, K_MC=4.0)
    T = C_V * (4.0 * Vt) ** 2 * np.sign(Vt)
    np.testing.assert_allclose(T, 3.0 * 0.15 * np.cos(t), rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="law='thrust' needs"):
        open_loop_voltage(t, 0.1, 1.0, 1.0, 6.0, law="thrust")


@pytest.mark.parametrize("regime", list(REGIMES))
def test_closed_loop(regime):
    m = regime_model(regime, pulsation=False)
    cl = m.closed_loop()
    assert abs(gain_db(cl, 1e-4)) < 1e-3  # type-1 loop: no steady-state error
    assert np.all(np.real(m.closed_loop_poles()) < 0)  # PD on the pulsation-free model is stable
    assert cutoff(cl) > 0.05
    # eq. 8's undamped pulsation term adds a closed-loop pair at ~ +-i 2 pi f0 (reported in
    # docs/reproduction.md: its real part is tiny and positive); it changes the gain below 3 rad/s
    # by well under 1 dB
    mp = regime_model(regime)
    poles = mp.closed_loop_poles()
    w_p = 2 * math.pi * mp.f0
    near = poles[np.argmin(abs(np.imag(poles) - w_p))]
    assert abs(np.imag(near) - w_p) < 0.02 * w_p
    assert abs(np.real(near)) < 1e-3 * w_p
    w = np.logspace(-2, math.log10(3.0), 20)
    assert np.max(np.abs(gain_db(mp.closed_loop(), w) - gain_db(cl, w))) < 1.0


def test_bad_parameters_name_themselves():
    with pytest.raises(ValueError, match="'f0'"):
        g_vrt(C_V, 0.0)
    with pytest.raises(ValueError, match="'m'"):
        g_sub(-1.0, 1.0)
    with pytest.raises(ValueError, match="'space'"):
        regime_model("docking", space="both")


@pytest.mark.parametrize("space", ["scaled", "physical"])
def test_regime_open_loop_command_is_the_same_voltage_in_both_spaces(space):
    """The feed-forward thrust law asks the thruster for the linear model's steady thrust C x'_d."""
    t = np.linspace(0, 20, 201)
    m = regime_model("docking", space=space)
    V = m.open_loop_voltage(t, 0.3, law="thrust")
    ref = regime_model("docking", space="physical").open_loop_voltage(t, 0.3, law="thrust")
    np.testing.assert_allclose(V, ref, rtol=1e-12, atol=1e-12)
    T = m.C_v * (m.K_MC * V) ** 2 * np.sign(V)
    np.testing.assert_allclose(T, m.C * m.amplitude * 0.3 * np.cos(0.3 * t), rtol=1e-9, atol=1e-15)


# --------------------------------------------------------------------------- the paper's open loop (trim drive)


@pytest.mark.parametrize("regime,V_trim", [("cruising", 5.0), ("transition", 2.25), ("docking", 1.25)])
def test_trim_open_loop_is_G_times_V_trim_over_A(regime, V_trim):
    """X/X_d = (V_trim/A) K_MC G_VRT G_sub (eqs. 8, 10) with V_trim = f0/K_MC0; the same in both spaces."""
    ph = regime_model(regime, space="physical")
    sc = regime_model(regime, space="scaled")
    assert ph.V_trim == pytest.approx(V_trim, rel=1e-12)
    w = np.logspace(-2, 1, 25)
    G = ph.K_MC * freqresp(g_vrt(ph.C_v, ph.f0, ph.tau_star, ph.eta), w) * freqresp(g_sub(ph.m, ph.C), w)
    np.testing.assert_allclose(freqresp(ph.open_loop_trim(), w), G * V_trim / ph.amplitude, rtol=1e-10)
    np.testing.assert_allclose(gain_db(sc.open_loop_trim(), w), gain_db(ph.open_loop_trim(), w), atol=1e-9)
    # quasi-static: C_v f0^2 sin against the secant drag C = C_d v_trim gives v = v_trim sin, |x|/A = v_trim/(w A)
    v_trim = math.sqrt(ph.C_v * ph.f0 ** 2 / PhysicalDesign().C_d)
    assert gain_db(ph.open_loop_trim(), 1e-4) == pytest.approx(20 * math.log10(v_trim / (1e-4 * ph.amplitude)),
                                                               abs=1e-3)
    # the pulsation term of eq. 8 is in it: without it the gain differs
    no_p = regime_model(regime, space="physical", pulsation=False).open_loop_trim()
    assert abs(gain_db(no_p, 3.0) - gain_db(ph.open_loop_trim(), 3.0)) > 1e-3


def test_trim_open_loop_cutoffs_and_regime_order():
    """The first downward -3 dB crossings of the paper's open loop, and the regimes' order at both ends."""
    cut = {r: cutoff(regime_model(r, space="physical").open_loop_trim(), -3.0, 1e-3, 50.0) for r in REGIMES}
    assert cut["cruising"] == pytest.approx(0.372, abs=0.005)
    assert cut["transition"] == pytest.approx(0.367, abs=0.005)
    assert cut["docking"] == pytest.approx(0.308, abs=0.005)
    lo = {r: gain_db(regime_model(r, space="physical").open_loop_trim(), 0.05) for r in REGIMES}
    hi = {r: gain_db(regime_model(r, space="physical").open_loop_trim(), 5.0) for r in REGIMES}
    assert lo["docking"] > lo["transition"] > lo["cruising"]
    assert hi["cruising"] > hi["transition"] > hi["docking"]


def test_trim_voltage_law_and_pd_scaling():
    t = np.linspace(0, 10, 101)
    V = open_loop_voltage(t, 0.15, 0.7, 0.0, 6.0, law="trim", V_trim=2.25)
    np.testing.assert_allclose(V, 2.25 * np.sin(0.7 * t), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(open_loop_voltage(t, 0.15, 0.7, 0.0, 2.0, law="trim", V_trim=2.25),
                               np.clip(2.25 * np.sin(0.7 * t), -2.0, 2.0))
    with pytest.raises(ValueError, match="law='trim' needs V_trim"):
        open_loop_voltage(t, 0.15, 0.7, 0.0, 6.0, law="trim")
    with pytest.raises(ValueError, match="'law' = 'sideways'"):
        open_loop_voltage(t, 0.15, 0.7, 0.0, 6.0, law="sideways")
    unit = regime_model("cruising", space="physical")
    trim = regime_model("cruising", space="physical", pd_scaling="trim")
    assert trim.physical_pd_gain == pytest.approx(5.0 * unit.physical_pd_gain, rel=1e-12)
    assert cutoff(trim.closed_loop()) > cutoff(unit.closed_loop())
    with pytest.raises(ValueError, match="'pd_scaling'"):
        regime_model("docking", pd_scaling="volts")


@pytest.mark.parametrize("regime", REGIMES)
@pytest.mark.parametrize("space", ["scaled", "physical"])
def test_force_command_convention_shares_the_unit_conventions_linear_loop(regime, space):
    """(C): K_F (1 + T_D s) G_VRT/G_VRT(0) G_sub with K_F = (K/A) K_MC C_v f0 is (A)'s loop exactly; (B) is not."""
    a = regime_model(regime, space=space)
    c = regime_model(regime, space=space, pd_scaling="force")
    b = regime_model(regime, space=space, pd_scaling="trim")
    w = np.logspace(-2, 1, 60)
    np.testing.assert_allclose(freqresp(c.closed_loop(), w), freqresp(a.closed_loop(), w), rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(freqresp(b.closed_loop(), w) - freqresp(a.closed_loop(), w))) > 0.1
    p = a.system.physical
    assert c.force_gain == pytest.approx(a.physical_pd_gain * p.K_MC * p.C_v * a.f0, rel=1e-12)
    # the force law's DC loop gain in N/m equals (A)'s volts-per-metre times the thruster's secant N/V
    assert float(np.real(freqresp(c.D(), 0.0)[0])) == pytest.approx(c.force_gain_space, rel=1e-12)
