"""Ocean current from a Pierson-Moskowitz sea (Krieg & Mohseni 2010, Sec. VII, eqs. 19-21) -- numpy only.

S(w) = A w^-5 exp(-B/w^4), A = alpha g^2, B = beta (g/U)^4 (eq. 19); the current is the orbital
velocity of linear deep-water waves at depth z, S_u(w) = w^2 exp(-2 w^2 z/g) S(w), synthesised
as mean + sum_i a_i cos(w_i t + phi_i) with one jittered frequency per equal bin and the bin's
energy (numpy PCG64(seed): first the jitters, then the phases).  Deterministic for a seed and a
function of t alone.  Derivations and the outputs' Taylor evaluation: fmus/ocean/README.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Tuple

import numpy as np

G = 9.81  # m/s2, gravitational acceleration
ALPHA = 8.1e-3  # Phillips constant (PM 1964)
BETA = 0.74  # PM shape constant, referred to the wind speed at 19.5 m

MODE_PM = 0
MODE_CONSTANT = 1
MODE_SINE = 2
MODES = {MODE_PM: "Pierson-Moskowitz", MODE_CONSTANT: "constant", MODE_SINE: "single sine"}

MAX_COMPONENTS = 100_000
_EXP_FLOOR = 700.0  # exp(-700) ~ 1e-304: below this an exponent contributes nothing


# --------------------------------------------------------------- elevation (eq. 19)
def pm_constants(U: float) -> Tuple[float, float]:
    """(A = alpha g^2 [m2/s4], B = beta (g/U)^4 [rad4/s4]) of eq. 19 for wind speed U [m/s]."""
    U = float(U)
    if not (math.isfinite(U) and U > 0.0):
        raise ValueError(f"'wind_speed' = {U!r} must be > 0 for a Pierson-Moskowitz sea")
    return ALPHA * G * G, BETA * (G / U) ** 4


def pm_spectrum(omega, U: float):
    """PM elevation spectrum S(w) [m2 s/rad] (eq. 19); 0 for w <= 0."""
    A, B = pm_constants(U)
    w = np.asarray(omega, dtype=float)
    out = np.zeros_like(w)
    pos = w > 0.0
    wp = w[pos]
    x = np.minimum(B / wp ** 4, 2 * _EXP_FLOOR)
    out[pos] = A * wp ** -5 * np.exp(-x)
    return out if out.ndim else float(out)


def velocity_spectrum(omega, U: float, depth: float = 0.0):
    """Spectrum of the horizontal orbital velocity at depth z [m2/s2 per rad/s]:
    S_u(w) = w^2 exp(-2 w^2 z/g) S(w)."""
    A, B = pm_constants(U)
    z = float(depth)
    w = np.asarray(omega, dtype=float)
    out = np.zeros_like(w)
    pos = w > 0.0
    wp = w[pos]
    x = np.minimum(B / wp ** 4 + 2.0 * wp * wp * z / G, 2 * _EXP_FLOOR)
    out[pos] = A * wp ** -3 * np.exp(-x)
    return out if out.ndim else float(out)


def pm_peak(U: float) -> float:
    """Peak of the elevation spectrum, (4B/5)^(1/4) = 0.877 g/U [rad/s]."""
    _, B = pm_constants(U)
    return (0.8 * B) ** 0.25


def pm_energy_fraction(omega_c, U: float):
    """E(w_c)/E0 of eq. 21 for the elevation spectrum, closed form exp(-B/w_c^4)."""
    _, B = pm_constants(U)
    w = np.asarray(omega_c, dtype=float)
    with np.errstate(divide="ignore"):
        out = np.where(w > 0.0, np.exp(-B / np.where(w > 0.0, w, 1.0) ** 4), 0.0)
    return out if out.ndim else float(out)


def pm_cutoff(fraction: float, U: float) -> float:
    """Sharp cutoff w_c capturing ``fraction`` of the elevation energy: (B / ln(1/fraction))^(1/4)."""
    _, B = pm_constants(U)
    f = float(fraction)
    if not (0.0 < f < 1.0):
        raise ValueError(f"'fraction' = {f!r} must be in (0, 1)")
    return (B / math.log(1.0 / f)) ** 0.25


def pm_elevation_variance(U: float) -> float:
    """m0 = integral of S = A/(4B) [m2]."""
    A, B = pm_constants(U)
    return A / (4.0 * B)


def significant_wave_height(U: float) -> float:
    """H_s = 4 sqrt(m0) = 0.21 U^2/g [m]."""
    return 4.0 * math.sqrt(pm_elevation_variance(U))


def wind_speed_for_peak(omega_p: float) -> float:
    """The wind speed whose elevation spectrum peaks at omega_p [rad/s] (inverse of pm_peak)."""
    return G * (0.8 * BETA) ** 0.25 / float(omega_p)


# --------------------------------------------------------------- orbital velocity at depth
def velocity_variance_surface(U: float) -> float:
    """Closed form of the integral of S_u at z = 0: A sqrt(pi) / (4 sqrt(B)) [m2/s2]."""
    A, B = pm_constants(U)
    return A * math.sqrt(math.pi) / (4.0 * math.sqrt(B))


def velocity_energy_fraction_surface(omega_c, U: float):
    """Closed form of the velocity-spectrum fraction below w_c at z = 0: erfc(sqrt(B)/w_c^2)."""
    _, B = pm_constants(U)
    w = np.atleast_1d(np.asarray(omega_c, dtype=float))
    out = np.array([math.erfc(math.sqrt(B) / x ** 2) if x > 0 else 0.0 for x in w])
    return out.reshape(np.shape(omega_c)) if np.ndim(omega_c) else float(out[0])


def velocity_peak(U: float, depth: float = 0.0) -> float:
    """Peak of S_u: x = w^2 solves (4z/g) x^3 + 3 x^2 - 4B = 0 (one positive root)."""
    _, B = pm_constants(U)
    z = float(depth)
    x = math.sqrt(4.0 * B / 3.0)  # z = 0 root, an upper bound for z > 0
    if z > 0.0:
        c = 4.0 * z / G
        lo, hi = 0.0, x
        for _ in range(200):  # bisection on a monotone cubic: robust, ~1e-15 relative
            mid = 0.5 * (lo + hi)
            if c * mid ** 3 + 3.0 * mid * mid - 4.0 * B > 0.0:
                hi = mid
            else:
                lo = mid
            if hi - lo <= 1e-15 * hi:
                break
        x = 0.5 * (lo + hi)
    return math.sqrt(x)


def _support(U: float, depth: float) -> Tuple[float, float]:
    """[lo, hi] outside which S_u carries a relative energy below ~1e-12."""
    _, B = pm_constants(U)
    lo = (B / _EXP_FLOOR) ** 0.25
    hi = B ** 0.25 * 1e6  # z = 0 tail beyond hi: ~ (2/sqrt(pi)) sqrt(B)/hi^2 ~ 1e-12
    if depth > 0.0:
        hi = min(hi, math.sqrt(_EXP_FLOOR * G / (2.0 * depth)))
    return lo, max(hi, 2.0 * lo)


def _simpson_log(f, a: float, b: float, n: int = 4000) -> float:
    """Composite Simpson of f(w) dw over [a, b] on a log grid (w = e^s, dw = w ds)."""
    if not (b > a > 0.0):
        return 0.0
    n += n % 2
    s = np.linspace(math.log(a), math.log(b), n + 1)
    w = np.exp(s)
    y = f(w) * w
    h = (s[-1] - s[0]) / n
    return float(h / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum()))


def velocity_variance(U: float, depth: float = 0.0, omega_min: float = 0.0,
                      omega_max: float = math.inf) -> float:
    """Integral of S_u over [omega_min, omega_max] (numeric, Simpson on a log grid) [m2/s2]."""
    lo, hi = _support(U, depth)
    a, b = max(lo, float(omega_min)), min(hi, float(omega_max))
    return _simpson_log(lambda w: velocity_spectrum(w, U, depth), a, b)


def acceleration_variance(U: float, depth: float = 0.0, omega_min: float = 0.0,
                          omega_max: float = math.inf) -> float:
    """Integral of w^2 S_u [m2/s4] (variance of the current's time derivative)."""
    lo, hi = _support(U, depth)
    a, b = max(lo, float(omega_min)), min(hi, float(omega_max))
    if depth <= 0.0 and omega_max == math.inf:
        return math.inf  # w^2 S_u ~ 1/w at z = 0: the full-band integral diverges
    return _simpson_log(lambda w: w * w * velocity_spectrum(w, U, depth), a, b)


def velocity_energy_fraction(omega_c, U: float, depth: float = 0.0):
    """Fraction of the orbital-velocity energy below a sharp cutoff w_c (numeric; scalar or array w_c)."""
    lo, hi = _support(U, depth)
    total = velocity_variance(U, depth)

    def one(w: float) -> float:
        if w <= lo:
            return 0.0
        if w >= hi:
            return 1.0
        return velocity_variance(U, depth, lo, w) / total

    if np.ndim(omega_c):
        wc = np.asarray(omega_c, dtype=float)
        return np.array([one(float(w)) for w in wc.ravel()]).reshape(wc.shape)
    return one(float(omega_c))


def velocity_cutoff(fraction: float, U: float, depth: float = 0.0) -> float:
    """Sharp cutoff w_c capturing ``fraction`` of the velocity energy (bisection in log w)."""
    f = float(fraction)
    if not (0.0 < f < 1.0):
        raise ValueError(f"'fraction' = {f!r} must be in (0, 1)")
    lo, hi = _support(U, depth)
    total = velocity_variance(U, depth)
    a, b = math.log(lo), math.log(hi)
    for _ in range(100):
        m = 0.5 * (a + b)
        if velocity_variance(U, depth, lo, math.exp(m)) < f * total:
            a = m
        else:
            b = m
        if b - a < 1e-12:
            break
    return math.exp(0.5 * (a + b))


def band_for_fraction(fraction: float, U: float, depth: float = 0.0) -> Tuple[float, float]:
    """[w_lo, w_hi] leaving (1 - fraction)/2 of the velocity energy on each side."""
    tail = 0.5 * (1.0 - float(fraction))
    return velocity_cutoff(tail, U, depth), velocity_cutoff(1.0 - tail, U, depth)


# --------------------------------------------------------------- synthesis
def _bin_energy(spectrum, edges: np.ndarray) -> np.ndarray:
    """Integral of ``spectrum`` over each bin (composite Simpson, >= 16 panels per bin)."""
    n = len(edges) - 1
    m = max(16, int(math.ceil(8192 / n)))
    m += m % 2
    t = np.linspace(0.0, 1.0, m + 1)
    width = np.diff(edges)
    w = edges[:-1, None] + width[:, None] * t[None, :]
    y = spectrum(w)
    wts = np.ones(m + 1)
    wts[1:-1:2] = 4.0
    wts[2:-1:2] = 2.0
    return (y @ wts) * width / (3.0 * m)


def synthesize_components(U: float, depth: float, n: int, omega_min: float, omega_max: float,
                          seed: int) -> Dict[str, np.ndarray]:
    """Frequencies [rad/s], phases [rad], velocity and elevation amplitudes of the random-phase sum."""
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    edges = np.linspace(float(omega_min), float(omega_max), int(n) + 1)
    jitter = rng.random(int(n))
    phase = 2.0 * math.pi * rng.random(int(n))
    omega = edges[:-1] + jitter * np.diff(edges)
    e_u = _bin_energy(lambda w: velocity_spectrum(w, U, depth), edges)
    e_eta = _bin_energy(lambda w: pm_spectrum(w, U), edges)
    return {
        "omega": omega,
        "phase": phase,
        "amp_u": np.sqrt(2.0 * e_u),
        "amp_eta": np.sqrt(2.0 * e_eta),
    }


def random_phase_sum(t, omega, phase, amp, derivative: bool = False, chunk: int = 4096):
    """sum_i amp_i cos(omega_i t + phase_i) (or its time derivative) at scalar or array t."""
    tt = np.asarray(t, dtype=float)
    if tt.ndim == 0:
        arg = omega * float(tt) + phase
        return float(-(amp * omega) @ np.sin(arg)) if derivative else float(amp @ np.cos(arg))
    flat = tt.ravel()
    out = np.empty_like(flat)
    coef = -(amp * omega) if derivative else amp
    fn = np.sin if derivative else np.cos
    for i in range(0, flat.size, chunk):
        arg = flat[i:i + chunk, None] * omega[None, :] + phase[None, :]
        out[i:i + chunk] = fn(arg) @ coef
    return out.reshape(tt.shape)


# --------------------------------------------------------------- the unit's model
@dataclass
class OceanParams:
    mode: int = MODE_PM
    wind_speed: float = 5.0  # m/s at 19.5 m: H_s = 0.53 m, elevation peak 1.72 rad/s
    depth: float = 5.0  # m: orbital-velocity std 0.041 m/s (3 sigma = 0.12 m/s)
    mean_current: float = 0.0  # m/s
    seed: int = 1
    n_components: int = 200
    omega_min: float = 0.5  # rad/s  } with the defaults the band holds all but ~1e-9 of the
    omega_max: float = 6.0  # rad/s  } velocity energy and 99.2 % of the elevation energy
    sine_amplitude: float = 0.05  # m/s
    sine_omega: float = 1.0  # rad/s

    _INT = ("mode", "seed", "n_components")


_TAYLOR_TERMS = 15  # terms of the per-interval Taylor series of the outputs (see OceanModel.output_list)
_TAYLOR_SPAN = 1.2  # omega_max * interval length: |omega delta| <= 0.6, remainder 0.6^15/15! < 4e-16


class OceanModel:
    """State: the time t; plus the component arrays drawn from the seed at initialization."""

    OUTPUTS = ("current_velocity", "current_acceleration", "surface_elevation")
    NUMPY_FREE = True  # the step is scalar code; numpy once per Taylor interval, quieted there

    def __init__(self, params: OceanParams):
        self.p = params
        self.t = 0.0
        self.omega = self.phase = self.amp_u = self.amp_eta = None
        self._taylor = None

    @classmethod
    def from_dict(cls, d: Dict) -> "OceanModel":
        kw = {}
        for k, v in d.items():
            if k in OceanParams.__dataclass_fields__ and not k.startswith("_"):
                kw[k] = int(v) if k in OceanParams._INT else float(v)
        return cls(OceanParams(**kw))

    # ------------------------------------------------------------- checks
    def validate(self):
        p = self.p
        if p.mode not in MODES:
            raise ValueError(f"'mode' = {p.mode!r} must be 0 (Pierson-Moskowitz), 1 (constant) or 2 (single sine)")
        for name in ("wind_speed", "depth", "mean_current", "omega_min", "omega_max",
                     "sine_amplitude", "sine_omega"):
            if not math.isfinite(getattr(p, name)):
                raise ValueError(f"'{name}' = {getattr(p, name)!r} must be a finite number")
        if p.mode == MODE_PM and not p.wind_speed > 0.0:
            raise ValueError(f"'wind_speed' = {p.wind_speed!r} must be > 0 in Pierson-Moskowitz mode (mode 0)")
        if p.wind_speed < 0.0:
            raise ValueError(f"'wind_speed' = {p.wind_speed!r} must be >= 0")
        if not p.omega_min > 0.0:
            raise ValueError(f"'omega_min' = {p.omega_min!r} must be > 0")
        if not p.omega_max > p.omega_min:
            raise ValueError(f"'omega_max' = {p.omega_max!r} must be > omega_min = {p.omega_min!r}")
        if not 1 <= p.n_components <= MAX_COMPONENTS:
            raise ValueError(f"'n_components' = {p.n_components!r} must be between 1 and {MAX_COMPONENTS}")
        if not p.depth >= 0.0:
            raise ValueError(f"'depth' = {p.depth!r} must be >= 0 (metres below the mean surface)")
        if p.seed < 0:
            raise ValueError(f"'seed' = {p.seed!r} must be >= 0")
        if not p.sine_omega >= 0.0:
            raise ValueError(f"'sine_omega' = {p.sine_omega!r} must be >= 0")

    # ------------------------------------------------------------- protocol
    def _draw(self):
        p = self.p
        if p.mode == MODE_PM:
            c = synthesize_components(p.wind_speed, p.depth, p.n_components, p.omega_min, p.omega_max, p.seed)
            self.omega, self.phase, self.amp_u, self.amp_eta = c["omega"], c["phase"], c["amp_u"], c["amp_eta"]
        else:
            self.omega = self.phase = self.amp_u = self.amp_eta = np.zeros(0)
        self._taylor = None

    def initialize(self, t0: float, inputs=None):
        self.t = float(t0)
        self._draw()

    def step(self, t: float, h: float, inputs=None):
        self.t = float(t) + float(h)

    def evaluate(self, t) -> Dict[str, np.ndarray]:
        """current_velocity, current_acceleration, surface_elevation at time(s) t (the closed-form sum)."""
        p = self.p
        if self.omega is None:
            self._draw()
        tt = np.asarray(t, dtype=float)
        if p.mode == MODE_PM:
            u = p.mean_current + random_phase_sum(tt, self.omega, self.phase, self.amp_u)
            a = random_phase_sum(tt, self.omega, self.phase, self.amp_u, derivative=True)
            eta = random_phase_sum(tt, self.omega, self.phase, self.amp_eta)
        elif p.mode == MODE_SINE:
            wt = p.sine_omega * tt
            u = p.mean_current + p.sine_amplitude * np.sin(wt)
            a = p.sine_amplitude * p.sine_omega * np.cos(wt)
            eta = np.zeros_like(tt)
        else:
            u = np.full_like(tt, p.mean_current)
            a = np.zeros_like(tt)
            eta = np.zeros_like(tt)
        if tt.ndim == 0:
            return {"current_velocity": float(u), "current_acceleration": float(a),
                    "surface_elevation": float(eta)}
        return {"current_velocity": u, "current_acceleration": a, "surface_elevation": eta}

    # ------------------------------------------- the outputs: Taylor series per time interval
    def _taylor_setup(self):
        """Interval length [s] and the derivative weights amp_i omega_i^k."""
        span = _TAYLOR_SPAN / float(np.max(self.omega))
        k = np.arange(_TAYLOR_TERMS + 1, dtype=float)
        fact = np.array([float(math.factorial(int(j))) for j in k])
        powk = self.omega[None, :] ** k[:, None]
        self._taylor = [span, None, 0, None, self.amp_u[None, :] * powk, self.amp_eta[None, :] * powk, fact]

    def _taylor_interval(self, m: int):
        """Taylor coefficients of u, a, eta about the middle of interval m (from cos and sin there)."""
        span, _, _, _, Wu, We, fact = self._taylor
        mid = (m + 0.5) * span
        with np.errstate(all="ignore"):
            th = self.omega * mid + self.phase
            c, s = np.cos(th), np.sin(th)
            K = _TAYLOR_TERMS
            sgn = np.array([(1.0, -1.0, -1.0, 1.0)[j % 4] for j in range(K + 1)])
            even = np.arange(K + 1) % 2 == 0
            du = sgn * np.where(even, Wu @ c, Wu @ s)  # u^(k)(t_mid), k = 0..K
            de = sgn * np.where(even, We @ c, We @ s)
            cu = du[:K] / fact[:K]
            ca = du[1:] / fact[:K]  # a^(k)/k! = u^(k+1)/k!
            ce = de[:K] / fact[:K]
        cu[0] += self.p.mean_current
        self._taylor[1:4] = [m, mid, list(zip(cu[::-1].tolist(), ca[::-1].tolist(), ce[::-1].tolist()))]

    def output_list(self, inputs=None) -> list:
        """The outputs at the current time, in OUTPUTS order.

        PM mode: the sum on fixed intervals of 1.2/omega_max (counted from t = 0, whatever the step)
        by its Taylor expansion about the interval's middle, 15 terms (remainder < 4e-16 of the
        summed amplitudes): one cos/sin per component per interval instead of per step, and a
        function of t alone, so the same value at the same t for any communication step.
        """
        p = self.p
        if p.mode == MODE_PM:
            if self._taylor is None:
                if self.omega is None:
                    self._draw()
                self._taylor_setup()
            tay = self._taylor
            t = self.t
            m = math.floor(t / tay[0])
            if m != tay[1]:
                self._taylor_interval(m)
            d = t - tay[2]
            u = a = e = 0.0
            for cu, ca, ce in tay[3]:
                u = u * d + cu
                a = a * d + ca
                e = e * d + ce
            return [u, a, e]
        t = self.t
        if p.mode == MODE_SINE:
            wt = p.sine_omega * t
            return [p.mean_current + p.sine_amplitude * math.sin(wt), p.sine_amplitude * p.sine_omega * math.cos(wt),
                    0.0]
        return [p.mean_current, 0.0, 0.0]

    def outputs(self, inputs=None) -> Dict[str, float]:
        return dict(zip(self.OUTPUTS, self.output_list(inputs)))

    def synthesized_variance(self) -> float:
        """sum a_i^2 / 2: the long-record variance of the synthesized velocity [m2/s2]."""
        if self.omega is None:
            self._draw()
        p = self.p
        if p.mode == MODE_PM:
            return float(0.5 * self.amp_u @ self.amp_u)
        if p.mode == MODE_SINE:
            return 0.5 * p.sine_amplitude ** 2
        return 0.0

    def derived(self) -> Dict[str, float]:
        p = self.p
        if p.mode == MODE_PM:
            U, z = p.wind_speed, p.depth
            var = velocity_variance(U, z)
            band = velocity_variance(U, z, p.omega_min, p.omega_max)
            return {
                "current_std": math.sqrt(var),
                "current_acceleration_std": math.sqrt(acceleration_variance(U, z, p.omega_min, p.omega_max)),
                "band_energy_fraction": band / var if var > 0.0 else 1.0,
                "peak_omega": pm_peak(U),
                "velocity_peak_omega": velocity_peak(U, z),
                "significant_wave_height": significant_wave_height(U),
            }
        sine = p.mode == MODE_SINE
        A, w = abs(p.sine_amplitude), p.sine_omega
        return {
            "current_std": A / math.sqrt(2.0) if sine else 0.0,
            "current_acceleration_std": A * w / math.sqrt(2.0) if sine else 0.0,
            "band_energy_fraction": 1.0,
            "peak_omega": w if sine else 0.0,
            "velocity_peak_omega": w if sine else 0.0,
            "significant_wave_height": 0.0,
        }

    def get_state(self) -> Dict:
        if self.omega is None:
            self._draw()
        return {
            "t": self.t,
            "seed": int(self.p.seed),
            "omega": self.omega.tolist(),
            "phase": self.phase.tolist(),
            "amp_u": self.amp_u.tolist(),
            "amp_eta": self.amp_eta.tolist(),
        }

    def set_state(self, state: Dict):
        arrays = [np.asarray(state[k], dtype=float) for k in ("omega", "phase", "amp_u", "amp_eta")]
        if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1:
            raise ValueError("ocean state: component arrays of unequal length")
        self.t = float(state["t"])
        self.omega, self.phase, self.amp_u, self.amp_eta = arrays
        self._taylor = None


__all__ = [
    "G", "ALPHA", "BETA", "MODE_PM", "MODE_CONSTANT", "MODE_SINE",
    "pm_constants", "pm_spectrum", "velocity_spectrum", "pm_peak", "pm_energy_fraction", "pm_cutoff",
    "pm_elevation_variance", "significant_wave_height", "wind_speed_for_peak",
    "velocity_variance_surface", "velocity_energy_fraction_surface", "velocity_peak",
    "velocity_variance", "acceleration_variance", "velocity_energy_fraction", "velocity_cutoff",
    "band_for_fraction", "synthesize_components", "random_phase_sum", "OceanParams", "OceanModel",
]
