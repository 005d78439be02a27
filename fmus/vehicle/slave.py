"""pythonfmu slave of the vehicle unit (thin: the physics is in physics.py)."""
from ..common.glue import VrtSlave, calc_param, real_input, real_output, real_param
from .physics import VehicleModel, VehicleParams

_P = VehicleParams()


class Vehicle(VrtSlave):
    DESCRIPTION = ("1-DOF drag vehicle M x'' = T - C_d v_r|v_r|, v_r = x' - u_c "
                   "(Krieg & Mohseni 2010, eq. 9), integrated exactly over each step")
    DEFAULT_EXPERIMENT = (0.0, 20.0, 0.01)
    SPEC = (
        real_param("mass", _P.mass, "kg", "vehicle mass including added mass (default rho*pi*d^3, Sec. V-B)"),
        real_param("rho", _P.rho, "kg/m3", "water density"),
        real_param("diameter", _P.diameter, "m", "cylinder diameter d"),
        real_param("aspect_ratio", _P.aspect_ratio, "1", "cylinder length / diameter (sigma)"),
        real_param("drag_coefficient", _P.drag_coefficient, "1", "cross-flow drag coefficient C_D"),
        real_param("x0", _P.x0, "m", "initial position"),
        real_param("v0", _P.v0, "m/s", "initial velocity (inertial)"),
        real_param("inertia_coefficient", _P.inertia_coefficient, "1",
                   "C_m of the current's inertia force C_m rho V a_c (Morison; 0 = eq. 9 as printed, 2 = cylinder)"),
        real_input("thrust", 0.98, "N", "thrust on the vehicle along +x, held over the step; default: the default "
                   "thruster's mean thrust at 20 Hz, so a bare `fmpy simulate` shows the approach to terminal velocity "
                   "(connect the thruster's step-averaged thrust for the exact impulse)"),
        real_input("current_velocity", 0.0, "m/s", "water velocity along +x (inertial), held over the step"),
        real_input("current_acceleration", 0.0, "m/s2",
                   "water acceleration along +x, held over the step (used only when inertia_coefficient > 0)"),
        real_output("position", "m", "vehicle position x"),
        real_output("velocity", "m/s", "vehicle velocity x' (inertial)"),
        real_output("acceleration", "m/s2", "x'' = (T + C_m rho V a_c - C_d v_r|v_r|)/M at the end of the step",
                    depends=("thrust", "current_velocity", "current_acceleration")),
        real_output("relative_velocity", "m/s", "v_r = x' - u_c, velocity relative to the water",
                    depends=("current_velocity",)),
        real_output("drag_force", "N", "hydrodynamic drag -C_d v_r|v_r|", depends=("current_velocity",)),
        calc_param("drag_constant", "kg/m", "C_d = 1/2 rho sigma d^2 C_D"),
        calc_param("displaced_volume", "m3", "V = pi d^2/4 * sigma d"),
    )

    @staticmethod
    def make_model(params):
        return VehicleModel.from_dict(params)
