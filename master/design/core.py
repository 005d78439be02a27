"""One physical design, defined once.

More: docs/internals.md, section ``vrtcosim.design.core``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

from fmpy import read_model_description

from vrtcosim.errors import VrtcosimError
from vrtcosim.files import is_integer_text, is_number_text
from vrtcosim.ssp import read_ssv, write_ssv
from vrtcosim.system import Binding, Experiment, System, SystemError_, suggest
from vrtcosim.units.models import fmu_file, instance_name, model_of
from vrtcosim.units.python import spec_variables
from vrtcosim_fmus.common.formulas import drag_constant, steady_thrust_coefficient
from vrtcosim_fmus.controller.physics import equivalent_force_gain, trim_velocity
from vrtcosim_fmus.ocean import physics as op

G = 9.81  # m/s2 (the ocean unit's value)


class DesignError(VrtcosimError, ValueError):
    """A design value that is invalid or unknown (one line, names the quantity)."""


def _q(default, unit: str, description: str, group: str):
    return field(default=default, metadata={"unit": unit, "description": description, "group": group})


# The FMUs' model identifiers, in declaration order of the default system:
# ocean -> thruster -> vehicle -> controller (the engine's Gauss-Seidel order).
UNIT_ORDER = ("ocean", "thruster", "vehicle", "controller")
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

    # ================================================================== bindings
    @staticmethod
    def bindings() -> Dict[str, List[Tuple[str, str]]]:
        """Design quantity -> every (unit, variable) that needs it (the FMUs' variable names)."""
        return {name: list(targets) for name, targets in BINDINGS.items()}

    def parameters(self) -> Dict[str, Tuple[Any, str]]:
        """System-level parameters: every quantity (optional ones resolved) -> (value, unit)."""
        r = self.resolved()
        return {n: (getattr(r, n), self.unit_of(n)) for n in self.names()}

    def unit_parameters(self) -> Dict[str, Dict[str, Any]]:
        """model -> {variable: value} as the bindings give them (resolved; every unit of a model gets them)."""
        r = self.resolved()
        out: Dict[str, Dict[str, Any]] = {u: {} for u in UNIT_ORDER}
        for name, targets in BINDINGS.items():
            for unit, var in targets:
                out.setdefault(unit, {})[var] = getattr(r, name)
        return out

    # ================================================================== checks
    def check(self, step: Optional[float] = None, stop: Optional[float] = None) -> List["DesignWarning"]:
        """Consistency checks before a run; an empty list means nothing to report."""
        r = self.resolved()
        d = self.derived()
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


@dataclass(frozen=True)
class DesignWarning:
    level: str  # "error" (the run is pointless), "warning", "note"
    topic: str
    message: str

    def __str__(self) -> str:
        return f"{self.level}: {self.topic}: {self.message}"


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


# ---------------------------------------------------------------------- bindings
#: the models the design describes (its quantities are their variables); a registered model's
#: variables are its own (``sensor.seed``), never bound to a same-named quantity
DESIGN_MODELS = ("thruster", "vehicle", "controller", "ocean")
#: the exceptions to "a quantity binds every settable variable of the same name": (model, variable)
#: -> quantity where the names differ, and None where a same-named variable is not the quantity
#: (none today; each would be written here with its reason)
BINDING_EXCEPTIONS: Dict[Tuple[str, str], Optional[str]] = {}


def _binding_table() -> Dict[str, Tuple[Tuple[str, str], ...]]:
    """Each design model's settable variables (its SPEC: parameters and inputs) that are design quantities."""
    order = Design.names()
    t: Dict[str, List[Tuple[str, str]]] = {}
    for model in DESIGN_MODELS:
        for var, info in spec_variables(model).items():
            if info.causality not in ("parameter", "input"):
                continue
            q = BINDING_EXCEPTIONS.get((model, var), var)
            if q in order:
                t.setdefault(q, []).append((model, var))
    return {q: tuple(t[q]) for q in sorted(t, key=order.index)}


#: design quantity -> ((model, variable), ...), keyed by model: every unit of that model in a
#: system is bound (:func:`bindings_for`).  ``position_setpoint`` is the controller's input start
#: value (unconnected in the default system).
BINDINGS: Dict[str, Tuple[Tuple[str, str], ...]] = _binding_table()


def bindings_for(system: System) -> List[Binding]:
    """The design's bindings for the units of ``system``: each (model, variable) to every unit of that model."""
    by_model: Dict[str, List[str]] = {}
    for name, decl in system.units.items():
        m = model_of(decl)
        if m is not None:
            by_model.setdefault(m, []).append(name)
    return [Binding(q, unit, var) for q, targets in BINDINGS.items() for (model, var) in targets
            for unit in by_model.get(model, ())]

#: quantities used only by the design's own derived values and checks
DESIGN_ONLY = tuple(n for n in Design.names() if n not in BINDINGS)


# ---------------------------------------------------------------------- values from text
def parse_value(text: str) -> Any:
    """'true'/'false' -> bool, an integer literal -> int, a number -> float, else the string."""
    s = text.strip()
    low = s.lower()
    if low in ("true", "false"):
        return low == "true"
    if is_integer_text(s):  # ASCII decimal only: '1_2' and full-width digits stay text (and are refused)
        return int(s)
    if is_number_text(s):
        return float(s)
    return s


def parse_set(items: Optional[Iterable[str]]) -> Dict[str, Any]:
    """['vehicle.mass=12', 'K_MC=5'] -> {'vehicle.mass': 12, 'K_MC': 5} (one-line errors)."""
    out: Dict[str, Any] = {}
    for item in items or ():
        if "=" not in item:
            raise DesignError(f"--set {item!r}: expected NAME=VALUE (a design quantity or unit.variable)")
        name, value = item.split("=", 1)
        name = name.strip()
        if not name or not value.strip():
            raise DesignError(f"--set {item!r}: expected NAME=VALUE (a design quantity or unit.variable)")
        out[name] = parse_value(value)
    return out


def coerce(name: str, value: Any, kind: type, optional: bool = False) -> Any:
    """Convert ``value`` to float/int/bool for the quantity ``name`` (one-line errors)."""
    if value is None:
        if optional:
            return None
        raise DesignError(f"'{name}' needs a value")
    if isinstance(value, str):
        value = parse_value(value)
        if isinstance(value, str) and optional and value.lower() in ("none", "auto", "default"):
            return None
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, (int, float)) and value in (0, 1):
            return bool(value)
        raise DesignError(f"'{name}' = {value!r} must be true or false")
    if kind is int:
        if isinstance(value, bool):
            return int(value)
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise DesignError(f"'{name}' = {value!r} must be an integer")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DesignError(f"'{name}' = {value!r} must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise DesignError(f"'{name}' = {value!r} must be finite")
    return value


def load_params(path) -> Dict[str, Any]:
    """Values of a ``--params FILE`` (.ssv): design quantities and/or ``unit.variable`` names.

    A value's ``unit`` must be the quantity's (or the unit variable's) unit, as SSP import requires:
    no silent reinterpretation (12000 g is not 12000 kg).
    """
    out = {}
    for name, (value, unit) in read_ssv(path, with_units=True).items():
        want = _expected_unit(name)
        if unit and want is not None and unit != want:
            raise DesignError(f"{path}: parameter {name!r} = {value!r} has unit {unit!r}, but {name!r} is in "
                              f"{want!r} (give the value in {want!r}; no unit conversion is done)")
        if unit and want is None:
            raise DesignError(f"{path}: parameter {name!r} has unit {unit!r}, which cannot be checked: "
                              f"{name!r} is neither a design quantity nor a variable of a known unit")
        out[name] = value
    return out


def _expected_unit(name: str) -> Optional[str]:
    """The unit of a design quantity or of a project unit's variable ('' if unitless), None if unknown."""
    if name in Design.names():
        return Design.unit_of(name)
    unit, _, var = name.partition(".")
    try:

        v = spec_variables(unit).get(var)
    except (ValueError, ImportError):
        return None
    return None if v is None else (v.unit or "")


# ---------------------------------------------------------------------- the default system
DEFAULT_STOP = 60.0
DEFAULT_STEP = 1e-3


def fmu_path(fmu_dir, model: str) -> Path:
    return Path(fmu_dir) / fmu_file(model)


def thruster_units(system: System) -> List[str]:
    """The units of ``system`` that are thrusters (``thruster``, ``thruster2``, ...), in declaration order."""
    return [n for n, d in system.units.items() if model_of(d) == "thruster"]


def default_system(fmu_dir="build/fmus", design: Optional[Design] = None, *, stop: float = DEFAULT_STOP,
                   step: float = DEFAULT_STEP, verify: bool = True, thruster_pairs: Optional[int] = None) -> System:
    """The docking-regime vehicle holding station in a Pierson-Moskowitz current under PD control.

    Units are declared ocean, thruster(s), vehicle, controller (the engine's
    Gauss-Seidel order); parameters come from ``design`` through the
    bindings, as system-level parameters (each quantity once) and as the
    resolved values of every unit.  ``thruster_pairs`` (default: the design's
    ``thruster_pairs``): units ``thruster``, ``thruster2``, ... all take the
    controller's voltage; ``vehicle.thrust`` and ``controller.thrust`` are the
    sum of their ``thrust_step_average``.  ``verify``: check every bound variable
    against the FMU's modelDescription when the FMU file exists.
    """
    design = design or Design()
    if thruster_pairs is not None:
        design = design.update({"thruster_pairs": thruster_pairs})
    design.validate()
    n = design.thruster_pairs
    sysm = System(name="vrtcosim_station_keeping",
                  description=("Docking-regime vehicle (Krieg & Mohseni 2010) holding station at the setpoint "
                               "in a Pierson-Moskowitz current under PD control"
                               + (f", {n} thruster pairs" if n > 1 else "")))
    per_model = design.unit_parameters()
    for model in UNIT_ORDER:
        count = n if model == "thruster" else 1
        for k in range(1, count + 1):
            sysm.add_unit(instance_name(model, k), fmu=str(fmu_path(fmu_dir, model)),
                          parameters=dict(per_model.get(model, {})), model=model)
    thrusters = thruster_units(sysm)
    sysm.connect("ocean.current_velocity", "vehicle.current_velocity")
    for th in thrusters:
        sysm.connect("controller.voltage", f"{th}.voltage")
    combine = "sum" if len(thrusters) > 1 else None
    for dst in ("vehicle.thrust", "controller.thrust"):
        for th in thrusters:
            sysm.connect(f"{th}.thrust_step_average", dst, combine=combine)
    sysm.connect("vehicle.position", "controller.position")
    if design.inertia_coefficient:
        # the current's inertia force needs the water's acceleration (off by default: eq. 9 as printed)
        sysm.connect("ocean.current_acceleration", "vehicle.current_acceleration")
    sysm.parameters = design.parameters()
    sysm.bindings = bindings_for(sysm)
    sysm.experiment = Experiment(start=0.0, stop=float(stop), step=float(step), algorithm="gauss-seidel")
    sysm.seeds = {"ocean.seed": int(design.seed)}
    if verify:
        verify_bindings(sysm)
    return sysm


def fmu_variables(path) -> Dict[str, Any]:
    """name -> fmpy ScalarVariable of an FMU's modelDescription."""
    md = read_model_description(str(path), validate=False)
    return {v.name: v for v in md.modelVariables}


def verify_bindings(system: System) -> None:
    """Every bound or set unit variable exists in its FMU and may be set (before anything runs)."""
    for name, decl in system.units.items():
        if decl.kind != "fmu" or not decl.source or not Path(decl.source).is_file():
            continue
        try:
            variables = fmu_variables(decl.source)
        except Exception as e:  # noqa: BLE001 - one line naming the file
            raise SystemError_(f"unit '{name}': cannot read {decl.source}: {e}") from None
        for var in decl.parameters:
            v = variables.get(var)
            if v is None:
                bound = [b.parameter for b in system.bindings if b.unit == name and b.variable == var]
                via = f" (bound to design quantity '{bound[0]}')" if bound else ""
                raise SystemError_(f"unit '{name}' ({Path(decl.source).name}) has no variable '{var}'{via}"
                                   f"{suggest(var, variables)}")
            if v.causality not in ("parameter", "input"):
                raise SystemError_(f"unit '{name}': variable '{var}' has causality {v.causality}; only parameters "
                                   f"and inputs can be set")


# ---------------------------------------------------------------------- overrides
def apply_values(target: Union[Design, System], values: Mapping[str, Any], *, decouple: bool = False,
                 log=None) -> Union[Design, System]:
    """Apply ``--params`` / ``--set`` values to a design or a system.

    Names are design quantities (``K_MC``) or ``unit.variable``
    (``vehicle.mass``).  A ``unit.variable`` bound to a design quantity sets
    that quantity, so every unit bound to it follows (the design is defined
    once); with ``decouple`` the one variable is unbound and set alone (a
    deliberate model mismatch, e.g. a controller that believes a wrong mass).

    For a :class:`Design` a new design is returned; ``unit.variable`` values
    that no quantity is bound to cannot live in a design and raise -- use
    :func:`configure` to get a system.  A :class:`System` is changed in place
    and returned; optional quantities still at their default rule's value are
    recomputed (changing ``diameter`` changes the default ``mass``).
    """
    if isinstance(target, Design):
        design_vals, unit_vals = _split_values(values, decouple=decouple)
        if unit_vals:
            k = ".".join(next(iter(unit_vals)))
            raise DesignError(f"'{k}' is not bound to a design quantity; it can only be set on a system")
        return target.update(design_vals)
    if not isinstance(target, System):
        raise TypeError("apply_values: target must be a Design or a System")
    system = target
    design_vals, unit_vals = _split_values(values, decouple=decouple, system=system, log=log)
    if design_vals:
        _apply_design_to_system(system, design_vals)
    _set_unit_values(system, unit_vals, decouple=decouple, log=log)
    return system


def configure(values: Mapping[str, Any], fmu_dir="build/fmus", design: Optional[Design] = None, *,
              decouple: bool = False, log=None, **kwargs) -> System:
    """The default system with ``values`` applied (design quantities first, so derived defaults follow)."""
    design_vals, unit_vals = _split_values(values, decouple=decouple, log=log)
    design = (design or Design()).update(design_vals)
    system = default_system(fmu_dir, design, **kwargs)
    for key in values:  # a unit.variable names a unit of the system built (thruster2 needs two pairs)
        if "." in key:
            system.unit(key.split(".", 1)[0])
    _set_unit_values(system, unit_vals, decouple=decouple, log=log)
    return system


def _set_unit_values(system: System, unit_vals: Mapping[Tuple[str, str], Any], *, decouple: bool, log) -> None:
    for (unit, var), value in unit_vals.items():
        decl = system.unit(unit)
        if decouple:
            before = len(system.bindings)
            system.bindings = [b for b in system.bindings if not (b.unit == unit and b.variable == var)]
            if len(system.bindings) != before and log:
                log(f"note: {unit}.{var} decoupled from the design")
        decl.parameters[var] = _coerce_unit_value(system, unit, var, value)


def _split_values(values: Mapping[str, Any], *, decouple: bool, system: Optional[System] = None,
                  log=None) -> Tuple[Dict[str, Any], Dict[Tuple[str, str], Any]]:
    """Split into design-quantity values and (unit, variable) values."""
    names = Design.names()
    if system is not None:
        names = list(dict.fromkeys(list(system.parameters) + names))
        bindings = [(b.parameter, b.unit, b.variable) for b in system.bindings]
    else:  # a design: a unit.variable names a model's variable (thruster2.K_MC is the thruster's K_MC)
        bindings = [(q, m, v) for q, t in BINDINGS.items() for (m, v) in t]
    design_vals: Dict[str, Any] = {}
    unit_vals: Dict[Tuple[str, str], Any] = {}
    for key, value in values.items():
        if "." not in key:
            if key not in names:
                raise DesignError(f"'{key}' is not a design quantity{suggest(key, names)} "
                                  f"(use unit.variable for a unit's own parameter)")
            design_vals[key] = value
            continue
        unit, var = key.split(".", 1)
        if system is not None:
            system.unit(unit)  # unknown unit -> SystemError_ with suggestions
        elif model_of(unit) is None:
            raise DesignError(f"unknown unit '{unit}'{suggest(unit, UNIT_ORDER)}")
        elif model_of(unit) != unit:
            unit = model_of(unit)
        q = [p for (p, u, v) in bindings if u == unit and v == var]
        if q and not decouple:
            if q[0] in design_vals and design_vals[q[0]] != value:
                raise DesignError(f"'{key}' and '{q[0]}' set the same design quantity to different values")
            design_vals[q[0]] = value
            others = [f"{u}.{v}" for (p, u, v) in bindings if p == q[0] and (u, v) != (unit, var)]
            if others and log:
                log(f"note: {key} is design quantity '{q[0]}'; also sets {', '.join(others)}")
        else:
            unit_vals[(unit, var)] = value
    return design_vals, unit_vals


def _apply_design_to_system(system: System, values: Mapping[str, Any]) -> None:
    if "thruster_pairs" in values:
        have = len(thruster_units(system))
        want = coerce("thruster_pairs", values["thruster_pairs"], int)
        if want != have:
            raise DesignError(f"'thruster_pairs' = {values['thruster_pairs']!r}: the system has {have} thruster "
                              f"unit(s); the number of pairs is fixed when the system is built "
                              f"(default_system(..., thruster_pairs=N), vrtcosim run --thruster-pairs N)")
    known = {n for n in Design.names()}
    design_vals = {k: v for k, v in values.items() if k in known}
    other = {k: v for k, v in values.items() if k not in known}
    if design_vals:
        current = Design.from_system(system)
        # optional quantities still at their default rule's value are treated as defaults
        auto = {}
        base = current
        for f in fields(Design):
            if f.default is None and getattr(current, f.name) is not None and f.name not in design_vals:
                probe = dataclasses.replace(base, **{f.name: None}).resolved()
                if _same(getattr(probe, f.name), getattr(current, f.name)):
                    auto[f.name] = None
        new = current.update({**auto, **design_vals})
        params = new.parameters()
        for n, (v, u) in params.items():
            if n in system.parameters or n in design_vals or n in auto:
                system.parameters[n] = (v, u)
        if "seed" in params:
            system.seeds["ocean.seed"] = int(params["seed"][0])
        if new.inertia_coefficient and {"ocean", "vehicle"} <= set(system.units) and not any(
                c.dst == "vehicle.current_acceleration" for c in system.connections):
            system.connect("ocean.current_acceleration", "vehicle.current_acceleration")
    for k, v in other.items():
        old_v, unit = system.parameters[k]
        system.parameters[k] = (_like(v, old_v, k), unit)
    resolve_bindings(system)


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return a == b


def _like(value, old, name):
    kind = bool if isinstance(old, bool) else int if isinstance(old, int) else float
    return coerce(name, value, kind)


def _coerce_unit_value(system: System, unit: str, var: str, value: Any) -> Any:
    decl = system.unit(unit)
    kind = None
    if decl.kind == "fmu" and decl.source and Path(decl.source).is_file():
        variables = fmu_variables(decl.source)
        v = variables.get(var)
        if v is None:
            raise SystemError_(f"unit '{unit}' has no variable '{var}'{suggest(var, variables)}")
        if v.causality not in ("parameter", "input"):
            raise SystemError_(f"unit '{unit}': variable '{var}' has causality {v.causality}; only parameters "
                               f"and inputs can be set")
        kind = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool}.get(v.type)
        if v.type == "String":
            return str(value)
    elif var in decl.parameters and decl.parameters[var] is not None:
        old = decl.parameters[var]
        kind = bool if isinstance(old, bool) else int if isinstance(old, int) else float
    if kind is None:
        return parse_value(value) if isinstance(value, str) else value
    return coerce(f"{unit}.{var}", value, kind)


