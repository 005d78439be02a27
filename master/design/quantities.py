"""One physical design, defined once: the quantities, their derived values and their checks.

More: docs/internals.md, section ``vrtcosim.design.quantities``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple

from vrtcosim.design.checks import check_design
from vrtcosim.design.errors import DesignError, DesignWarning
from vrtcosim.design.parsing import coerce
from vrtcosim.ssp import read_ssv, write_ssv
from vrtcosim.system import System, suggest
from vrtcosim_fmus.common.formulas import drag_constant, steady_thrust_coefficient
from vrtcosim_fmus.controller.physics import equivalent_force_gain, trim_velocity
from vrtcosim_fmus.ocean import physics as op

G = 9.81  # m/s2 (the ocean unit's value)


def _q(default, unit: str, description: str, group: str):
    return field(default=default, metadata={"unit": unit, "description": description, "group": group})



#: a sanity bound on --thruster-pairs (each pair is one more FMU instance)
MAX_THRUSTER_PAIRS = 64


@dataclass
class Design:
    """Every physical quantity of the system, each defined once (SI units)."""

    # ------------------------------------------------------------------ water
    rho: float = _q(1000.0, "kg/m3", "water density", "water")
    kinematic_viscosity: float = _q(1.0e-6, "m2/s", "water kinematic viscosity (Reynolds-number check only)",
                                    "water")
    # ------------------------------------------------------------------ thruster (Sec. II-IV)
    nozzle_diameter: float = _q(0.015, "m", "thruster nozzle diameter D", "thruster")
    stroke_ratio: float = _q(5.0, "1", "stroke ratio L/D (paper: about 5, the largest without pinch-off)",
                             "thruster")
    tau_star: float = _q(0.38, "1", "normalised lag time constant tau* (tau = tau*/f, Fig. 8)", "thruster")
    eta: float = _q(4.0, "1", "pulsation peak-to-mean ratio eta (slug waveform) / amplitude ratio (eq. 5)",
                    "thruster")
    K_MC: float = _q(4.0, "Hz/V", "motor-controller gain K_MC (frequency per volt, Sec. IV-B)", "thruster")
    V_max: float = _q(6.0, "V", "voltage limit V_max (largest voltage within the slug model)", "thruster")
    pulsation: bool = _q(True, "", "include the thrust pulsation (eq. 4-5); false: mean thrust only",
                         "thruster")
    waveform: int = _q(0, "", "pulsation waveform: 0 = non-negative slug waveform, 1 = eq. 5 as printed",
                       "thruster")
    # ------------------------------------------------------------------ vehicle (Sec. V)
    diameter: float = _q(0.15, "m", "vehicle (cylinder) diameter d", "vehicle")
    aspect_ratio: float = _q(4.0, "1", "cylinder length / diameter sigma", "vehicle")
    drag_coefficient: float = _q(1.2, "1", "cross-flow drag coefficient C_D (sub-critical cylinder)", "vehicle")
    mass: Optional[float] = _q(None, "kg", "vehicle mass M including added mass; default rho pi d^3 "
                               "(Sec. V-B) plus added_mass_coefficient times the displaced mass", "vehicle")
    added_mass_coefficient: float = _q(0.0, "1", "added mass / displaced mass used for the default mass "
                                       "(paper: 0; potential-flow cross-flow cylinder: 1)", "vehicle")
    inertia_coefficient: float = _q(0.0, "1", "C_m of the accelerating current's inertia force C_m rho V a_c "
                                    "(Morison; 0 = eq. 9 as printed, 2 = cylinder in potential flow)", "vehicle")
    thruster_pairs: int = _q(1, "", "identical thruster pairs on the vehicle, all driven by the controller's "
                             "voltage; the vehicle gets the sum of their thrusts (units thruster, thruster2, ...)",
                             "vehicle")
    x0: float = _q(0.0, "m", "initial position", "vehicle")
    v0: float = _q(0.0, "m/s", "initial velocity (inertial)", "vehicle")
    # ------------------------------------------------------------------ controller (Sec. VI-B, VII)
    law: int = _q(0, "", "control law: 0 = PD (eq. 16), 1 = observer law (eq. 18)", "controller")
    maneuver_scale: float = _q(0.5, "1", "maneuver scale factor A* = A/d of the design regime "
                               "(Docking 0.5, Transition 1, Cruising 3; Sec. V-A)", "controller")
    K_paper: float = _q(4.0, "V", "the paper's PD gain K = 4 in its unit-amplitude scaled space (Sec. VI-B)",
                        "controller")
    K: Optional[float] = _q(None, "V/m", "PD gain; default K_paper / A with A = A* d", "controller")
    T_D: float = _q(0.75, "s", "derivative time T_D of D(s) = K (1 + T_D s) (paper: 0.75)", "controller")
    derivative_filter: float = _q(0.05, "s", "time constant T_f of the filtered derivative", "controller")
    K_force: Optional[float] = _q(None, "N/m", "force gain of the observer law; default: the PD gain's "
                                  "small-signal equivalent K dT/dV at the trim", "controller")
    filter_cutoff: float = _q(8.0, "rad/s", "observer low-pass cutoff w_c (eq. 20; paper: 8)", "controller")
    paper_time_constant: bool = _q(False, "", "use the printed tau = 0.4125/w_c instead of 1/w_c",
                                   "controller")
    velocity_filter_bandwidth: float = _q(40.0, "rad/s", "bandwidth of the observer's velocity/acceleration "
                                          "filter", "controller")
    observer_form: int = _q(0, "", "observer: 0 = quadratic-drag inverse, 1 = paper's linear form (C2)",
                            "controller")
    linearization: int = _q(0, "", "C2 of the linear form: 0 = secant C_d v_trim (eq. 10/15), "
                            "1 = tangent 2 C_d v_trim", "controller")
    trim_voltage: Optional[float] = _q(None, "V", "trim voltage V_trim of eq. 15; default V_max/2 "
                                       "('in the middle of the range')", "controller")
    trim_velocity: Optional[float] = _q(None, "m/s", "trim velocity of the drag linearisation; default the "
                                        "terminal velocity at V_trim, K_MC V_trim sqrt(C_v/C_d)", "controller")
    # ------------------------------------------------------------------ setpoint / reference (eq. 11)
    position_setpoint: float = _q(0.0, "m", "desired position x_d (holding station)", "setpoint")
    use_reference: bool = _q(False, "", "use the built-in reference x_d = A sin(w t) instead of the setpoint",
                             "setpoint")
    ref_amplitude: Optional[float] = _q(None, "m", "maneuver amplitude A of eq. 11; default A* d",
                                        "setpoint")
    ref_omega: float = _q(0.5, "rad/s", "maneuver frequency w of eq. 11", "setpoint")
    # ------------------------------------------------------------------ ocean (Sec. VII, eq. 19)
    mode: int = _q(0, "", "current model: 0 = Pierson-Moskowitz waves + mean, 1 = constant, 2 = single sine",
                   "ocean")
    wind_speed: float = _q(5.0, "m/s", "wind speed U at 19.5 m (Pierson-Moskowitz spectrum)", "ocean")
    depth: float = _q(5.0, "m", "vehicle depth below the mean surface", "ocean")
    mean_current: float = _q(0.0, "m/s", "steady current along +x", "ocean")
    seed: int = _q(1, "", "random seed of the wave components", "ocean")
    n_components: int = _q(200, "", "number of wave components", "ocean")
    omega_min: float = _q(0.5, "rad/s", "lower end of the synthesised band", "ocean")
    omega_max: float = _q(6.0, "rad/s", "upper end of the synthesised band", "ocean")
    sine_amplitude: float = _q(0.05, "m/s", "amplitude of the single-sine current (mode 2)", "ocean")
    sine_omega: float = _q(1.0, "rad/s", "angular frequency of the single-sine current (mode 2)", "ocean")

    # ================================================================== metadata
    @classmethod
    def names(cls) -> List[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def quantity(cls, name: str) -> dataclasses.Field:
        for f in fields(cls):
            if f.name == name:
                return f
        raise DesignError(f"unknown design quantity '{name}'{suggest(name, cls.names())}")

    @classmethod
    def unit_of(cls, name: str) -> str:
        return cls.quantity(name).metadata["unit"]

    @classmethod
    def kind_of(cls, name: str) -> type:
        """float, int or bool (the FMI type Real, Integer or Boolean)."""
        f = cls.quantity(name)
        t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        if "bool" in t:
            return bool
        if "int" in t:
            return int
        return float

    # ================================================================== building
    def replace(self, **values) -> "Design":
        """A copy with some quantities changed (values are type-checked)."""
        return self.update(values)

    def update(self, values: Mapping[str, Any]) -> "Design":
        kw = {}
        for name, value in values.items():
            kw[name] = coerce(name, value, self.kind_of(name), optional=self.quantity(name).default is None)
        d = dataclasses.replace(self, **kw)
        d.validate()
        return d

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "Design":
        return cls().update(values)

    @classmethod
    def from_ssv(cls, path) -> "Design":
        """A design from an .ssv parameter set of design quantities (unknown names are errors)."""
        values = read_ssv(path)
        bad = [n for n in values if n not in cls.names()]
        if bad:
            raise DesignError(f"{path}: '{bad[0]}' is not a design quantity{suggest(bad[0], cls.names())}")
        return cls.from_dict(values)

    def to_ssv(self, path, resolved: bool = False, name: str = "design") -> Path:
        """Write the design as an .ssv (``resolved``: defaults of optional quantities filled in)."""
        d = self.resolved() if resolved else self
        values = {n: (getattr(d, n), self.unit_of(n)) for n in self.names() if getattr(d, n) is not None}
        return write_ssv(path, values, name=name, description="vrtcosim physical design")

    @classmethod
    def from_system(cls, system: System) -> "Design":
        """The design held by a system's system-level parameters (unknown names ignored)."""
        vals = {n: v for n, (v, _u) in system.parameters.items() if n in cls.names()}
        return cls.from_dict(vals)

    # ================================================================== validation
    def validate(self) -> "Design":
        def pos(*names):
            for n in names:
                v = getattr(self, n)
                if v is None:
                    continue
                if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                    raise DesignError(f"'{n}' = {v!r} must be > 0")

        def nonneg(*names):
            for n in names:
                v = getattr(self, n)
                if v is None:
                    continue
                if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                    raise DesignError(f"'{n}' = {v!r} must be >= 0")

        def finite(*names):
            for n in names:
                v = getattr(self, n)
                if v is not None and not math.isfinite(v):
                    raise DesignError(f"'{n}' = {v!r} must be finite")

        def choice(n, allowed):
            if getattr(self, n) not in allowed:
                raise DesignError(f"'{n}' = {getattr(self, n)!r} must be one of {', '.join(map(str, allowed))}")

        pos("rho", "kinematic_viscosity", "nozzle_diameter", "stroke_ratio", "tau_star", "K_MC", "V_max",
            "diameter", "aspect_ratio", "mass", "maneuver_scale", "K_paper", "K", "derivative_filter",
            "filter_cutoff", "velocity_filter_bandwidth", "trim_voltage", "trim_velocity", "n_components",
            "omega_max", "ref_amplitude")
        nonneg("eta", "drag_coefficient", "added_mass_coefficient", "inertia_coefficient", "T_D", "K_force", "depth", "seed",
               "omega_min", "ref_omega", "sine_amplitude", "sine_omega")
        finite("x0", "v0", "position_setpoint", "mean_current")
        choice("waveform", (0, 1))
        choice("law", (0, 1))
        choice("observer_form", (0, 1))
        choice("linearization", (0, 1))
        choice("mode", (0, 1, 2))
        if self.mode == 0:
            pos("wind_speed")
        else:
            nonneg("wind_speed")
        if self.omega_min >= self.omega_max:
            raise DesignError(f"'omega_min' = {self.omega_min!r} must be < 'omega_max' = {self.omega_max!r}")
        if self.trim_voltage is not None and self.trim_voltage > self.V_max:
            raise DesignError(f"'trim_voltage' = {self.trim_voltage!r} must be <= 'V_max' = {self.V_max!r}")
        if self.waveform == 0 and self.pulsation and self.eta < 2.0:
            raise DesignError(f"'eta' = {self.eta!r} must be >= 2 for the slug waveform (expulsion fraction 2/eta)")
        if not (isinstance(self.thruster_pairs, int) and 1 <= self.thruster_pairs <= MAX_THRUSTER_PAIRS):
            raise DesignError(f"'thruster_pairs' = {self.thruster_pairs!r} must be an integer in "
                              f"[1, {MAX_THRUSTER_PAIRS}]")
        return self

    def __post_init__(self):
        self.validate()

    # ================================================================== one pair's key numbers
    @property
    def M(self) -> float:
        """Vehicle mass [kg] (the default rule applied)."""
        return self.resolved().mass

    @property
    def C_d(self) -> float:
        """Quadratic drag constant 1/2 rho sigma d^2 C_D [kg/m] (the units' formula)."""
        return float(drag_constant(self.rho, self.diameter, self.aspect_ratio, self.drag_coefficient))

    @property
    def C_v(self) -> float:
        """Steady thrust coefficient of one pair, eq. 1 [N/Hz^2]."""
        return steady_thrust_coefficient(self.rho, self.nozzle_diameter, self.stroke_ratio)

    @property
    def f_max(self) -> float:
        """Largest pulsation frequency K_MC V_max [Hz]."""
        return self.K_MC * self.V_max

    @property
    def T_max(self) -> float:
        """Largest mean thrust of one pair C_v (K_MC V_max)^2 [N]."""
        return self.C_v * self.f_max ** 2

    # ================================================================== derived values
    def displaced_mass(self) -> float:
        """rho (pi d^2/4) (sigma d): the water displaced by the cylinder [kg]."""
        return self.rho * math.pi * self.diameter ** 2 / 4.0 * self.aspect_ratio * self.diameter

    def resolved(self) -> "Design":
        """The design with every optional quantity replaced by its default rule's value."""
        # the vehicle's steady map: identical pairs add (the trim point and the force gain are the vehicle's)
        C_v = self.thruster_pairs * steady_thrust_coefficient(self.rho, self.nozzle_diameter, self.stroke_ratio)
        C_d = drag_constant(self.rho, self.diameter, self.aspect_ratio, self.drag_coefficient)
        mass = self.mass
        if mass is None:
            mass = self.rho * math.pi * self.diameter ** 3 + self.added_mass_coefficient * self.displaced_mass()
        A = self.maneuver_scale * self.diameter
        K = self.K if self.K is not None else self.K_paper / A
        V_trim = self.trim_voltage if self.trim_voltage is not None else 0.5 * self.V_max
        v_trim = self.trim_velocity
        if v_trim is None:
            v_trim = trim_velocity(self.K_MC, V_trim, C_v, C_d) if C_d > 0 else math.inf
        K_force = self.K_force
        if K_force is None:  # the PD law's small-signal gain at the trim (the controller unit's own rule)

            K_force = equivalent_force_gain(K, C_v, self.K_MC, C_d, v_trim)
        ref_amplitude = self.ref_amplitude if self.ref_amplitude is not None else A
        rules = {"mass": mass, "K": K, "trim_voltage": V_trim, "trim_velocity": v_trim, "K_force": K_force,
                 "ref_amplitude": ref_amplitude}
        for name, v in rules.items():  # a default rule out of range: name what the user gave, then the rule
            if getattr(self, name) is None and not (math.isfinite(v) and v > 0):
                given = [f"{f.name} = {getattr(self, f.name)!r}" for f in fields(self)
                         if f.name not in rules and getattr(self, f.name) != f.default]
                raise DesignError(f"{', '.join(given) or 'the default design'}: the default rule for '{name}' "
                                  f"gives {v!r}, out of range (give '{name}' explicitly or change those values)")
        return dataclasses.replace(self, mass=mass, K=K, trim_voltage=V_trim, trim_velocity=v_trim,
                                   K_force=K_force, ref_amplitude=ref_amplitude)

    def derived(self) -> Dict[str, Tuple[float, str, str]]:
        """Derived values, computed once: name -> (value, unit, description)."""
        r = self.resolved()
        out: Dict[str, Tuple[float, str, str]] = {}

        def put(name, value, unit, desc):
            out[name] = (float(value), unit, desc)

        L = r.stroke_ratio * r.nozzle_diameter
        C_v = steady_thrust_coefficient(r.rho, r.nozzle_diameter, r.stroke_ratio)
        S = r.aspect_ratio * r.diameter ** 2
        C_d = drag_constant(r.rho, r.diameter, r.aspect_ratio, r.drag_coefficient)
        f_max = r.K_MC * r.V_max
        T_max = C_v * f_max ** 2
        put("stroke_length", L, "m", "L = (L/D) D, length of the ejected slug")
        put("C_v", C_v, "N/Hz2", "thruster constant C_v = rho pi^3/16 L^2 D^2 (eq. 1, 5)")
        put("projected_area", S, "m2", "S = sigma d^2, cylinder projected area in cross flow")
        put("C_d", C_d, "kg/m", "drag constant C_d = 1/2 rho S C_D (eq. 9)")
        put("mass", r.mass, "kg", "vehicle mass M in use")
        put("displaced_mass", r.displaced_mass(), "kg", "rho pi d^2/4 sigma d (neutral buoyancy)")
        put("f_max", f_max, "Hz", "largest pulsation frequency K_MC V_max")
        put("T_max", T_max, "N", "thruster capacity C_v (K_MC V_max)^2 (Sec. V-B), one pair")
        n_pairs = r.thruster_pairs
        T_max = n_pairs * T_max  # the vehicle's capacity from here on (identical pairs add)
        C_v = n_pairs * C_v
        if n_pairs > 1:
            put("T_capacity", T_max, "N", f"the vehicle's capacity: {n_pairs} pairs x T_max")
        put("a_max", T_max / r.mass, "m/s2", "largest acceleration T_max/M from rest (Sec. V-B design criterion)")
        v_term = math.sqrt(T_max / C_d) if C_d > 0 else math.inf
        put("v_terminal", v_term, "m/s", "terminal velocity at T_max, sqrt(T_max/C_d)")
        put("drag_time_constant", r.mass / C_d / v_term if C_d > 0 else math.inf, "s",
            "M/(C_d v_terminal): time to approach the terminal velocity")
        put("pulsation_period_min", 1.0 / f_max, "s", "pulsation period at f_max")
        # trim point (Sec. V-A/B, eq. 10, 15)
        V_trim = r.trim_voltage
        f_trim = r.K_MC * V_trim
        T_trim = C_v * f_trim ** 2
        put("V_trim", V_trim, "V", "trim voltage (eq. 15)")
        put("f_trim", f_trim, "Hz", "trim pulsation frequency K_MC V_trim (f_0 of eq. 7-8)")
        put("T_trim", T_trim, "N", "steady thrust at the trim, C_v f_trim^2")
        put("v_trim", r.trim_velocity, "m/s", "trim velocity (velocity-drag relation T_trim = C_d v_trim^2)")
        C2 = C_d * r.trim_velocity
        put("C2", C2, "kg/s", "linearised drag C2 = C = 1/2 rho S C_D v_trim (secant, eq. 10)")
        put("C2_tangent", 2.0 * C2, "kg/s", "tangent linearisation 2 C_d v_trim (small-signal slope)")
        put("C2_eq15", r.K_MC * V_trim * r.diameter * math.sqrt(r.rho * r.drag_coefficient * C_v * r.aspect_ratio
                                                                  / 2.0),
            "kg/s", "eq. 15 in physical space, K_MC V_trim d sqrt(rho C_D C_v sigma/2) (= C2 at the default trim)")
        put("drag_pole", C2 / r.mass, "1/s", "pole of the linearised vehicle 1/(M s^2 + C2 s), C2/M")
        # the paper's scaled space of unit amplitude (Sec. V-B, eqs. 13-15)
        Astar = r.maneuver_scale
        A = Astar * r.diameter
        A0 = 1.0 / r.diameter
        K_MC_s = r.K_MC * (A0 / Astar) ** 2
        M_s = r.rho * math.pi / Astar ** 3
        C2_s = K_MC_s * V_trim / Astar * math.sqrt(r.rho * r.drag_coefficient * C_v * r.aspect_ratio / 2.0)
        put("maneuver_amplitude", A, "m", "A = A* d, amplitude of the design regime's maneuver")
        put("natural_scale_factor", A0, "1/m", "A0* = 1/d0 (eq. 14)")
        put("scaled_diameter", 1.0 / Astar, "1", "d = 1/A* in the unit-amplitude space")
        put("scaled_mass", M_s, "kg", "M = rho pi / A*^3 in the unit-amplitude space")
        put("scaled_K_MC", K_MC_s, "Hz/V", "K_MC(A*) = K_MC0 (A0*/A*)^2 (eq. 14)")
        put("scaled_C2", C2_s, "kg/s", "C of eq. 15, K_MC(A*) V_trim / A* sqrt(rho C_D C_v sigma/2)")
        put("scaled_drag_pole", C2_s / M_s, "1/s", "C/M in the scaled space (equals drag_pole: the scaling "
                                                  "keeps the vehicle's time constant)")
        put("natural_maneuver_frequency", math.sqrt(T_max / (r.mass * r.diameter)), "rad/s",
            "w0 with w0^2 A = T_max/M at A* = 1 (our reading of eq. 12): sqrt(C_v/(rho pi)) K_MC V_max / d^2 "
            "for M = rho pi d^3")
        # controller
        put("K", r.K, "V/m", "PD gain in use (K_paper / A by default)")
        put("K_force", r.K_force, "N/m", "observer-law force gain in use")
        put("saturation_error", r.V_max / r.K, "m", "position error at which the PD's proportional part "
                                                   "reaches V_max")
        put("reynolds_max", v_term * r.diameter / r.kinematic_viscosity, "1",
            "Re = v_terminal d / nu (C_D ~ 1.2 holds for sub-critical cross flow, Re < ~2e5)")
        # ocean
        sigma = current_std(r)
        put("current_std", sigma, "m/s", "standard deviation of the current about its mean (synthesised band)")
        v3 = abs(r.mean_current) + 3.0 * sigma
        put("relative_velocity_3sigma", v3, "m/s", "|mean current| + 3 sigma: the design relative velocity")
        put("drag_3sigma", C_d * v3 * v3, "N", "drag at the design relative velocity, C_d (|u| + 3 sigma)^2")
        put("capacity_ratio", C_d * v3 * v3 / T_max, "1", "drag_3sigma / T_max (must be < 1)")
        put("voltage_3sigma", math.sqrt(C_d * v3 * v3 / C_v) / r.K_MC, "V",
            "steady voltage that balances drag_3sigma")
        put("error_3sigma", math.sqrt(C_d * v3 * v3 / C_v) / r.K_MC / r.K, "m",
            "steady PD position error that balances drag_3sigma (voltage_3sigma / K)")
        if r.mode == 0:
            put("wave_peak_omega", op.pm_peak(r.wind_speed), "rad/s", "peak of the PM elevation spectrum")
            put("velocity_peak_omega", op.velocity_peak(r.wind_speed, r.depth), "rad/s",
                "peak of the orbital-velocity spectrum at the depth")
            put("band_energy_fraction", band_energy_fraction(r), "1",
                "fraction of the velocity variance inside [omega_min, omega_max]")
            put("observer_energy_fraction",
                op.velocity_energy_fraction(r.filter_cutoff, r.wind_speed, r.depth), "1",
                "fraction of the current's velocity energy below the observer cutoff (eq. 21)")
        return out

    # ================================================================== system parameters
    def parameters(self) -> Dict[str, Tuple[Any, str]]:
        """System-level parameters: every quantity (optional ones resolved) -> (value, unit)."""
        r = self.resolved()
        return {n: (getattr(r, n), self.unit_of(n)) for n in self.names()}

    # ================================================================== checks
    def check(self, step: Optional[float] = None, stop: Optional[float] = None) -> List["DesignWarning"]:
        """Consistency checks before a run; an empty list means nothing to report (design/checks.py)."""
        return check_design(self, step, stop)


# ---------------------------------------------------------------------- physics helpers

def current_std(design: Design) -> float:
    """Standard deviation of the ocean current about its mean, as the ocean unit synthesises it [m/s]."""
    if design.mode == 1:
        return 0.0
    if design.mode == 2:
        return design.sine_amplitude / math.sqrt(2.0)

    return math.sqrt(op.velocity_variance(design.wind_speed, design.depth, design.omega_min, design.omega_max))


def band_energy_fraction(design: Design) -> float:
    total = op.velocity_variance(design.wind_speed, design.depth)
    if total <= 0:
        return 1.0
    return op.velocity_variance(design.wind_speed, design.depth, design.omega_min, design.omega_max) / total
