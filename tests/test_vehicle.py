"""Vehicle physics (eq. 9) against analytic solutions and an independent ODE solver."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vrtcosim_fmus.vehicle.physics import VehicleModel, VehicleParams, drag_constant, drag_step

P = VehicleParams()
CD = drag_constant(P.rho, P.diameter, P.aspect_ratio, P.drag_coefficient)


def run(model, T, uc, h, n):
    xs, vs = [], []
    for k in range(n):
        model.step(k * h, h, {"thrust": T, "current_velocity": uc})
        xs.append(model.x)
        vs.append(model.v)
    return np.array(xs), np.array(vs)


def reference(T, uc, x0, v0, t_end, M=P.mass, C=CD):
    """solve_ivp of M x'' = T - C (x'-uc)|x'-uc| at tight tolerance (independent of drag_step)."""
    def f(t, y):
        vr = y[1] - uc
        return [y[1], (T - C * vr * abs(vr)) / M]

    sol = solve_ivp(f, (0, t_end), [x0, v0], method="DOP853", rtol=1e-12, atol=1e-14)
    return sol.y[0, -1], sol.y[1, -1]


def test_drag_constant_default_design():
    # C_d = 1/2 * 1000 * (4 * 0.15^2) * 1.2 = 54 kg/m (hand computation)
    assert CD == pytest.approx(54.0, rel=1e-12)
    assert P.mass == pytest.approx(1000 * math.pi * 0.15 ** 3, rel=1e-15)


def test_terminal_velocity():
    m = VehicleModel(VehicleParams())
    # after 60 s (>> M/(C_d v_t) ~ 1.4 s relaxation) the velocity is terminal to round-off
    _, v = run(m, 1.0, 0.0, 0.5, 120)
    assert v[-1] == pytest.approx(math.sqrt(1.0 / CD), rel=1e-12)
    assert m.terminal_velocity(-1.0) == pytest.approx(-math.sqrt(1.0 / CD))


def test_coast_down_analytic():
    # T = 0: v(t) = v0 / (1 + C v0 t / M), x(t) = M/C ln(1 + C v0 t / M)
    m = VehicleModel(VehicleParams(v0=0.3))
    t = 7.3
    x, v = run(m, 0.0, 0.0, t / 73, 73)
    k = CD / P.mass
    assert v[-1] == pytest.approx(0.3 / (1 + k * 0.3 * t), rel=1e-13)
    assert x[-1] == pytest.approx(math.log1p(k * 0.3 * t) / k, rel=1e-13)


@pytest.mark.parametrize("T,uc,v0", [
    (1.0, 0.0, 0.0),      # accelerate from rest (tanh branch)
    (1.0, 0.0, 0.5),      # faster than terminal (coth branch)
    (1.0, 0.0, -0.4),     # moving against the force (tan branch, then tanh)
    (-0.7, 0.05, 0.2),    # negative force, current (mirrored branches)
    (0.3, -0.1, 0.0),     # current against the thrust
    (0.0, 0.12, 0.0),     # carried by the current (coast branch relative to water)
])
def test_exact_step_matches_ode_solver(T, uc, v0):
    """One big step and many small steps both equal a tight solve_ivp (the step is exact)."""
    t_end = 3.0
    xr, vr = reference(T, uc, 0.0, v0, t_end)
    for n in (1, 7, 300):
        m = VehicleModel(VehicleParams(v0=v0))
        x, v = run(m, T, uc, t_end / n, n)
        assert x[-1] == pytest.approx(xr, abs=1e-10)
        assert v[-1] == pytest.approx(vr, abs=1e-10)


def test_stiff_small_vehicle_is_stable():
    """A 1 cm, 5 g vehicle: relaxation time ~ms; a 1 s step stays exact (no blow-up)."""
    p = VehicleParams(mass=0.005, diameter=0.01)
    cd = drag_constant(p.rho, p.diameter, p.aspect_ratio, p.drag_coefficient)
    m = VehicleModel(p)
    _, v = run(m, 0.01, 0.0, 1.0, 3)
    assert v[-1] == pytest.approx(math.sqrt(0.01 / cd), rel=1e-12)


def test_drag_step_zero_drag_is_ballistic():
    v, d = drag_step(1.0, 2.0, 0.0, 3.0)
    assert (v, d) == (7.0, 1.0 * 3 + 0.5 * 2 * 9)


def test_validate_messages():
    for name, value in (("mass", 0.0), ("diameter", -1.0), ("rho", float("nan"))):
        m = VehicleModel(VehicleParams(**{name: value}))
        with pytest.raises(ValueError, match=f"'{name}'"):
            m.validate()


def test_state_roundtrip():
    m = VehicleModel(VehicleParams(v0=0.1))
    run(m, 0.5, 0.02, 0.01, 10)
    s = m.get_state()
    a = run(m, 0.5, 0.02, 0.01, 10)
    m.set_state(s)
    b = run(m, 0.5, 0.02, 0.01, 10)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_current_inertia_option():
    """C_m rho V a_c acts like an extra constant force: terminal relative velocity sqrt(F/C_d)."""
    p = VehicleParams(inertia_coefficient=2.0)
    m = VehicleModel(p)
    V = math.pi * 0.15 ** 2 / 4 * 4 * 0.15
    a_c = 0.01
    for k in range(100):
        m.step(k * 0.5, 0.5, {"thrust": 0.0, "current_velocity": 0.0, "current_acceleration": a_c})
    assert m.v == pytest.approx(math.sqrt(2.0 * 1000 * V * a_c / CD), rel=1e-12)
    # default (eq. 9): the acceleration input has no effect
    m0 = VehicleModel(VehicleParams())
    m0.step(0.0, 1.0, {"thrust": 0.0, "current_velocity": 0.0, "current_acceleration": 5.0})
    assert m0.v == 0.0


@pytest.mark.parametrize("g", [5e-324, 1e-300, 1e-30, 1e-12, -1e-30, -5e-324])
def test_tiny_forces_are_continuous_with_coasting(g):
    """A force so small that v_t underflows must give the coasting solution, not a domain error."""
    k = CD / P.mass
    for v0 in (0.0107, -0.0107, 0.0):
        v, x = drag_step(v0, g, k, 1e-3)
        vc, xc = drag_step(v0, 0.0, k, 1e-3)
        assert v == pytest.approx(vc, rel=1e-9, abs=1e-15) and x == pytest.approx(xc, rel=1e-9, abs=1e-18)


def test_random_cases_against_ode_solver():
    """200 seeded random (v0, F, h) cases over many decades, against solve_ivp."""
    rng = np.random.default_rng(7)
    k = CD / P.mass
    for _ in range(200):
        v0 = rng.choice([-1, 1]) * 10 ** rng.uniform(-6, 0)
        g = rng.choice([-1, 1]) * 10 ** rng.uniform(-12, 0)
        h = 10 ** rng.uniform(-4, 1)
        v, x = drag_step(v0, g, k, h)
        sol = solve_ivp(lambda t, y: [y[1], g - k * y[1] * abs(y[1])], (0, h), [0.0, v0],
                        method="DOP853", rtol=1e-12, atol=1e-16)
        assert v == pytest.approx(sol.y[1, -1], rel=1e-8, abs=1e-13), (v0, g, h)
        assert x == pytest.approx(sol.y[0, -1], rel=1e-8, abs=1e-13), (v0, g, h)


def test_huge_steps_do_not_overflow():
    k = CD / P.mass
    for h in (1e3, 1e6):  # w h far beyond cosh's range
        v, x = drag_step(0.0, 1.0 / P.mass, k, h)
        vt = math.sqrt(1.0 / CD)
        # from rest x = (M/C) log cosh(w h) -> v_t h - log(2)/k for large w h
        assert v == pytest.approx(vt, rel=1e-12) and x == pytest.approx(vt * h - math.log(2) / k, rel=1e-12)