def resolve_bindings(system: System) -> System:
    """Push the system-level parameters into every bound unit variable (SSP: system level wins)."""
    for b in system.bindings:
        if b.parameter not in system.parameters:
            raise SystemError_(f"binding {b.unit}.{b.variable}: no system parameter '{b.parameter}'"
                               f"{suggest(b.parameter, system.parameters)}")
        system.unit(b.unit).parameters[b.variable] = system.parameters[b.parameter][0]
    return system


def check_system(system: System, step: Optional[float] = None, stop: Optional[float] = None
                 ) -> List[DesignWarning]:
    """:meth:`Design.check` for a system's design and experiment (empty if it holds no design).

    ``step``/``stop`` override the system's experiment (e.g. ``run --step``).
    """
    if not any(n in system.parameters for n in Design.names()):
        return []
    design = Design.from_system(system)
    w = design.check(step=step if step is not None else system.experiment.step,
                     stop=stop if stop is not None else system.experiment.stop)
    if design.inertia_coefficient and "vehicle" in system.units and not any(
            c.dst == "vehicle.current_acceleration" for c in system.connections):
        w.append(DesignWarning("warning", "vehicle", "inertia_coefficient > 0 but vehicle.current_acceleration is "
                                                     "not connected: the current's inertia force stays 0"))
    w.extend(_check_pairs(system))
    return w


