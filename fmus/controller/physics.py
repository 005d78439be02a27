"""Position controller with a fluid-velocity observer (Krieg & Mohseni 2010, Sec. VI-B, VII) -- numpy only.

law 0: PD, D(s) = K (1 + T_D s/(1 + T_f s)) on x~ = x_d - x (eq. 16), V clipped at +-V_max.
law 1: the observer law (eq. 18) as a force demand F = F_c + K_F (x~ + T_D x~'_f), inverted
through the steady map T = C_v (K_MC V)|K_MC V| (eq. 1).  The observer (eqs. 17, 20) in a proper
form: v^, a^ from F(s) = w_v^2/(s + w_v)^2, the same F on the thrust, the quadratic (or the
paper's linear) drag inverse, the low-pass tau = 1/w_c.  All filters are discretised exactly per
step (matrix exponential, first-order hold).  Derivations, the paper's inconsistencies and the
direct dependencies: fmus/controller/README.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Dict, List, Tuple

import numpy as np

from ..common.formulas import drag_constant, linear_drag, steady_thrust_coefficient

# ----------------------------------------------------------------------------- design helpers


def thrust_of_voltage(V: float, C_v: float, K_MC: float) -> float:
    """The thruster's steady map T = C_v (K_MC V)|K_MC V| (sign of V = thrust direction)."""
    f = K_MC * V
    return C_v * f * abs(f)


def voltage_for_force(F: float, C_v: float, K_MC: float, V_max: float) -> float:
    """Inverse steady map V = sign(F) sqrt(|F|/C_v)/K_MC, clipped to [-V_max, V_max]."""
    V = math.copysign(math.sqrt(abs(F) / C_v) / K_MC, F)
    return min(V_max, max(-V_max, V))


def equivalent_force_gain(K: float, C_v: float, K_MC: float, C_d: float, trim_velocity: float) -> float:
    """Force gain [N/m] with the PD law's small-signal loop gain at the trim: K dT/dV at T = C_d v_trim^2."""
    return K * 2.0 * K_MC * math.sqrt(C_v * C_d) * abs(trim_velocity)


def trim_velocity(K_MC: float, V_trim: float, C_v: float, C_d: float) -> float:
    """Terminal velocity at the trim voltage [m/s]: C_d v_trim^2 = C_v (K_MC V_trim)^2 (the design uses it too)."""
    return K_MC * V_trim * math.sqrt(C_v / C_d)


def lowpass_time_constant(filter_cutoff: float, paper: bool = False) -> float:
    """tau of L(s) = 1/(1 + s tau): 1/w_c (true -3 dB at w_c), or the paper's printed 0.4125/w_c."""
    return (0.4125 if paper else 1.0) / filter_cutoff


# ----------------------------------------------------------------------------- matrix exponential

_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152


def _matmul(X: List[List[float]], Y: List[List[float]]) -> List[List[float]]:
    """X Y with every entry a correctly rounded sum (math.fsum): the same bits on every CPU and Python."""
    cols = list(zip(*Y))
    return [[math.fsum([a * b for a, b in zip(row, col)]) for col in cols] for row in X]


def _lincomb(terms, n: int) -> List[List[float]]:
    """sum of c_k X_k (lists of (c, X)), each entry a correctly rounded sum."""
    return [[math.fsum([c * X[i][j] for c, X in terms]) for j in range(n)] for i in range(n)]


def _solve(P: List[List[float]], Q: List[List[float]]) -> List[List[float]]:
    """P^-1 Q by Gaussian elimination with partial pivoting, in plain floats (no BLAS)."""
    n = len(P)
    a = [list(P[i]) + list(Q[i]) for i in range(n)]
    for c in range(n):
        piv = max(range(c, n), key=lambda r: abs(a[r][c]))
        if a[piv][c] == 0.0:
            raise np.linalg.LinAlgError("singular matrix in expm")
        a[c], a[piv] = a[piv], a[c]
        for r in range(c + 1, n):
            f = a[r][c] / a[c][c]
            if f != 0.0:
                ar, ac = a[r], a[c]
                for j in range(c, len(ar)):
                    ar[j] -= f * ac[j]
    x = [[0.0] * len(Q[0]) for _ in range(n)]
    for i in range(n - 1, -1, -1):
        for j in range(len(Q[0])):
            acc = math.fsum([a[i][n + j]] + [-a[i][k] * x[k][j] for k in range(i + 1, n)])
            x[i][j] = acc / a[i][i]
    return x


def expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with the [13/13] Pade approximant (Higham 2005).

    Double-precision accurate for the small, well-scaled systems used here.  In plain Python floats
    with correctly rounded sums, not BLAS: numpy's OpenBLAS picks its kernel per CPU, and the last
    bits of a matrix product would then differ between machines (the controller's constant
    matrices come from here and its observer loop carries any difference forward).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    norm = max(math.fsum([abs(float(x)) for x in A[:, j]]) for j in range(n)) if n else 0.0
    if norm == 0.0:
        return np.eye(n)
    s = max(0, int(math.ceil(math.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    X = [[float(x) / (2.0 ** s) for x in row] for row in A.tolist()]
    b = _PADE13
    ident = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    X2 = _matmul(X, X)
    X4 = _matmul(X2, X2)
    X6 = _matmul(X4, X2)
    U = _matmul(X, _lincomb([(1.0, _matmul(X6, _lincomb([(b[13], X6), (b[11], X4), (b[9], X2)], n))),
                             (b[7], X6), (b[5], X4), (b[3], X2), (b[1], ident)], n))
    V = _lincomb([(1.0, _matmul(X6, _lincomb([(b[12], X6), (b[10], X4), (b[8], X2)], n))),
                  (b[6], X6), (b[4], X4), (b[2], X2), (b[0], ident)], n)
    R = _solve(_lincomb([(1.0, V), (-1.0, U)], n), _lincomb([(1.0, V), (1.0, U)], n))
    for _ in range(s):
        R = _matmul(R, R)
    return np.array(R, dtype=float)


def foh_discretization(A: np.ndarray, B: np.ndarray, h: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact step of xi' = A xi + B u with u linear from u0 (at t) to u1 (at t+h).

    Returns (Phi, G0, G1) with xi(t+h) = Phi xi(t) + G0 u0 + G1 u1.  A constant input (u0 = u1) is the
    zero-order hold.  From the exponential of [[A h, B h, 0], [0, 0, I], [0, 0, 0]].
    """
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * h
    M[:n, n:n + m] = B * h
    M[n:n + m, n + m:] = np.eye(m)
    E = expm(M)
    Phi = E[:n, :n]
    Ga = E[:n, n:n + m]  # response to u0 held
    Gb = E[:n, n + m:]  # response to the ramp (u1 - u0) s/h
    return Phi, Ga - Gb, Gb


def lowpass_foh(h: float, tau: float) -> Tuple[float, float, float]:
    """(a, b0, b1): exact step y1 = a y0 + b0 u0 + b1 u1 of tau y' = u - y with u linear over [0, h]."""
    x = h / tau
    a = math.exp(-x)
    one_minus_a = -math.expm1(-x)
    # c = 1 - (1 - a)/x = x/2 - x^2/6 + x^3/24 - ...  (series where the difference cancels)
    if x < 1e-3:
        c = x / 2.0 - x * x / 6.0 + x ** 3 / 24.0 - x ** 4 / 120.0
    else:
        c = 1.0 - one_minus_a / x
    return a, one_minus_a - c, c


def _linear_step(Phi: np.ndarray, G0: np.ndarray, G1: np.ndarray):
    """xi(t+h) = Phi xi + G0 u0 + G1 u1 as generated scalar code (only the nonzero terms).

    u = (position, setpoint, thrust); the thrust is held, so its two columns are one.  Returns
    ``f(xi, x0, s0, T, x1, s1) -> list``: a few µs instead of numpy's per-call set-up.
    """
    n = Phi.shape[0]
    rows = []
    for i in range(n):
        terms = [(float(Phi[i, j]), f"z{j}") for j in range(n)]
        terms += [(float(G0[i, 0]), "x0"), (float(G0[i, 1]), "s0"), (float(G0[i, 2] + G1[i, 2]), "T"),
                  (float(G1[i, 0]), "x1"), (float(G1[i, 1]), "s1")]
        expr = " + ".join(f"{c!r} * {v}" for c, v in terms if c != 0.0)
        rows.append(expr or "0.0")
    src = (f"def _step(xi, x0, s0, T, x1, s1):\n    {', '.join(f'z{j}' for j in range(n))}, = xi\n"
           f"    return [{', '.join(rows)}]\n")
    env: Dict[str, object] = {}
    exec(compile(src, "<controller linear step>", "exec"), env)  # noqa: S102 - our own generated code
    return env["_step"]


# ----------------------------------------------------------------------------- parameters

_DEF_RHO = 1000.0
_DEF_NOZZLE = 0.015
_DEF_LD = 5.0
_DEF_KMC = 4.0
_DEF_D = 0.15
_DEF_SIGMA = 4.0
_DEF_CD = 1.2
_DEF_VMAX = 6.0
# The unit's stand-alone defaults are the system design's (vrtcosim.design): the docking regime,
# A* = 0.5, so the maneuver amplitude is A = A* d = 0.075 m and the paper's K = 4 (per unit of
# normalised error) is K/A = 53.3 V/m; the trim point is V_trim = V_max/2 with the velocity-drag
# relation C_d v_trim^2 = C_v (K_MC V_trim)^2.
_DEF_AMPLITUDE = 0.5 * _DEF_D
_DEF_K = 4.0 / _DEF_AMPLITUDE
_DEF_VTRIM = trim_velocity(_DEF_KMC, 0.5 * _DEF_VMAX, steady_thrust_coefficient(_DEF_RHO, _DEF_NOZZLE, _DEF_LD),
                           drag_constant(_DEF_RHO, _DEF_D, _DEF_SIGMA, _DEF_CD))
DEFAULT_K_FORCE = equivalent_force_gain(
    _DEF_K, steady_thrust_coefficient(_DEF_RHO, _DEF_NOZZLE, _DEF_LD), _DEF_KMC,
    drag_constant(_DEF_RHO, _DEF_D, _DEF_SIGMA, _DEF_CD), _DEF_VTRIM)


@dataclass
class ControllerParams:
    law: int = 0  # 0 = PD (eq. 16), 1 = observer law (eq. 18)
    K: float = _DEF_K  # V/m, PD gain (the paper's 4 in its unit-amplitude scaled space; K/A physically)
    T_D: float = 0.75  # s, derivative time
    derivative_filter: float = 0.05  # s, T_f of the filtered derivative
    K_force: float = DEFAULT_K_FORCE  # N/m, force gain of the observer law
    rho: float = _DEF_RHO  # kg/m3
    nozzle_diameter: float = _DEF_NOZZLE  # m, thruster nozzle D
    stroke_ratio: float = _DEF_LD  # 1, L/D
    K_MC: float = _DEF_KMC  # Hz/V
    V_max: float = _DEF_VMAX  # V
    mass: float = _DEF_RHO * math.pi * _DEF_D ** 3  # kg, incl. added mass (rho pi d^3, Sec. V-B)
    diameter: float = _DEF_D  # m
    aspect_ratio: float = _DEF_SIGMA  # 1
    drag_coefficient: float = _DEF_CD  # 1
    filter_cutoff: float = 8.0  # rad/s, w_c of the low-pass L (eq. 20)
    paper_time_constant: bool = False  # tau = 0.4125/w_c as printed instead of 1/w_c
    velocity_filter_bandwidth: float = 40.0  # rad/s, w_v of the state-variable filter F
    observer_form: int = 0  # 0 = quadratic-drag inverse, 1 = paper's linear form with C2
    trim_velocity: float = _DEF_VTRIM  # m/s, for C2
    linearization: int = 0  # 0 = secant C2 = C_d v_trim (eq. 10/15), 1 = tangent 2 C_d v_trim
    initial_current_estimate: float = 0.0  # m/s
    use_reference: bool = False  # x_d = ref_amplitude sin(ref_omega t) + ref_offset (eq. 11)
    ref_amplitude: float = _DEF_AMPLITUDE  # m (A* = 0.5 for d = 0.15 m, the docking regime)
    ref_omega: float = 0.5  # rad/s
    ref_offset: float = 0.0  # m
    thruster_pairs: int = 1  # identical pairs driven by the one voltage: the steady map is N C_v
    zero_current_estimate: bool = False  # hold u^ = 0: law 1 is then the force-command PD (no compensation)


_INT_FIELDS = {"law", "observer_form", "linearization", "thruster_pairs"}
_BOOL_FIELDS = {"paper_time_constant", "use_reference", "zero_current_estimate"}

# state vector layout
_P, _Q, _R, _RD, _W, _S1, _S2, _UF = range(8)
_NS = 8


class ControllerModel:
    """State: filtered position p, velocity q = v^, filtered thrust r and r', derivative-filter state w,
    reference oscillator (sin, cos), low-passed current estimate u^; plus the previous input samples."""

    def __init__(self, params: ControllerParams):
        self.p = params
        self._ready = False
        self._cache: Dict[float, tuple] = {}
        self.xi = [0.0] * _NS
        self.x_prev = 0.0
        self.sp_prev = 0.0
        self.t = 0.0
        self.started = False

    @classmethod
    def from_dict(cls, d) -> "ControllerModel":
        kw = {}
        for f in fields(ControllerParams):
            if f.name not in d:
                continue
            v = d[f.name]
            if f.name in _INT_FIELDS:
                kw[f.name] = int(v)
            elif f.name in _BOOL_FIELDS:
                kw[f.name] = bool(v)
            else:
                kw[f.name] = float(v)
        return cls(ControllerParams(**kw))

    # ------------------------------------------------------------------ parameters
    def validate(self):
        p = self.p
        for name in ("mass", "rho", "diameter", "aspect_ratio", "drag_coefficient", "nozzle_diameter",
                     "stroke_ratio", "K_MC", "V_max", "derivative_filter", "filter_cutoff",
                     "velocity_filter_bandwidth", "trim_velocity"):
            val = getattr(p, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"'{name}' = {val!r} must be > 0")
        for name in ("K", "T_D", "K_force", "ref_omega"):
            val = getattr(p, name)
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"'{name}' = {val!r} must be >= 0")
        for name in ("initial_current_estimate", "ref_amplitude", "ref_offset"):
            if not math.isfinite(getattr(p, name)):
                raise ValueError(f"'{name}' = {getattr(p, name)!r} must be finite")
        for name in ("law", "observer_form", "linearization"):
            if getattr(p, name) not in (0, 1):
                raise ValueError(f"'{name}' = {getattr(p, name)!r} must be 0 or 1")
        if not 1 <= p.thruster_pairs <= 64:
            raise ValueError(f"'thruster_pairs' = {p.thruster_pairs!r} must be in [1, 64]")
        self._derive()

    def _derive(self):
        p = self.p
        # the vehicle's steady map: N identical pairs on one voltage give N C_v (K_MC V)|K_MC V|
        self.C_v = p.thruster_pairs * steady_thrust_coefficient(p.rho, p.nozzle_diameter, p.stroke_ratio)
        self.C_d = drag_constant(p.rho, p.diameter, p.aspect_ratio, p.drag_coefficient)
        self.C2 = linear_drag(self.C_d, p.trim_velocity, p.linearization)
        self.tau = lowpass_time_constant(p.filter_cutoff, p.paper_time_constant)
        self.T_max = thrust_of_voltage(p.V_max, self.C_v, p.K_MC)
        self.A, self.B = self._system()
        self._cache.clear()
        self._ready = True

    def _ensure(self):
        if not self._ready:
            self.validate()

    def _system(self) -> Tuple[np.ndarray, np.ndarray]:
        """xi' = A xi + B u, u = (position, setpoint, thrust)."""
        p = self.p
        wv = p.velocity_filter_bandwidth
        A = np.zeros((_NS, _NS))
        B = np.zeros((_NS, 3))
        # F(s) = wv^2/(s + wv)^2 on the position: p'' = wv^2 (x - p) - 2 wv p'
        A[_P, _Q] = 1.0
        A[_Q, _P] = -wv * wv
        A[_Q, _Q] = -2.0 * wv
        B[_Q, 0] = wv * wv
        # the same F on the thrust
        A[_R, _RD] = 1.0
        A[_RD, _R] = -wv * wv
        A[_RD, _RD] = -2.0 * wv
        B[_RD, 2] = wv * wv
        # derivative filter  T_f w' = e - w,  e = setpoint (+ A_r sin) - x
        Tf = p.derivative_filter
        A[_W, _W] = -1.0 / Tf
        B[_W, 1] = 1.0 / Tf
        B[_W, 0] = -1.0 / Tf
        if p.use_reference:
            A[_W, _S1] = p.ref_amplitude / Tf
            A[_S1, _S2] = p.ref_omega
            A[_S2, _S1] = -p.ref_omega
        if p.observer_form == 1:
            # tau u' = u_raw - u,  u_raw = q + (M a - r)/C2,  a = wv^2 (x - p) - 2 wv q
            c = 1.0 / self.C2
            M = p.mass
            it = 1.0 / self.tau
            A[_UF, _P] = -M * wv * wv * c * it
            A[_UF, _Q] = (1.0 - 2.0 * M * wv * c) * it
            A[_UF, _R] = -c * it
            A[_UF, _UF] = -it
            B[_UF, 0] = M * wv * wv * c * it
        return A, B

    def _disc(self, h: float):
        d = self._cache.get(h)
        if d is None:
            if len(self._cache) > 64:  # a variable-step master: do not grow without bound
                self._cache.clear()
            with np.errstate(all="ignore"):
                Phi, G0, G1 = foh_discretization(self.A, self.B, h)
            d = (_linear_step(Phi, G0, G1), lowpass_foh(h, self.tau))
            self._cache[h] = d
        return d

    # ------------------------------------------------------------------ signals
    def reference_at(self, t: float, setpoint: float) -> float:
        p = self.p
        if p.use_reference:
            return p.ref_amplitude * math.sin(p.ref_omega * t) + p.ref_offset
        return setpoint

    def _sp_channel(self, inputs) -> float:
        """The setpoint input of the linear system (the reference's oscillator part is a state)."""
        return self.p.ref_offset if self.p.use_reference else float(inputs["position_setpoint"])

    def _accel(self, xi, x: float) -> float:
        wv = self.p.velocity_filter_bandwidth
        return wv * wv * (x - xi[_P]) - 2.0 * wv * xi[_Q]

    def raw_estimate(self, v_hat: float, a_hat: float, T_hat: float) -> float:
        """u^_raw from the velocity, acceleration and thrust estimates (before the low-pass)."""
        D = T_hat - self.p.mass * a_hat  # drag estimate C_d v_r|v_r|
        if self.p.observer_form == 1:
            return v_hat - D / self.C2
        return v_hat - math.copysign(math.sqrt(abs(D) / self.C_d), D)

    def compensation(self, v_hat: float, u_hat: float) -> float:
        """Current-compensation force F_c of eq. 18 (our sign convention)."""
        if self.p.observer_form == 1:
            return -self.C2 * u_hat
        vr = v_hat - u_hat
        return self.C_d * (vr * abs(vr) - v_hat * abs(v_hat))

    # ------------------------------------------------------------------ protocol
    def _init_states(self, t0: float, inputs):
        p = self.p
        x = float(inputs["position"])
        sp = self._sp_channel(inputs)
        xi = [0.0] * _NS
        xi[_P] = x
        xi[_R] = float(inputs["thrust"])
        xi[_W] = self.reference_at(t0, float(inputs["position_setpoint"])) - x
        if p.use_reference:
            xi[_S1] = math.sin(p.ref_omega * t0)
            xi[_S2] = math.cos(p.ref_omega * t0)
        xi[_UF] = p.initial_current_estimate
        self.xi = xi
        self.x_prev = x
        self.sp_prev = sp
        self.t = float(t0)

    def initialize(self, t0: float, inputs):
        self._ensure()
        self._init_states(t0, inputs)
        self.started = False

    def step(self, t: float, h: float, inputs):
        self._ensure()
        p = self.p
        x1 = float(inputs["position"])
        T1 = float(inputs["thrust"])
        sp1 = self._sp_channel(inputs)
        lin, (a, b0, b1) = self._disc(h)
        xi = self.xi
        if p.use_reference:  # exact phase at the step's start (no drift of the oscillator)
            xi = list(xi)
            xi[_S1] = math.sin(p.ref_omega * t)
            xi[_S2] = math.cos(p.ref_omega * t)
        new = lin(xi, self.x_prev, self.sp_prev, T1, x1, sp1)
        if p.observer_form == 0:
            raw0 = self.raw_estimate(xi[_Q], self._accel(xi, self.x_prev), xi[_R])
            raw1 = self.raw_estimate(new[_Q], self._accel(new, x1), new[_R])
            new[_UF] = a * xi[_UF] + b0 * raw0 + b1 * raw1
        self.xi = new
        self.x_prev = x1
        self.sp_prev = sp1
        self.t = t + h
        self.started = True

    OUTPUTS = ("voltage", "current_estimate", "position_error", "force_demand", "velocity_estimate",
               "acceleration_estimate", "reference", "current_compensation", "raw_current_estimate")
    NUMPY_FREE = True  # the step is scalar code (numpy only once per step size, quieted there)

    def output_list(self, inputs) -> list:
        """The outputs in OUTPUTS order (the runner's fast path)."""
        self._ensure()
        p = self.p
        if not self.started:  # at rest consistent with the inputs as they are now (no kick at t0)
            self._init_states(self.t, inputs)
        xi = self.xi
        x = float(inputs["position"])
        x_d = self.reference_at(self.t, float(inputs["position_setpoint"]))
        e = x_d - x
        de = (e - xi[_W]) / p.derivative_filter  # filtered derivative of the error
        pd = e + p.T_D * de
        v_hat = float(xi[_Q])
        a_hat = self._accel(xi, x)
        u_hat = 0.0 if p.zero_current_estimate else float(xi[_UF])
        F_c = self.compensation(v_hat, u_hat)
        if p.law == 0:
            V_pd = p.K * pd
            V = min(p.V_max, max(-p.V_max, V_pd))
            # the demand before saturation, bounded so that a reporting output cannot overflow
            # (and end the run) when the unclipped PD value is astronomically large
            V_dem = min(1e6 * p.V_max, max(-1e6 * p.V_max, V_pd))
            force = thrust_of_voltage(V_dem, self.C_v, p.K_MC)
        else:
            force = F_c + p.K_force * pd
            V = voltage_for_force(force, self.C_v, p.K_MC, p.V_max)
        return [float(V), u_hat, e, force, v_hat, a_hat, x_d, F_c, self.raw_estimate(v_hat, a_hat, float(xi[_R]))]

    def outputs(self, inputs) -> Dict[str, float]:
        return dict(zip(self.OUTPUTS, self.output_list(inputs)))

    def derived(self) -> Dict[str, float]:
        self._ensure()
        p = self.p
        return {
            "C_v": self.C_v,
            "drag_constant": self.C_d,
            "C2": self.C2,
            "filter_time_constant": self.tau,
            "max_thrust": self.T_max,
            "K_force_equivalent": equivalent_force_gain(p.K, self.C_v, p.K_MC, self.C_d, p.trim_velocity),
        }

    def get_state(self) -> Dict[str, object]:
        return {"xi": [float(v) for v in self.xi], "x_prev": self.x_prev, "sp_prev": self.sp_prev,
                "t": self.t, "started": self.started}

    def set_state(self, state):
        self._ensure()
        xi = [float(v) for v in state["xi"]]
        if len(xi) != _NS:
            raise ValueError(f"controller state: 'xi' has {len(xi)} entries, expected {_NS}")
        self.xi = xi
        self.x_prev = float(state["x_prev"])
        self.sp_prev = float(state["sp_prev"])
        self.t = float(state["t"])
        self.started = bool(state["started"])


__all__ = ["ControllerParams", "ControllerModel", "DEFAULT_K_FORCE", "expm", "foh_discretization",
           "lowpass_foh", "steady_thrust_coefficient", "drag_constant", "thrust_of_voltage",
           "voltage_for_force", "linear_drag", "equivalent_force_gain", "trim_velocity", "lowpass_time_constant"]
