"""Maneuver scaling (Sec. V-A/B, eqs. 12-15): consistency, dimensions and dynamic similarity."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vrtcosim.experiments.common import REGIMES, PhysicalDesign
from vrtcosim.experiments.scaling import (
    eq12_as_printed,
    natural_maneuver_frequency,
    natural_maneuver_frequency_closed_form,
    scaled_system,
    similarity_check,
    simulate_vehicle,
)


def test_natural_frequency_from_the_design_criterion():
    """w0 makes the capacity T_max/M equal the peak acceleration d0 w0^2 of the A* = 1 maneuver."""
    p = PhysicalDesign()
    w0 = natural_maneuver_frequency(p)
    assert p.T_max / p.M == pytest.approx(p.diameter * w0 ** 2, rel=1e-12)
    # the paper's variables (M = rho pi d0^3): sqrt(C_v/(rho pi)) K V_max / d0^2
    assert natural_maneuver_frequency_closed_form(p) == pytest.approx(w0, rel=1e-12)


def _in_other_units(p: PhysicalDesign, k_len: float):
    """The same design with lengths measured in a unit k_len times smaller (e.g. 100: cm)."""
    return dict(rho=p.rho / k_len ** 3, diameter=p.diameter * k_len, C_v=p.C_v * k_len, M=p.M,
                KV=p.K_MC * p.V_max)


def test_omega0_is_a_frequency_and_eq12_as_printed_is_not():
    """Dimension check: a frequency must not change when lengths are measured in centimetres."""
    p = PhysicalDesign()
    for k in (100.0, 0.001):
        q = _in_other_units(p, k)
        # ours: sqrt(T_max / (M d0)) with T_max = C_v (K V)^2 [kg m s^-2 -> scales with k]
        ours = math.sqrt(q["C_v"] * q["KV"] ** 2 / (q["M"] * q["diameter"]))
        assert ours == pytest.approx(natural_maneuver_frequency(p), rel=1e-12)
        printed = (q["C_v"] / (q["rho"] * math.pi)) ** 0.25 * (q["KV"] / q["diameter"]) ** 0.5
        assert printed == pytest.approx(eq12_as_printed(p)["value"] * math.sqrt(k), rel=1e-12)
        assert abs(printed / eq12_as_printed(p)["value"] - 1) > 0.5  # it changed: not a frequency


@pytest.mark.parametrize("regime", list(REGIMES))
def test_eqs_13_to_15_are_the_similarity_transformation(regime):
    s = scaled_system(regime=regime)
    p = s.physical
    lam = 1.0 / (s.A_star * p.diameter)  # ell / A with ell = 1 m
    assert s.lam == pytest.approx(lam, rel=1e-14)
    # geometry and mass (Sec. V-B: d = 1/A*, M = rho pi / A*^3)
    assert s.d_s == pytest.approx(1.0 / s.A_star, rel=1e-14)
    assert s.M_s == pytest.approx(p.rho * math.pi / s.A_star ** 3, rel=1e-12)
    assert s.M_s_paper == pytest.approx(s.M_s, rel=1e-12)
    # eq. 13 = eq. 14 = lam^2 K_MC0; its steady map equals the exactly similar C_v,s = lam^4 C_v
    assert s.K_MC_s == pytest.approx(p.K_MC / (s.A_star ** 2 * p.diameter ** 2), rel=1e-12)
    assert s.K_MC_eq14 == pytest.approx(s.K_MC_s, rel=1e-12)
    V = np.linspace(0.1, p.V_max, 7)
    np.testing.assert_allclose(p.C_v * (s.K_MC_s * V) ** 2, s.C_v_s * (p.K_MC * V) ** 2, rtol=1e-12)
    # eq. 15 is the secant drag at the terminal velocity of the trim thrust, in the scaled space
    assert s.C_s == pytest.approx(s.C_d_s * s.v_trim_s, rel=1e-12)
    assert s.C_s == pytest.approx(lam ** 3 * s.C, rel=1e-12)
    assert s.C_s / s.M_s == pytest.approx(s.C / p.M, rel=1e-12)  # the linear corner is invariant
    # the natural maneuver frequency is invariant too
    assert s.omega0_scaled == pytest.approx(s.omega0, rel=1e-12)
    # the capacity relative to the unit maneuver at w0 is 1/A* in both spaces (the paper's x''_d,max = A* x''_max)
    assert s.T_max_s / (s.M_s * s.unit_amplitude * s.omega0 ** 2) == pytest.approx(1.0 / s.A_star, rel=1e-12)
    assert p.T_max / (p.M * s.amplitude * s.omega0 ** 2) == pytest.approx(1.0 / s.A_star, rel=1e-12)


def _thrust_series(t, s):
    """A thrust record from the thruster physics: a sinusoidal voltage, saturated, with pulsation."""
    from vrtcosim_fmus.thruster.physics import ThrusterParams, thrust_series

    V = np.clip(8.0 * np.sin(1.3 * t) + 1.0, -6, 6)
    return thrust_series(ThrusterParams(), t, V)["thrust"]


@pytest.mark.parametrize("regime", ["cruising", "docking"])
def test_dynamic_similarity_with_the_vehicle_physics(regime):
    """Physical vehicle under T(t) and scaled vehicle under lam^4 T(t): x_s(t) = lam x(t), same time axis."""
    s = scaled_system(regime=regime)
    t = np.arange(0.0, 8.0, 1e-3)
    T = _thrust_series(t, s)
    chk = similarity_check(s, T, t)
    assert chk["max_normalized_position"] > 0.05  # the vehicle actually moved
    # exact drag steps in both: agreement to round-off
    assert chk["max_rel_diff"] < 1e-9
    # the mapping helpers agree with the direct simulation
    ph = simulate_vehicle(s.physical.M, s.physical.C_d, T, t)
    sc = simulate_vehicle(s.M_s, s.C_d_s, s.thrust_ratio * T, t)
    back = s.to_physical(position=sc["position"], velocity=sc["velocity"], time=t)
    np.testing.assert_allclose(back["position"], ph["position"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(back["velocity"], ph["velocity"], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(back["time"], t)


def test_similarity_check_detects_a_wrong_force_scale():
    """If thrust were scaled like the mass (lam^3) the normalized responses would differ: the check can fail."""
    s = scaled_system(regime="transition")
    t = np.arange(0.0, 6.0, 1e-3)
    T = _thrust_series(t, s)
    ph = simulate_vehicle(s.physical.M, s.physical.C_d, T, t)
    wrong = simulate_vehicle(s.M_s, s.C_d_s, s.lam ** 3 * T, t)
    diff = np.max(np.abs(ph["position"] / s.amplitude - wrong["position"] / s.unit_amplitude))
    assert diff > 0.05 * np.max(np.abs(ph["position"] / s.amplitude))


def test_mapping_round_trip_and_unknown_quantity():
    s = scaled_system(regime="docking")
    q = {"position": np.array([0.1, -0.2]), "thrust": 1.5, "omega": 0.7, "gain_db": -3.0}
    back = s.to_physical(**s.to_scaled(**q))
    for k, v in q.items():
        np.testing.assert_allclose(back[k], v, rtol=1e-14)
    assert s.to_scaled(position=s.amplitude)["position"] == pytest.approx(1.0)  # amplitude -> unit amplitude
    with pytest.raises(ValueError, match="cannot map 'temperature'"):
        s.to_scaled(temperature=1.0)


def test_bad_inputs_name_the_parameter():
    with pytest.raises(ValueError, match="A_star"):
        scaled_system(A_star=-1.0, f0=5.0)
    with pytest.raises(ValueError, match="V_max"):
        scaled_system(A_star=1.0, f0=30.0)  # 7.5 V > 6 V
    with pytest.raises(ValueError, match="unknown regime 'hover'"):
        scaled_system(regime="hover")
    with pytest.raises(ValueError, match="'diameter'"):
        scaled_system(PhysicalDesign(diameter=0.0), regime="docking")


def test_accepts_the_project_design():
    from vrtcosim.design import Design

    s = scaled_system(Design(diameter=0.2), regime="transition")
    assert s.physical.diameter == 0.2
    assert s.amplitude == pytest.approx(0.2)


def test_the_exactly_similar_thruster_is_the_scaled_nozzle_and_eq13_is_not():
    """Same voltages: nozzle lam D gives lam^4 x the thrust at every instant (pulsation included);
    eq. 13's K_MC(A*) gives the same steady thrust but a lam^2 times faster thruster."""
    from vrtcosim_fmus.thruster.physics import ThrusterParams, thrust_series

    s = scaled_system(regime="transition")
    t = np.arange(0.0, 1.0, 2e-4)
    V = np.where(t > 0.1, 2.0, 0.0)
    p0 = ThrusterParams()
    phys = thrust_series(p0, t, V)
    exact = thrust_series(ThrusterParams(nozzle_diameter=s.nozzle_diameter_s), t, V)
    np.testing.assert_allclose(exact["thrust"], s.thrust_ratio * phys["thrust"], rtol=1e-9, atol=1e-12)
    eq13 = thrust_series(ThrusterParams(nozzle_diameter=p0.nozzle_diameter, K_MC=s.K_MC_s, V_max=1e9), t, V)
    # steady levels agree (the same V -> T_ss map) ...
    assert eq13["steady_thrust"][-1] == pytest.approx(s.thrust_ratio * phys["steady_thrust"][-1], rel=1e-12)
    # ... but the pulsation runs at lam^2 f: the instantaneous thrust is not similar
    assert eq13["frequency"][-1] == pytest.approx(s.lam ** 2 * phys["frequency"][-1], rel=1e-12)
    assert np.max(np.abs(eq13["thrust"] - exact["thrust"])) > 0.5 * np.max(exact["thrust"])
