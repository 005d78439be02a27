"""Linear models of the thruster-vehicle system (Krieg & Mohseni 2010, eqs. 7, 8, 10, 16) with python-control.

More: docs/internals.md, section ``vrtcosim.experiments.linear``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence

import numpy as np
from scipy.optimize import brentq

from vrtcosim.experiments.common import PAPER, as_physical_design
from vrtcosim.experiments.scaling import ScaledSystem, scaled_system, terminal_velocity
from vrtcosim.experiments.settings import OPEN_LOOP_LAWS, PD_SCALINGS  # noqa: F401 - re-exported
from vrtcosim_fmus.common.formulas import linear_drag

TWO_PI = 2.0 * math.pi
#: first-harmonic gain of f|f| against the secant at the same amplitude, 20 log10(8/(3 pi)) [dB]
DESCRIBING_FUNCTION_DB = 20.0 * math.log10(8.0 / (3.0 * math.pi))


def control_module():
    try:
        import control  # noqa: F401
    except ImportError as e:  # pragma: no cover - a declared dependency
        raise ImportError("python-control is needed for the linear models: pip install control") from e
    import control

    return control


# --------------------------------------------------------------------------- building blocks


def g_vrt(C_v: float, f0: float, tau_star: float = PAPER["tau_star"], eta: float = PAPER["eta"],
          pulsation: bool = True, gain: str = "secant"):
    """Eq. 8, thruster plant from pulsation frequency [Hz] to thrust [N] (``gain='tangent'``: 2x, see module doc)."""
    ct = control_module()
    for name, v in (("C_v", C_v), ("f0", f0), ("tau_star", tau_star)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"'{name}' = {v!r} must be > 0")
    if gain not in ("secant", "tangent"):
        raise ValueError(f"'gain' = {gain!r} must be 'secant' or 'tangent'")
    k = 1.0 if gain == "secant" else 2.0
    lag = ct.tf([k * C_v * f0 ** 2], [tau_star, f0])
    if not pulsation or eta == 0.0:
        return lag
    w = TWO_PI * f0
    puls = ct.tf([k * C_v * eta * TWO_PI * f0 ** 2, 0.0], [1.0, 0.0, w * w])
    return lag + puls


def g_sub(m: float, C: float):
    """Eq. 10, vehicle plant from thrust [N] to position [m]: 1/(m s^2 + C s)."""
    ct = control_module()
    if not (math.isfinite(m) and m > 0):
        raise ValueError(f"vehicle mass 'm' = {m!r} must be > 0")
    if not (math.isfinite(C) and C >= 0):
        raise ValueError(f"linear drag 'C' = {C!r} must be >= 0")
    return ct.tf([1.0], [m, C, 0.0])


def pd_controller(K: float = PAPER["pd_gain"], T_D: float = PAPER["pd_derivative_time"]):
    """Eq. 16, D(s) = K (T_D s + 1)."""
    ct = control_module()
    return ct.tf([K * T_D, K], [1.0])



def describing_gain_square_law(amplitude: float) -> float:
    """First-harmonic gain of y = x|x| for x = a sin(wt): (8/(3 pi)) a."""
    return 8.0 / (3.0 * math.pi) * abs(amplitude)


# --------------------------------------------------------------------------- frequency-response helpers


def freqresp(sys, omega) -> np.ndarray:
    """Complex frequency response sys(i w) at the angular frequencies ``omega`` [rad/s]."""
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    num = np.asarray(sys.num[0][0], dtype=float)
    den = np.asarray(sys.den[0][0], dtype=float)
    s = 1j * w
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.polyval(num, s) / np.polyval(den, s)


def gain_db(sys, omega):
    """20 log10 |sys(i w)| [dB] (scalar in, scalar out)."""
    h = freqresp(sys, omega)
    with np.errstate(divide="ignore"):
        g = 20.0 * np.log10(np.abs(h))
    return float(g[0]) if np.ndim(omega) == 0 else g


def phase_deg(sys, omega):
    h = freqresp(sys, omega)
    p = np.degrees(np.unwrap(np.angle(h)))
    return float(p[0]) if np.ndim(omega) == 0 else p


def cutoff(sys, level_db: float = -3.0, omega_lo: float = 1e-4, omega_hi: float = 1e3, n: int = 4000) -> float:
    """Lowest w in [omega_lo, omega_hi] where the gain crosses ``level_db`` downwards [rad/s]; nan if none."""
    w = np.logspace(math.log10(omega_lo), math.log10(omega_hi), n)
    g = gain_db(sys, w) - level_db
    idx = np.flatnonzero((g[:-1] >= 0) & (g[1:] < 0))
    if idx.size == 0:
        return float("nan")
    i = int(idx[0])
    f = lambda lw: gain_db(sys, 10.0 ** lw) - level_db  # noqa: E731
    return float(10.0 ** brentq(f, math.log10(w[i]), math.log10(w[i + 1]), xtol=1e-12))


def cutoff_from_samples(omega: Sequence[float], gain: Sequence[float], level_db: float = -3.0) -> float:
    """First downward crossing of ``level_db`` by sampled gains [dB], interpolated linearly in log w; nan if none."""
    w = np.asarray(omega, dtype=float)
    g = np.asarray(gain, dtype=float) - level_db
    order = np.argsort(w)
    w, g = w[order], g[order]
    idx = np.flatnonzero((g[:-1] >= 0) & (g[1:] < 0))
    if idx.size == 0:
        return float("nan")
    i = int(idx[0])
    lw0, lw1 = math.log10(w[i]), math.log10(w[i + 1])
    lw = lw0 + (lw1 - lw0) * g[i] / (g[i] - g[i + 1])
    return float(10.0 ** lw)


# --------------------------------------------------------------------------- regime models


@dataclass(frozen=True)
class RegimeModel:
    """The linear open- and closed-loop models of one regime.

    ``space='scaled'`` (the paper's, unit amplitude: m = M_s, C = C_s (eq. 15),
    thruster C_v,s = lam^4 C_v) or ``'physical'`` (m = M, C = C_d v_trim, C_v);
    the normalized responses X/X_d are identical (see :mod:`.scaling`).
    """

    system: ScaledSystem
    space: str = "scaled"
    tau_star: float = PAPER["tau_star"]
    eta: float = PAPER["eta"]
    pulsation: bool = True
    gain: str = "secant"
    K: float = PAPER["pd_gain"]
    T_D: float = PAPER["pd_derivative_time"]
    pd_scaling: str = "unit"  # V = K (e + T_D e')/A ('unit'), V_trim K (e + T_D e')/A ('trim'), force demand ('force')

    def __post_init__(self):
        if self.space not in ("scaled", "physical"):
            raise ValueError(f"'space' = {self.space!r} must be 'scaled' or 'physical'")
        if self.pd_scaling not in PD_SCALINGS:
            raise ValueError(f"'pd_scaling' = {self.pd_scaling!r} must be one of {', '.join(PD_SCALINGS)}")

    # ---------------------------------------------------------------- parameters in the chosen space
    @property
    def m(self) -> float:
        return self.system.M_s if self.space == "scaled" else self.system.physical.M

    @property
    def C(self) -> float:
        return self.system.C_s if self.space == "scaled" else self.system.C

    @property
    def C_v(self) -> float:
        return self.system.C_v_s if self.space == "scaled" else self.system.physical.C_v

    @property
    def K_MC(self) -> float:
        return self.system.physical.K_MC

    @property
    def f0(self) -> float:
        return self.system.f0

    @property
    def amplitude(self) -> float:
        """The maneuver amplitude in this space [m]."""
        return self.system.unit_amplitude if self.space == "scaled" else self.system.amplitude

    @property
    def V_trim(self) -> float:
        """Trim voltage f0/K_MC0 [V] (the same in both spaces)."""
        return self.system.V_trim

    # ---------------------------------------------------------------- transfer functions
    def G_VRT(self):
        return g_vrt(self.C_v, self.f0, self.tau_star, self.eta, self.pulsation, self.gain)

    def G_sub(self):
        return g_sub(self.m, self.C)

    def plant(self):
        """Voltage -> position: K_MC G_VRT G_sub."""
        return self.K_MC * self.G_VRT() * self.G_sub()

    @property
    def feedforward_gain(self) -> float:
        """k_ff = C / (K_MC G_VRT(0)) [V s/m] in this space (open-loop command V = k_ff x'_d)."""
        G0 = float(np.real(freqresp(self.G_VRT(), 0.0)[0]))
        return self.C / (self.K_MC * G0)

    def open_loop(self):
        """X/X_d with V = k_ff x'_d: k_ff K_MC G_VRT(s) / (m s + C) (the s of x'_d cancels G_sub's integrator)."""
        ct = control_module()
        return self.feedforward_gain * self.K_MC * self.G_VRT() * ct.tf([1.0], [self.m, self.C])

    def open_loop_trim(self):
        """The paper's open loop, X/X_d = (V_trim/A) K_MC G_VRT G_sub, for V = V_trim x_d/A (module doc)."""
        return (self.V_trim / self.amplitude) * self.plant()

    def open_loop_law(self, law: str = "trim"):
        """X/X_d of the linear open loop under a command law: 'trim' (the paper's) or a feed-forward law."""
        if law == "trim":
            return self.open_loop_trim()
        if law in ("thrust", "velocity"):
            return self.open_loop()
        raise ValueError(f"open-loop 'law' = {law!r} must be one of {', '.join(OPEN_LOOP_LAWS)}")

    def open_loop_voltage(self, t, omega: float, law: str = "trim", phase: float = 0.0) -> np.ndarray:
        """The open-loop command for x_d = A sin(w t + phase) in this space's units (physical: A = A* d0) [V]."""
        return open_loop_voltage(t, self.amplitude, omega, self.feedforward_gain, self.system.physical.V_max, law,
                                 C=self.C, C_v=self.C_v, K_MC=self.K_MC, phase=phase, V_trim=self.V_trim)

    def D(self):
        """PD law acting on the error in this space's metres (scaled: units of the amplitude) [V/m]; for
        ``pd_scaling='force'`` the force law [N/m] (its thruster is :meth:`force_plant`)."""
        if self.pd_scaling == "force":
            return pd_controller(self.force_gain_space, self.T_D)
        K = self.K_scaled if self.space == "scaled" else self.physical_pd_gain
        return pd_controller(K, self.T_D)

    @property
    def force_gain_space(self) -> float:
        """K_F in this space [N/m]: the (A) loop gain (K/A) K_MC C_v f0 (scaled: K K_MC C_v,s f0)."""
        K = self.K if self.space == "scaled" else self.K * self.system.unit_amplitude / self.system.amplitude
        return K * self.K_MC * self.C_v * self.f0

    @property
    def force_gain(self) -> float:
        """K_F = (K/A) K_MC C_v f0 [N/m] on the physical vehicle (convention (C)'s controller gain)."""
        return (self.K * self.system.unit_amplitude / self.system.amplitude) * self.K_MC * self.system.physical.C_v \
            * self.f0

    def force_plant(self):
        """Thrust demand -> position for (C): the inverse steady map's secant f0/(C_v f0^2) about the trim, then
        eq. 8 and eq. 10, i.e. G_VRT(s)/G_VRT(0) G_sub(s)."""
        G0 = float(np.real(freqresp(self.G_VRT(), 0.0)[0]))
        return (1.0 / G0) * self.G_VRT() * self.G_sub()

    @property
    def K_scaled(self) -> float:
        """The PD gain per unit normalised error [V]: K ('unit', and 'force' whose voltage law it is
        equivalent to in the linear loop) or V_trim K ('trim' pd_scaling)."""
        return self.K * (self.V_trim if self.pd_scaling == "trim" else 1.0)

    @property
    def physical_pd_gain(self) -> float:
        """K / A [V/m] (or V_trim K / A with ``pd_scaling='trim'``) on the physical vehicle."""
        return self.K_scaled * self.system.unit_amplitude / self.system.amplitude

    def loop(self):
        if self.pd_scaling == "force":
            return self.D() * self.force_plant()
        return self.D() * self.plant()

    def closed_loop(self):
        ct = control_module()
        return ct.feedback(self.loop(), 1)

    def closed_loop_poles(self) -> np.ndarray:
        return np.asarray(self.closed_loop().poles())

    # ---------------------------------------------------------------- numbers
    def summary(self, omega_lo: float = 1e-3, omega_hi: Optional[float] = None) -> Dict[str, Any]:
        hi = omega_hi if omega_hi is not None else 0.5 * TWO_PI * self.f0  # below the pulsation resonance
        ol, cl = self.open_loop(), self.closed_loop()
        poles = self.closed_loop_poles()
        return {
            "space": self.space,
            "m_kg": self.m,
            "C_kg_s": self.C,
            "C_v_N_Hz2": self.C_v,
            "f0_Hz": self.f0,
            "feedforward_gain_V_s_m": self.feedforward_gain,
            "open_loop_cutoff_rad_s": cutoff(ol, -3.0, omega_lo, hi),
            "open_loop_trim_cutoff_rad_s": cutoff(self.open_loop_trim(), -3.0, omega_lo, hi),
            "closed_loop_cutoff_rad_s": cutoff(cl, -3.0, omega_lo, hi),
            "linear_corner_C_over_m_rad_s": self.C / self.m,
            "closed_loop_stable": bool(np.all(np.real(poles) < 0)),
            "closed_loop_max_pole_real": float(np.max(np.real(poles))),
            "pd_gain_physical_V_m": self.physical_pd_gain,
        }


def regime_model(regime: str, design: Any = None, space: str = "scaled", **kw) -> RegimeModel:
    """The paper's linear model for a regime ('cruising', 'transition', 'docking') of a design."""
    p = as_physical_design(design)
    sysk = {k: kw.pop(k) for k in ("A_star", "f0", "V_trim") if k in kw}
    s = scaled_system(p, regime=regime, **sysk)
    kw.setdefault("tau_star", p.tau_star)
    kw.setdefault("eta", p.eta)
    return RegimeModel(s, space=space, **kw)


# --------------------------------------------------------------------------- the command for co-simulation


def open_loop_voltage(t, amplitude: float, omega: float, k_ff: float, V_max: float, law: str = "trim",
                      C: Optional[float] = None, C_v: Optional[float] = None, K_MC: Optional[float] = None,
                      phase: float = 0.0, V_trim: Optional[float] = None) -> np.ndarray:
    """Open-loop voltage for x_d = A sin(w t + phase), saturated at +-V_max [V].

    ``law='trim'`` (default, the paper's open loop): V = V_trim x_d/A (needs V_trim).
    ``law='thrust'``: the linear thrust demand C x'_d through the inverse steady
    map, V = sign(x'_d) sqrt(C |x'_d| / C_v) / K_MC (needs C, C_v, K_MC).
    ``law='velocity'``: V = k_ff x'_d (see the module doc).
    Use :meth:`RegimeModel.open_loop_voltage` for a regime's physical vehicle.
    """
    t = np.asarray(t, dtype=float)
    xd_dot = amplitude * omega * np.cos(omega * t + phase)
    if law == "trim":
        if V_trim is None:
            raise ValueError("law='trim' needs V_trim")
        V = V_trim * np.sin(omega * t + phase)
    elif law == "velocity":
        V = k_ff * xd_dot
    elif law == "thrust":
        if None in (C, C_v, K_MC):
            raise ValueError("law='thrust' needs C, C_v and K_MC")
        V = np.sign(xd_dot) * np.sqrt(C * np.abs(xd_dot) / C_v) / K_MC
    else:
        raise ValueError(f"open-loop 'law' = {law!r} must be one of {', '.join(OPEN_LOOP_LAWS)}")
    return np.clip(V, -V_max, V_max)


def quasi_steady_velocity(xd_dot, C_d: float, C_v: float, K_MC: float, k_ff: float) -> np.ndarray:
    """Velocity at which the nonlinear drag balances the steady thrust of V = k_ff x'_d (no saturation)."""
    T = C_v * (K_MC * k_ff) ** 2 * np.asarray(xd_dot) * np.abs(xd_dot)
    return np.sign(T) * np.sqrt(np.abs(T) / C_d)


__all__ = [
    "g_vrt", "g_sub", "pd_controller", "linear_drag", "describing_gain_square_law", "freqresp", "gain_db",
    "phase_deg", "cutoff", "cutoff_from_samples", "RegimeModel", "regime_model", "open_loop_voltage",
    "quasi_steady_velocity", "terminal_velocity", "OPEN_LOOP_LAWS", "PD_SCALINGS", "DESCRIBING_FUNCTION_DB",
]
