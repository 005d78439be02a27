"""pythonfmu slave of the thruster unit (thin: the physics is in physics.py).

The default input ``voltage`` = 5 V (20 Hz, Tss = 0.98 N) so that a bare
``fmpy simulate Thruster.fmu`` shows the settling from rest (95 % after
3 tau*/f = 57 ms) and the slug pulsation; examples/thruster_input.csv steps it.
"""
from ..common.glue import VrtSlave, bool_param, calc_param, int_param, real_input, real_output, real_param
from .physics import ThrusterModel, ThrusterParams

_P = ThrusterParams()
_V = ("voltage",)


class Thruster(VrtSlave):
    DESCRIPTION = ("Bidirectional vortex-ring thruster pair (Krieg & Mohseni 2010, eqs. 1-5): "
                   "Tss = C_v f^2, f = K_MC min(|V|, V_max), lag in normalized time t* = t f, "
                   "slug-model pulsation; exact over any communication step")
    DEFAULT_EXPERIMENT = (0.0, 1.0, 1e-3)  # fmpy caps a run at 1000 output steps: 1 ms steps
    SPEC = (
        real_param("rho", _P.rho, "kg/m3", "water density"),
        real_param("nozzle_diameter", _P.nozzle_diameter, "m", "nozzle (jet) diameter D"),
        real_param("stroke_ratio", _P.stroke_ratio, "1", "stroke ratio L/D of the expelled slug (paper: about 5)"),
        real_param("tau_star", _P.tau_star, "1", "lag time constant in pulsation periods, tau = tau*/f (eq. 3)"),
        real_param("eta", _P.eta, "1", "pulsation peak-to-mean ratio (slug, >= 2) or amplitude ratio (eq. 5)"),
        real_param("K_MC", _P.K_MC, "Hz/V", "motor-controller gain: pulsation frequency per volt"),
        real_param("V_max", _P.V_max, "V", "|voltage| saturates here (slug-model limit)"),
        bool_param("pulsation", _P.pulsation, "include the pulsation mode (false: thrust = mean thrust)"),
        int_param("waveform", _P.waveform, "pulsation form: 0 = slug (non-negative, default), "
                  "1 = paper eq. 5 as printed (Tbar + eta Tss sin phi, pulls to -3 Tss)"),
        bool_param("start_steady", _P.start_steady,
                   "start at the steady state of the initial voltage instead of at rest"),
        real_input("voltage", 5.0, "V", "motor-controller voltage, held over the step; "
                   "sign selects the thruster of the pair (+: pushes along +x)"),
        real_output("thrust", "N", "instantaneous net thrust along +x at the end of the step",
                    depends=_V),
        real_output("mean_thrust", "N", "net mean (dc) thrust Tbar along +x (eqs. 2-3)"),
        real_output("steady_thrust", "N", "signed steady thrust sign(V) C_v f^2 (eq. 1)", depends=_V),
        real_output("frequency", "Hz", "commanded pulsation frequency K_MC min(|V|, V_max) >= 0",
                    depends=_V),
        real_output("thrust_step_average", "N",
                    "net thrust averaged over the last step (its exact impulse / step size)"),
        real_output("impulse", "N.s", "net impulse delivered since the start"),
        real_output("saturated", "1", "1 when |voltage| >= V_max (at the voltage limit), else 0", depends=_V),
        real_output("direction", "1", "sign of the voltage: +1, 0, -1", depends=_V),
        calc_param("C_v", "N/Hz2", "slug-model thrust coefficient rho pi^3/16 L^2 D^2 (eq. 1)"),
        calc_param("stroke_length", "m", "stroke length L = stroke_ratio * nozzle_diameter"),
        calc_param("max_thrust", "N", "largest steady thrust C_v (K_MC V_max)^2"),
    )

    @staticmethod
    def make_model(params):
        return ThrusterModel.from_dict(params)


__all__ = ["Thruster"]
