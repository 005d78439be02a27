"""1-DOF drag vehicle (Krieg & Mohseni 2010, Sec. V, eq. 9) -- pure math.

    M x'' = T - C_d v_r |v_r| (+ C_m rho V a_c, option),   v_r = x' - u_c,   C_d = 1/2 rho sigma d^2 C_D

u_c is the water velocity (inertial frame, +x), not the paper's u_fluid = -u_c.  With the inputs
held over a step, v_r obeys an autonomous Riccati equation: :func:`drag_step` solves it and its
integral exactly for any step size.  Derivation and the sign convention: fmus/vehicle/README.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Tuple

from ..common.formulas import drag_constant


def drag_step(v0: float, g: float, k: float, h: float) -> Tuple[float, float]:
    """Exact solution of v' = g - k v|v| over a time h.

    Returns (v(h), integral of v over [0, h]).  g = F/M [m/s2], k = C_d/M [1/m].

    With v_t = sqrt(g/k), w = sqrt(g k), d = w h and c = v0/v_t, the addition
    theorems turn the textbook solutions (v_t tanh(w t + atanh c),
    v_t coth(w t + acoth c), v_t tan(w t + atan c)) into forms that stay
    accurate for any force, down to a force so small that v_t underflows,
    and for any step (no overflow of cosh/sinh for large w h):

    * with the force (v0 >= 0):   v = (v0 + v_t tanh d) / (1 + c tanh d),
      x = log(cosh d + c sinh d) / k         (covers both v0 < v_t and v0 > v_t)
    * against it (v0 < 0), until the vehicle stops at d0 = atan(-c):
      v = (v0 + v_t tan d) / (1 - c tan d),  x = -log(cos d - c sin d) / k
    * coasting (g = 0):           v = v0/(1 + k v0 h),  x = log(1 + k v0 h)/k
    """
    if h <= 0.0:
        return v0, 0.0
    if k == 0.0:
        return v0 + g * h, v0 * h + 0.5 * g * h * h
    if g < 0.0 or (g == 0.0 and v0 < 0.0):  # mirror: solve for -v
        v, d = drag_step(-v0, -g, k, h)
        return -v, -d
    vt = math.sqrt(g / k) if g > 0.0 else 0.0  # terminal velocity
    w = math.sqrt(g * k) if g > 0.0 else 0.0  # rate [1/s]
    if vt == 0.0 or w == 0.0:  # no force, or one so small that it underflows: coast
        if v0 < 0.0:
            v, d = drag_step(-v0, 0.0, k, h)
            return -v, -d
        kv = k * v0
        return v0 / (1.0 + kv * h), math.log1p(kv * h) / k
    dist = 0.0
    if v0 < 0.0:
        # moving against the force: v' = g + k v^2; stops after t0 = atan(|v0|/vt)/w
        c = v0 / vt
        t0 = math.atan(-c) / w
        if h < t0:
            d = w * h
            sd, td = math.sin(d), math.tan(d)
            v = (v0 + vt * td) / (1.0 - c * td)
            return v, -math.log1p(-2.0 * math.sin(0.5 * d) ** 2 - c * sd) / k
        dist = -math.log(math.hypot(1.0, c)) / k  # integral from 0 to t0 (negative)
        h -= t0
        v0 = 0.0
    c = v0 / vt
    d = w * h
    td = math.tanh(d)
    v = (v0 + vt * td) / (1.0 + c * td)
    if d < 20.0:
        x = math.log1p(2.0 * math.sinh(0.5 * d) ** 2 + c * math.sinh(d)) / k
    else:  # cosh d + c sinh d = e^d ((1 + c) + (1 - c) e^(-2d)) / 2
        x = (d + math.log(0.5 * (1.0 + c) + 0.5 * (1.0 - c) * math.exp(-2.0 * d))) / k
    return v, dist + x


@dataclass
class VehicleParams:
    mass: float = 1000.0 * math.pi * 0.15 ** 3  # kg, rho*pi*d^3 (Sec. V-B) = 10.603 kg, the displaced water for sigma = 4
    rho: float = 1000.0  # kg/m3
    diameter: float = 0.15  # m
    aspect_ratio: float = 4.0  # 1, sigma = length / diameter
    drag_coefficient: float = 1.2  # 1, C_D of a cylinder in sub-critical cross flow
    x0: float = 0.0  # m
    v0: float = 0.0  # m/s
    inertia_coefficient: float = 0.0  # 1, C_m of the current's inertia force (0 = eq. 9 as printed)


class VehicleModel:
    """State: position x [m], velocity v [m/s] (inertial)."""

    def __init__(self, params: VehicleParams):
        self.p = params
        self.x = params.x0
        self.v = params.v0
        self._k = None

    @classmethod
    def from_dict(cls, d: Dict[str, float]) -> "VehicleModel":
        return cls(VehicleParams(**{k: float(v) for k, v in d.items() if k in VehicleParams.__dataclass_fields__}))

    @property
    def C_d(self) -> float:
        p = self.p
        return drag_constant(p.rho, p.diameter, p.aspect_ratio, p.drag_coefficient)

    def validate(self):
        p = self.p
        for name in ("mass", "rho", "diameter", "aspect_ratio"):
            val = getattr(p, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"'{name}' = {val!r} must be > 0")
        for name in ("drag_coefficient", "inertia_coefficient"):
            val = getattr(p, name)
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"'{name}' = {val!r} must be >= 0")
        for name in ("x0", "v0"):
            if not math.isfinite(getattr(p, name)):
                raise ValueError(f"'{name}' must be finite")

    def initialize(self, t0: float, inputs: Dict[str, float]):
        self.x = self.p.x0
        self.v = self.p.v0
        self._prepare()

    @property
    def displaced_volume(self) -> float:
        p = self.p
        return math.pi * p.diameter ** 2 / 4.0 * p.aspect_ratio * p.diameter

    def _prepare(self):
        """Constants of the hot path (from the parameters, once)."""
        p = self.p
        self._Cd = self.C_d
        self._k = self._Cd / p.mass
        self._M = p.mass
        self._inertia = p.inertia_coefficient * p.rho * self.displaced_volume if p.inertia_coefficient else 0.0

    def _force(self, inputs: Dict[str, float]) -> float:
        """Thrust plus the current's inertia force (zero unless inertia_coefficient > 0)."""
        F = float(inputs["thrust"])
        if self.p.inertia_coefficient:
            F += self._inertia * float(inputs.get("current_acceleration", 0.0))
        return F

    def step(self, t: float, h: float, inputs: Dict[str, float]):
        if self._k is None:
            self._prepare()
        uc = float(inputs["current_velocity"])
        vr, dist_r = drag_step(self.v - uc, self._force(inputs) / self._M, self._k, h)
        self.x += dist_r + uc * h
        self.v = vr + uc

    OUTPUTS = ("position", "velocity", "acceleration", "relative_velocity", "drag_force")
    NUMPY_FREE = True  # pure `math`: the runner need not quiet numpy

    def output_list(self, inputs: Dict[str, float]) -> list:
        """The outputs in OUTPUTS order (the runner's fast path)."""
        if self._k is None:
            self._prepare()
        T = self._force(inputs)
        vr = self.v - float(inputs["current_velocity"])
        drag = -self._Cd * vr * abs(vr)
        return [self.x, self.v, (T + drag) / self._M, vr, drag]

    def outputs(self, inputs: Dict[str, float]) -> Dict[str, float]:
        return dict(zip(self.OUTPUTS, self.output_list(inputs)))

    def derived(self) -> Dict[str, float]:
        return {"drag_constant": self.C_d, "displaced_volume": self.displaced_volume}

    def get_state(self) -> Dict[str, float]:
        return {"x": self.x, "v": self.v}

    def set_state(self, state: Dict[str, float]):
        self.x = float(state["x"])
        self.v = float(state["v"])

    def terminal_velocity(self, thrust: float) -> float:
        """sqrt(|T|/C_d) with the sign of T (still water)."""
        return math.copysign(math.sqrt(abs(thrust) / self.C_d), thrust) if self.C_d > 0 else math.inf


__all__ = ["VehicleParams", "VehicleModel", "drag_step", "drag_constant"]