def _check_pairs(system: System) -> List[DesignWarning]:
    """Several thruster pairs: the controller's inversion assumes they are identical (say so; find those that aren't)."""
    pairs = thruster_units(system)
    if len(pairs) < 2:
        return []
    w = [DesignWarning("note", "thruster", f"{len(pairs)} thruster pairs ({', '.join(pairs)}): the observer law "
                                           f"inverts their summed steady map assuming identical pairs; the PD "
                                           f"law is unchanged, so its loop gain is {len(pairs)}x one pair's")]
    ref = system.units[pairs[0]].parameters
    for other in pairs[1:]:
        params = system.units[other].parameters
        diff = sorted(k for k in set(ref) | set(params) if ref.get(k) != params.get(k))
        if diff:
            w.append(DesignWarning("warning", "thruster",
                                   f"'{other}' differs from '{pairs[0]}' in {', '.join(diff)}: the controller's "
                                   f"inversion assumes identical pairs"))
    return w


# ---------------------------------------------------------------------- text
def format_design(design: Design, warnings: Optional[Sequence[DesignWarning]] = None) -> str:
    """The design, its derived values and warnings as text (``vrtcosim design``)."""
    r = design.resolved()
    lines = []
    group = None
    for f in fields(Design):
        g = f.metadata["group"]
        if g != group:
            lines.append(f"[{g}]")
            group = g
        val = getattr(r, f.name)
        auto = " (default rule)" if getattr(design, f.name) is None else ""
        unit = f.metadata["unit"]
        targets = ", ".join(f"{u}.{v}" for u, v in BINDINGS.get(f.name, ())) or "design only"
        lines.append(f"  {f.name:<26} = {_fmt(val):>12} {unit:<6}{auto}  -> {targets}")
    lines.append("[derived]")
    for name, (val, unit, desc) in design.derived().items():
        lines.append(f"  {name:<26} = {_fmt(val):>12} {unit:<6}  {desc}")
    if warnings is not None:
        lines.append("[check]")
        if not warnings:
            lines.append("  ok: no warnings")
        for w in warnings:
            lines.append(f"  {w}")
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


__all__ = ["Design", "DesignError", "DesignWarning", "BINDINGS", "DESIGN_ONLY", "UNIT_ORDER", "default_system",
           "configure", "apply_values", "resolve_bindings", "check_system", "verify_bindings", "parse_set",
           "parse_value", "load_params", "format_design", "steady_thrust_coefficient", "drag_constant",
           "current_std", "DEFAULT_STEP", "bindings_for", "thruster_units", "MAX_THRUSTER_PAIRS"]
