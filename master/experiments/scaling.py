"""Maneuver scaling (Krieg & Mohseni 2010, Sec. V-A/B, eqs. 12-15), derived consistently.

More: docs/internals.md, section ``vrtcosim.experiments.scaling``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional

import numpy as np

from vrtcosim.experiments.common import PhysicalDesign, as_physical_design, get_regime
from vrtcosim_fmus.vehicle.physics import drag_step

UNIT_AMPLITUDE = 1.0  # m: the scaled space's maneuver amplitude ("A = 1")


# --------------------------------------------------------------------------- physical design numbers


def natural_maneuver_frequency(design: Any = None) -> float:
    """w0 = sqrt(T_max / (M d0)) [rad/s]: our consistent form of eq. 12 (see module docstring)."""
    p = as_physical_design(design)
    return math.sqrt(p.T_max / (p.M * p.diameter))


def natural_maneuver_frequency_closed_form(design: Any = None) -> float:
    """w0 = sqrt(C_v/(rho pi)) K_MC0 V_max / d0^2: the same as :func:`natural_maneuver_frequency`
    when M = rho pi d0^3 (the paper's mass), written in the paper's variables."""
    p = as_physical_design(design)
    return math.sqrt(p.C_v / (p.rho * math.pi)) * p.K_MC * p.V_max / p.diameter ** 2


def eq12_as_printed(design: Any = None) -> Dict[str, Any]:
    """Eq. 12 read as (C_v/(rho pi))^(1/4) (K_MC0 V_max / d0)^(1/2) -- value and dimension, for the docs."""
    p = as_physical_design(design)
    val = (p.C_v / (p.rho * math.pi)) ** 0.25 * (p.K_MC * p.V_max / p.diameter) ** 0.5
    return {"value": val, "dimension": "m^(1/2) s^(-1/2)", "is_frequency": False}


def terminal_velocity(thrust: float, C_d: float) -> float:
    """sqrt(|T|/C_d) with the sign of T [m/s]."""
    return math.copysign(math.sqrt(abs(thrust) / C_d), thrust) if C_d > 0 else math.inf


def trim_voltage(design: Any, f0: float) -> float:
    """V_trim = f0 / K_MC0: the voltage giving the trim pulsation frequency f0 on the physical thruster."""
    p = as_physical_design(design)
    if not (math.isfinite(f0) and f0 > 0):
        raise ValueError(f"trim frequency 'f0' = {f0!r} must be > 0 Hz")
    V = f0 / p.K_MC
    if V > p.V_max * (1 + 1e-12):
        raise ValueError(f"trim frequency f0 = {f0} Hz needs {V:.3g} V > V_max = {p.V_max} V")
    return V


# --------------------------------------------------------------------------- the scaled-equivalent system


@dataclass(frozen=True)
class ScaledSystem:
    """The physical maneuver (A = A* d0) and its scaled-equivalent with unit amplitude.

    ``physical``: the design; every ``*_s`` attribute is the scaled space's.
    """

    physical: PhysicalDesign
    A_star: float
    f0: float  # trim pulsation frequency [Hz] (physical)
    V_trim: float  # trim voltage [V] (the same in both spaces)
    unit_amplitude: float = UNIT_AMPLITUDE

    # ---------------------------------------------------------------- geometry
    @property
    def amplitude(self) -> float:
        """Physical maneuver amplitude A = A* d0 [m]."""
        return self.A_star * self.physical.diameter

    @property
    def lam(self) -> float:
        """Length ratio scaled/physical, ell / A [1]."""
        return self.unit_amplitude / self.amplitude

    @property
    def d_s(self) -> float:
        """Scaled diameter lam d0 = ell / A* [m] (the paper's d = 1/A*)."""
        return self.lam * self.physical.diameter

    @property
    def M_s(self) -> float:
        """Scaled mass lam^3 M [kg] (= rho pi / A*^3 for the paper's M = rho pi d0^3)."""
        return self.lam ** 3 * self.physical.M

    @property
    def M_s_paper(self) -> float:
        """The paper's rho pi d_s^3 = rho pi / A*^3 [kg]."""
        return self.physical.rho * math.pi * self.d_s ** 3

    @property
    def C_d_s(self) -> float:
        """Scaled quadratic drag constant lam^2 C_d = 1/2 rho sigma d_s^2 C_D [kg/m]."""
        return self.lam ** 2 * self.physical.C_d

    # ---------------------------------------------------------------- thruster
    @property
    def thrust_ratio(self) -> float:
        """Force ratio scaled/physical lam^4."""
        return self.lam ** 4

    @property
    def C_v_s(self) -> float:
        """Exactly similar scaled thruster: lam^4 C_v with K_MC unchanged [N/Hz2]."""
        return self.thrust_ratio * self.physical.C_v

    @property
    def nozzle_diameter_s(self) -> float:
        """The exactly similar thruster is the geometrically scaled one: C_v ~ D^4 at fixed L/D, so
        lam^4 C_v is the nozzle lam D (same rho, K_MC, stroke ratio) [m]."""
        return self.lam * self.physical.nozzle_diameter

    @property
    def K_MC_s(self) -> float:
        """The paper's eq. 13: K_MC0 / (A* d0)^2 = lam^2 K_MC0 [Hz/V] (same V -> T_ss map as C_v_s)."""
        return self.physical.K_MC * self.lam ** 2

    @property
    def K_MC_eq14(self) -> float:
        """Eq. 14: K_MC0 (A0*/A*)^2 with A0* = ell/d0 -- identical to eq. 13."""
        A0 = self.unit_amplitude / self.physical.diameter
        return self.physical.K_MC * (A0 / self.A_star) ** 2

    @property
    def T_max_s(self) -> float:
        return self.thrust_ratio * self.physical.T_max

    # ---------------------------------------------------------------- trim and linear drag
    @property
    def T_trim(self) -> float:
        """Physical trim thrust C_v (K_MC0 V_trim)^2 = C_v f0^2 [N]."""
        return self.physical.C_v * (self.physical.K_MC * self.V_trim) ** 2

    @property
    def v_trim(self) -> float:
        """Physical trim velocity: terminal velocity at the trim thrust [m/s] (velocity-drag relation)."""
        return terminal_velocity(self.T_trim, self.physical.C_d)

    @property
    def C(self) -> float:
        """Physical secant linear drag C_d v_trim (eq. 10) [kg/s]."""
        return self.physical.C_d * self.v_trim

    @property
    def C_s(self) -> float:
        """Scaled linear drag from eq. 15: K_MC(A*) V_trim / A* sqrt(rho C_D C_v sigma / 2) [kg/s]
        (written with d_s = ell/A* in place of 1/A*)."""
        p = self.physical
        return self.K_MC_s * self.V_trim * self.d_s * math.sqrt(p.rho * p.drag_coefficient * p.C_v * p.aspect_ratio / 2)

    @property
    def v_trim_s(self) -> float:
        return self.lam * self.v_trim

    # ---------------------------------------------------------------- frequencies
    @property
    def omega0(self) -> float:
        """Natural maneuver frequency (eq. 12, consistent form) [rad/s]; the same in both spaces."""
        return natural_maneuver_frequency(self.physical)

    @property
    def omega0_scaled(self) -> float:
        """sqrt(T_max,s / (M_s d_s)): equals omega0 (invariance check)."""
        return math.sqrt(self.T_max_s / (self.M_s * self.d_s))

    @property
    def omega_acceleration_limit(self) -> float:
        """Highest w at which the maneuver's peak acceleration A w^2 is within T_max/M: w0/sqrt(A*) [rad/s]."""
        p = self.physical
        return math.sqrt(p.T_max / (p.M * self.amplitude))

    @property
    def omega_drag_limit(self) -> float:
        """Highest w at which the maneuver's peak velocity A w is within the terminal velocity at T_max [rad/s]."""
        p = self.physical
        return terminal_velocity(p.T_max, p.C_d) / self.amplitude

    @property
    def linear_corner(self) -> float:
        """C/M of the linear vehicle (eq. 10) [rad/s]; the same as C_s/M_s."""
        return self.C / self.physical.M

    # ---------------------------------------------------------------- mapping between the spaces
    def to_physical(self, **q) -> Dict[str, Any]:
        """Map scaled-space quantities to physical ones.

        Keywords (any subset): time, omega (unchanged), position, velocity,
        acceleration (divided by lam), thrust, force (divided by lam^4),
        voltage (unchanged), frequency (unchanged with the exactly similar
        thruster), gain_db (unchanged: |x|/A = |x_s|/ell).
        """
        return _map(q, self.lam, inverse=True)

    def to_scaled(self, **q) -> Dict[str, Any]:
        """Inverse of :meth:`to_physical`."""
        return _map(q, self.lam, inverse=False)

    def summary(self) -> Dict[str, float]:
        p = self.physical
        return {
            "A_star": self.A_star,
            "amplitude_m": self.amplitude,
            "lambda": self.lam,
            "f0_Hz": self.f0,
            "V_trim_V": self.V_trim,
            "T_trim_N": self.T_trim,
            "v_trim_m_s": self.v_trim,
            "C_kg_s": self.C,
            "linear_corner_rad_s": self.linear_corner,
            "omega0_rad_s": self.omega0,
            "omega_acceleration_limit_rad_s": self.omega_acceleration_limit,
            "omega_drag_limit_rad_s": self.omega_drag_limit,
            "scaled_diameter_m": self.d_s,
            "scaled_mass_kg": self.M_s,
            "scaled_mass_paper_kg": self.M_s_paper,
            "scaled_drag_constant_kg_m": self.C_d_s,
            "scaled_C_v_N_Hz2": self.C_v_s,
            "scaled_K_MC_eq13_Hz_V": self.K_MC_s,
            "scaled_C_eq15_kg_s": self.C_s,
            "physical_mass_kg": p.M,
            "physical_drag_constant_kg_m": p.C_d,
            "physical_C_v_N_Hz2": p.C_v,
            "physical_T_max_N": p.T_max,
        }


_LENGTH_KEYS = ("position", "velocity", "acceleration", "amplitude")
_FORCE_KEYS = ("thrust", "force", "drag_force", "mean_thrust", "steady_thrust")
_SAME_KEYS = ("time", "omega", "voltage", "frequency", "gain_db", "phase")


def _map(q: Mapping[str, Any], lam: float, inverse: bool) -> Dict[str, Any]:
    out = {}
    for k, v in q.items():
        a = np.asarray(v, dtype=float)
        if k in _LENGTH_KEYS:
            r = a / lam if inverse else a * lam
        elif k in _FORCE_KEYS:
            r = a / lam ** 4 if inverse else a * lam ** 4
        elif k in _SAME_KEYS:
            r = a.copy()
        else:
            raise ValueError(f"cannot map {k!r} between the spaces: known are "
                             f"{', '.join(_LENGTH_KEYS + _FORCE_KEYS + _SAME_KEYS)}")
        out[k] = float(r) if r.ndim == 0 else r
    return out


def scaled_system(design: Any = None, A_star: Optional[float] = None, f0: Optional[float] = None,
                  V_trim: Optional[float] = None, regime: Optional[str] = None,
                  unit_amplitude: float = UNIT_AMPLITUDE) -> ScaledSystem:
    """The scaled-equivalent system for a design and a scale factor.

    Give ``regime`` ('cruising', 'transition', 'docking') for the paper's A*
    and f0, or ``A_star`` and ``f0`` (or ``V_trim``) directly.
    """
    p = as_physical_design(design)
    if regime is not None:
        r = get_regime(regime)
        A_star = r.A_star if A_star is None else A_star
        f0 = r.f0 if f0 is None and V_trim is None else f0
    if A_star is None or not (math.isfinite(A_star) and A_star > 0):
        raise ValueError(f"scale factor 'A_star' = {A_star!r} must be > 0")
    if not (math.isfinite(unit_amplitude) and unit_amplitude > 0):
        raise ValueError(f"'unit_amplitude' = {unit_amplitude!r} must be > 0")
    if V_trim is None:
        if f0 is None:
            raise ValueError("give the trim frequency 'f0' [Hz] or the trim voltage 'V_trim' [V]")
        V_trim = trim_voltage(p, f0)
    else:
        if not (math.isfinite(V_trim) and 0 < V_trim <= p.V_max):
            raise ValueError(f"'V_trim' = {V_trim!r} must be in (0, V_max = {p.V_max}] V")
        f0 = p.K_MC * V_trim if f0 is None else f0
    return ScaledSystem(p, float(A_star), float(f0), float(V_trim), float(unit_amplitude))


# --------------------------------------------------------------------------- numerical similarity check


def simulate_vehicle(mass: float, C_d: float, thrust, t: np.ndarray) -> Dict[str, np.ndarray]:
    """Integrate eq. 9 (still water) with the vehicle unit's exact drag step, thrust held per interval."""
    t = np.asarray(t, dtype=float)
    T = np.broadcast_to(np.asarray(thrust, dtype=float), t.shape)
    x = np.zeros_like(t)
    v = np.zeros_like(t)
    k = C_d / mass
    for i in range(len(t) - 1):
        vi, di = drag_step(v[i], T[i] / mass, k, t[i + 1] - t[i])
        v[i + 1] = vi
        x[i + 1] = x[i] + di
    return {"time": t, "position": x, "velocity": v}


def similarity_check(system: ScaledSystem, thrust, t: np.ndarray) -> Dict[str, float]:
    """Simulate the physical vehicle under ``thrust(t)`` and the scaled one under lam^4 thrust(t);
    return the largest difference of the normalized positions x/A and x_s/ell."""
    p = system.physical
    T = np.asarray(thrust, dtype=float)
    phys = simulate_vehicle(p.M, p.C_d, T, t)
    scal = simulate_vehicle(system.M_s, system.C_d_s, system.thrust_ratio * T, t)
    xn_p = phys["position"] / system.amplitude
    xn_s = scal["position"] / system.unit_amplitude
    scale = max(float(np.max(np.abs(xn_p))), 1e-300)
    return {
        "max_abs_diff_normalized": float(np.max(np.abs(xn_p - xn_s))),
        "max_rel_diff": float(np.max(np.abs(xn_p - xn_s)) / scale),
        "max_normalized_position": scale,
    }


__all__ = [
    "UNIT_AMPLITUDE", "natural_maneuver_frequency", "natural_maneuver_frequency_closed_form", "eq12_as_printed",
    "terminal_velocity", "trim_voltage", "ScaledSystem", "scaled_system", "simulate_vehicle", "similarity_check",
]
