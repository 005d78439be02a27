"""A frequency-response case integrated directly with ``scipy.integrate.solve_ivp``: no master, no FMUs.

The check of :mod:`vrtcosim.experiments.freqresp`'s co-simulated cases (the same equations, the
same command, the same start) that tests/test_freqresp.py compares against.
"""
from __future__ import annotations

import math
import time
from typing import Any, Dict, Mapping

import numpy as np
from scipy.integrate import solve_ivp

from vrtcosim.experiments.freqresp import (
    FreqSettings,
    build_case,
    case_regime,
    design_for,
    fit_sinusoid,
    linear_model,
)
from vrtcosim.units.api import NS
from vrtcosim_fmus.common.formulas import drag_constant


def reference_response(case: Mapping[str, Any], rtol: float = 1e-8, design=None) -> Dict[str, Any]:
    """The same case integrated directly with ``scipy.integrate.solve_ivp`` (no master, no FMUs).

    The same nonlinear equations written out independently of the units' code:
    vehicle eq. 9 (M x'' = T - C_d x'|x'|); each thruster of the pair
    dTbar/dt = (C_v f^2 - Tbar) f_rate/tau* with f_rate = f when rising and
    max(f, sqrt(Tbar/C_v)) when falling, the phase running at f (or at
    sqrt(Tbar/C_v) once its command is zero), thrust Tbar w(phase) with the
    slug waveform w = eta sin^2(pi x/r), x < r = 2/eta; the command in
    continuous time (open loop: the same law at t; closed loop: the PD with
    the controller's filtered derivative, T_f w' = e - w, V = K (e + T_D
    (e - w)/T_f) clipped to +-V_max).  The same initial state, schedule and
    fit window as :func:`run_case`, so the two differ only by the
    co-simulation (sampling, zero-order hold, coarse steps).
    """
    loop, regime, omega = str(case["loop"]), case_regime(case["regime"]), float(case["omega"])
    s = FreqSettings(**dict(case.get("settings") or {})).validate()
    design = design if design is not None else case.get("design")
    sysm, _man, h_ns, info = build_case(loop, regime, omega, s, ".", design)
    base = design_for(regime, design).resolved()

    rho, D, LD = base.rho, base.nozzle_diameter, base.stroke_ratio
    C_v = rho * math.pi ** 3 / 16.0 * (LD * D) ** 2 * D ** 2  # eq. 1, written out
    C_d = float(drag_constant(rho, base.diameter, base.aspect_ratio, base.drag_coefficient))
    M, K_MC, V_max, tau, eta = float(base.mass), base.K_MC, base.V_max, base.tau_star, base.eta
    if not base.pulsation or base.waveform != 0:
        raise ValueError("reference_response models the slug pulsation only (pulsation on, waveform 0)")
    r_exp = 2.0 / eta
    A = info["amplitude_m"]
    x0, v0 = info["x0_m"], info["v0_m_s"]
    if loop == "open":
        model = linear_model(regime, design, space="physical")
        C_lin = model.C

        def command(t, x, w):
            xd_dot = A * omega * math.cos(omega * t)
            if s.law == "trim":
                V = model.V_trim * math.sin(omega * t)
            elif s.law == "velocity":
                V = model.feedforward_gain * xd_dot
            else:
                V = math.copysign(math.sqrt(C_lin * abs(xd_dot) / C_v) / K_MC, xd_dot)
            return min(V_max, max(-V_max, V))
    else:
        Kp, T_D, T_f = info["K_V_m"], info["T_D_s"], float(base.derivative_filter)
        K_F = info.get("K_force_N_m")

        def command(t, x, w):
            e = A * math.sin(omega * t) - x
            pd = e + T_D * (e - w) / T_f
            if K_F is not None:  # convention (C): the force demand through the inverse steady map
                F = K_F * pd
                V = math.copysign(math.sqrt(abs(F) / C_v) / K_MC, F)
            else:
                V = Kp * pd
            return min(V_max, max(-V_max, V))

    def unit_rates(Tb, ph, f):
        Tss = C_v * f * f
        if Tb <= Tss:
            rate = f / tau
        else:
            rate = max(f, math.sqrt(Tb / C_v)) / tau
        dph = f if f > 0.0 else math.sqrt(max(Tb, 0.0) / C_v)
        xph = ph % 1.0
        wv = eta * math.sin(math.pi * xph / r_exp) ** 2 if xph < r_exp else 0.0
        return (Tss - Tb) * rate, dph, Tb * wv

    def rhs(t, y):
        x, v, T0, T1, p0, p1 = y[0], y[1], y[2], y[3], y[4], y[5]
        w = y[6] if loop == "closed" else 0.0
        V = command(t, x, w)
        f = K_MC * min(abs(V), V_max)
        dT0, dp0, th0 = unit_rates(T0, p0, f if V > 0 else 0.0)
        dT1, dp1, th1 = unit_rates(T1, p1, f if V < 0 else 0.0)
        dv = (th0 - th1 - C_d * v * abs(v)) / M
        out = [v, dv, dT0, dT1, dp0, dp1]
        if loop == "closed":
            e = A * math.sin(omega * t) - x
            out.append((e - w) / float(base.derivative_filter))
        return out

    if loop == "open" and s.start != "rest":  # the thruster's start_steady: at the steady state of V(0)
        V0 = command(0.0, x0, 0.0)
        f0 = K_MC * min(abs(V0), V_max)
        T_init = [C_v * f0 * f0 if V0 > 0 else 0.0, C_v * f0 * f0 if V0 < 0 else 0.0]
    else:
        T_init = [0.0, 0.0]
    y0 = [x0, v0, T_init[0], T_init[1], 0.0, 0.0]
    if loop == "closed":
        y0.append(A * math.sin(0.0) - x0)  # the controller starts at rest: no derivative kick
    K, N = info["K"], info["N"]
    h = h_ns / NS
    t_eval = np.arange(K + 1) * h
    f_max = K_MC * V_max
    wall0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), y0, method="RK45", t_eval=t_eval, rtol=rtol, atol=1e-10,
                    max_step=1.0 / (16.0 * f_max))
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed for {loop} {regime} w={omega}: {sol.message}")
    M_fit = s.fit_periods(omega) * N
    fit = fit_sinusoid(t_eval[K - M_fit + 1:], sol.y[0][K - M_fit + 1:], omega)
    gain = fit["amplitude"] / A
    return {"loop": loop, "regime": regime, "omega_rad_s": omega,
            "gain_db": 20.0 * math.log10(gain) if gain > 0 else -math.inf,
            "phase_deg": math.degrees(fit["phase"]), "nfev": int(sol.nfev),
            "wall_s": time.perf_counter() - wall0}
