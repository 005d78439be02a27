"""A design's consistency checks before a run (:meth:`vrtcosim.design.Design.check`)."""
from __future__ import annotations

import math
from typing import List, Optional

from vrtcosim.design.errors import DesignWarning


def check_design(design, step: Optional[float] = None, stop: Optional[float] = None) -> List[DesignWarning]:
    """Consistency checks of ``design`` before a run; an empty list means nothing to report."""
    r = design.resolved()
    d = design.derived()
    w: List[DesignWarning] = []
    T_max = d["T_max"][0]
    C_d = d["C_d"][0]
    v_term = d["v_terminal"][0]
    sigma = d["current_std"][0]
    drag3 = d["drag_3sigma"][0]
    ratio = d["capacity_ratio"][0]
    if abs(r.mean_current) >= v_term:
        w.append(DesignWarning("error", "capacity",
                               f"the mean current {abs(r.mean_current):.3g} m/s exceeds the vehicle's terminal "
                               f"velocity at full thrust ({v_term:.3g} m/s): the thruster cannot hold station "
                               f"(T_max = {T_max:.3g} N < drag {C_d * r.mean_current ** 2:.3g} N)"))
    elif ratio > 1.0:
        w.append(DesignWarning("warning", "capacity",
                               f"thruster capacity T_max = {T_max:.3g} N is below the drag at the current's "
                               f"3-sigma relative velocity ({d['relative_velocity_3sigma'][0]:.3g} m/s: "
                               f"C_d (|u|+3 sigma)^2 = {drag3:.3g} N, sigma_u = {sigma:.3g} m/s): expect "
                               f"saturation and loss of station; use a larger nozzle/K_MC/V_max or a calmer "
                               f"sea (wind_speed, depth)"))
    elif ratio > 0.8:
        w.append(DesignWarning("note", "capacity",
                               f"little thrust margin: the drag at 3 sigma ({drag3:.3g} N) is "
                               f"{100 * ratio:.0f} % of T_max = {T_max:.3g} N"))
    sat_err = d["saturation_error"][0]
    A = d["maneuver_amplitude"][0]
    if r.use_reference:
        if r.K * r.ref_amplitude > r.V_max:
            w.append(DesignWarning("warning", "saturation",
                                   f"the reference amplitude {r.ref_amplitude:.3g} m drives the PD's "
                                   f"proportional part to K A = {r.K * r.ref_amplitude:.3g} V > V_max = "
                                   f"{r.V_max:.3g} V: the voltage saturates"))
    elif A > sat_err:
        w.append(DesignWarning("warning", "saturation",
                               f"a position error of the design amplitude A = {A:.3g} m saturates the PD: "
                               f"K A = {r.K * A:.3g} V > V_max = {r.V_max:.3g} V"))
    e3 = d["error_3sigma"][0]
    if ratio <= 1.0 and e3 > sat_err:
        w.append(DesignWarning("warning", "saturation",
                               f"the PD needs an error of {e3:.3g} m to balance the 3-sigma drag, beyond "
                               f"its saturation error V_max/K = {sat_err:.3g} m"))
    if r.derivative_filter >= r.T_D > 0:
        w.append(DesignWarning("warning", "controller",
                               f"derivative_filter = {r.derivative_filter:.3g} s is not small against "
                               f"T_D = {r.T_D:.3g} s: the D part is filtered away"))
    if r.stroke_ratio > 5.5:
        w.append(DesignWarning("warning", "thruster",
                               f"stroke_ratio = {r.stroke_ratio:.3g} is beyond the pinch-off limit (~5, "
                               f"Sec. III): eq. 1 over-predicts the thrust"))
    Re = d["reynolds_max"][0]
    if Re > 2e5:
        w.append(DesignWarning("warning", "vehicle",
                               f"Reynolds number {Re:.3g} at full speed is past the drag crisis (~2e5): "
                               f"C_D = {r.drag_coefficient:.3g} (sub-critical) no longer holds"))
    if r.mode == 0 and "band_energy_fraction" in d:
        frac = d["band_energy_fraction"][0]
        if frac < 0.99:
            w.append(DesignWarning("warning", "ocean",
                                   f"the synthesised band [{r.omega_min:.3g}, {r.omega_max:.3g}] rad/s holds "
                                   f"only {100 * frac:.1f} % of the current's velocity variance"))
        obs = d["observer_energy_fraction"][0]
        if r.law == 1 and obs < 0.95:
            w.append(DesignWarning("warning", "observer",
                                   f"the observer cutoff {r.filter_cutoff:.3g} rad/s keeps only "
                                   f"{100 * obs:.1f} % of the current's energy (paper: 95 %, Sec. VII)"))
    if step is not None:
        if not (step > 0 and math.isfinite(step)):
            w.append(DesignWarning("error", "step", f"step = {step!r} s must be > 0"))
        else:
            per = 1.0 / (r.K_MC * r.V_max)
            if r.pulsation and step > per / 10.0:
                w.append(DesignWarning("warning", "step",
                                       f"step {step:.3g} s does not resolve the pulsation: the period at "
                                       f"f_max = {r.K_MC * r.V_max:.3g} Hz is {per:.3g} s ({per / step:.1f} "
                                       f"steps; >= 10 recommended); the vehicle still gets each step's exact "
                                       f"impulse"))
            if r.derivative_filter > 0 and step > r.derivative_filter:
                w.append(DesignWarning("warning", "step",
                                       f"step {step:.3g} s is longer than the derivative filter "
                                       f"{r.derivative_filter:.3g} s: the sampled loop lags"))
            tf = 1.0 / (r.omega_max if r.mode == 0 else (r.sine_omega if r.mode == 2 else 1.0))
            if r.mode != 1 and step > tf / 5.0:
                w.append(DesignWarning("warning", "step",
                                       f"step {step:.3g} s is coarse for the current's fastest component "
                                       f"({1 / tf:.3g} rad/s)"))
            if stop is not None and stop < step:
                w.append(DesignWarning("error", "step", f"stop {stop!r} s is shorter than one step"))
    return w
