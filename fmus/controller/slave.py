"""pythonfmu slave of the controller unit (thin: the physics is in physics.py)."""
from ..common.glue import VrtSlave, bool_param, calc_param, int_param, real_input, real_output, real_param
from .physics import ControllerModel, ControllerParams

_P = ControllerParams()
_XT = ("position_setpoint", "position")  # the K x~ direct feedthrough


class Controller(VrtSlave):
    DESCRIPTION = ("Position controller (Krieg & Mohseni 2010): PD with filtered derivative (eq. 16) or the "
                   "observer law (eq. 18) with a realisable fluid-velocity observer (eqs. 17, 20), exact "
                   "discretisation per step; inputs set before do_step(t, h) are the samples at t+h")
    DEFAULT_EXPERIMENT = (0.0, 20.0, 0.01)
    SPEC = (
        # ---- control law
        int_param("law", _P.law, "control law: 0 = PD (eq. 16), 1 = observer law with current "
                  "compensation (eq. 18), force demand inverted through the steady thrust map"),
        real_param("K", _P.K, "V/m", "PD gain (paper: 4 in its unit-amplitude scaled space; use K/A for a "
                   "maneuver of amplitude A)"),
        real_param("T_D", _P.T_D, "s", "derivative time of D(s) = K(1 + T_D s/(1 + T_f s))"),
        real_param("derivative_filter", _P.derivative_filter, "s", "time constant T_f of the filtered derivative"),
        real_param("K_force", _P.K_force, "N/m", "force gain K_F of the observer law (default: PD gain K "
                   "times the steady map's slope dT/dV at the trim, 2 K_MC sqrt(C_v C_d) v_trim)"),
        # ---- thruster (steady map T = C_v (K_MC V)|K_MC V|)
        real_param("rho", _P.rho, "kg/m3", "water density"),
        real_param("nozzle_diameter", _P.nozzle_diameter, "m", "thruster nozzle diameter D"),
        real_param("stroke_ratio", _P.stroke_ratio, "1", "thruster stroke ratio L/D"),
        real_param("K_MC", _P.K_MC, "Hz/V", "motor-controller gain, frequency per volt"),
        real_param("V_max", _P.V_max, "V", "voltage limit; the output is clipped to +-V_max"),
        int_param("thruster_pairs", _P.thruster_pairs, "identical thruster pairs driven by this voltage: the "
                  "observer law inverts their summed steady map N C_v (K_MC V)|K_MC V|"),
        # ---- vehicle
        real_param("mass", _P.mass, "kg", "vehicle mass including added mass"),
        real_param("diameter", _P.diameter, "m", "vehicle (cylinder) diameter d"),
        real_param("aspect_ratio", _P.aspect_ratio, "1", "cylinder length / diameter (sigma)"),
        real_param("drag_coefficient", _P.drag_coefficient, "1", "cross-flow drag coefficient C_D"),
        # ---- observer
        real_param("filter_cutoff", _P.filter_cutoff, "rad/s", "cutoff w_c of the observer's first-order "
                   "low-pass L(s) = 1/(1 + s tau) (eq. 20)"),
        bool_param("paper_time_constant", _P.paper_time_constant, "use the printed tau = 0.4125/w_c "
                   "instead of tau = 1/w_c (the true -3 dB point)"),
        real_param("velocity_filter_bandwidth", _P.velocity_filter_bandwidth, "rad/s",
                   "bandwidth w_v of the critically damped filter F = w_v^2/(s+w_v)^2 giving the velocity "
                   "and acceleration estimates (the thrust is filtered by the same F)"),
        int_param("observer_form", _P.observer_form, "0 = quadratic-drag inverse "
                  "u = v - sign(T - M a) sqrt(|T - M a|/C_d), 1 = paper's linear form u = v + (M a - T)/C2"),
        real_param("trim_velocity", _P.trim_velocity, "m/s", "trim velocity of the drag linearisation C2 "
                   "(linear observer form)"),
        int_param("linearization", _P.linearization, "C2 of the linear form: 0 = secant C_d v_trim "
                  "(eq. 10/15), 1 = tangent 2 C_d v_trim"),
        bool_param("zero_current_estimate", _P.zero_current_estimate, "hold the current estimate u^ at 0 (the "
                   "observer switched off): with law = 1 the output is the force-command PD "
                   "F = K_F (x~ + T_D x~'_f) through the inverse steady map, with no current compensation"),
        real_param("initial_current_estimate", _P.initial_current_estimate, "m/s",
                   "current estimate at the start time"),
        # ---- built-in reference (eq. 11)
        bool_param("use_reference", _P.use_reference, "use x_d = ref_amplitude sin(ref_omega t) + ref_offset "
                   "instead of the position_setpoint input"),
        real_param("ref_amplitude", _P.ref_amplitude, "m", "maneuver amplitude A of eq. 11"),
        real_param("ref_omega", _P.ref_omega, "rad/s", "maneuver frequency w of eq. 11"),
        real_param("ref_offset", _P.ref_offset, "m", "offset added to the built-in reference"),
        # ---- inputs
        real_input("position_setpoint", 0.0, "m", "desired position x_d (ignored when use_reference); default: "
                   "holding station, as the default system (examples/controller_input.csv steps it)"),
        real_input("position", 0.0, "m", "measured vehicle position (sample at the end of the step)"),
        real_input("thrust", 0.0, "N", "measured/estimated thrust for the observer, held over the step "
                   "(connect the thruster's thrust_step_average)"),
        # ---- outputs
        real_output("voltage", "V", "motor-controller voltage command, clipped to +-V_max; its sign is the "
                    "thrust direction", depends=_XT),
        real_output("current_estimate", "m/s", "low-passed water-velocity estimate u^ (+x = water flowing "
                    "to +x)"),
        real_output("position_error", "m", "x~ = x_d - position", depends=_XT),
        real_output("force_demand", "N", "law 1: force demand F of eq. 18 before saturation; law 0: steady "
                    "thrust of the unclipped PD voltage", depends=_XT),
        real_output("velocity_estimate", "m/s", "vehicle velocity estimate v^ = s F(s) x"),
        real_output("acceleration_estimate", "m/s2", "vehicle acceleration estimate a^ = s^2 F(s) x",
                    depends=("position",)),
        real_output("reference", "m", "desired position x_d in use (built-in reference or setpoint)",
                    depends=("position_setpoint",)),
        real_output("current_compensation", "N", "current-compensation force F_c of eq. 18 (applied only "
                    "with law = 1)"),
        real_output("raw_current_estimate", "m/s", "water-velocity estimate before the low-pass",
                    depends=("position",)),
        # ---- calculated parameters
        calc_param("C_v", "N/Hz2", "steady thrust coefficient of the thruster_pairs, N rho pi^3/16 L^2 D^2 (eq. 1)"),
        calc_param("drag_constant", "kg/m", "C_d = 1/2 rho sigma d^2 C_D"),
        calc_param("C2", "kg/s", "linearised drag of the linear observer form"),
        calc_param("filter_time_constant", "s", "tau of the low-pass L"),
        calc_param("max_thrust", "N", "C_v (K_MC V_max)^2"),
        calc_param("K_force_equivalent", "N/m", "force gain matching the PD gain K at the trim velocity"),
    )

    @staticmethod
    def make_model(params):
        return ControllerModel.from_dict(params)
