"""pythonfmu slave of the ocean unit (thin: the physics is in physics.py)."""
from ..common.glue import VrtSlave, calc_param, int_param, real_output, real_param
from .physics import OceanModel, OceanParams

_P = OceanParams()


class Ocean(VrtSlave):
    DESCRIPTION = ("Ocean current: horizontal orbital velocity at a depth below a Pierson-Moskowitz sea "
                   "(Krieg & Mohseni 2010, eq. 19; A = 8.1e-3 g^2, B = 0.74 (g/U)^4) plus a mean current, "
                   "random-phase synthesis deterministic for a seed and independent of the step; "
                   "or a constant or single-sine current")
    DEFAULT_EXPERIMENT = (0.0, 600.0, 0.1)
    SPEC = (
        int_param("mode", _P.mode, "current model: 0 = Pierson-Moskowitz waves + mean_current, "
                  "1 = constant mean_current, 2 = mean_current + sine_amplitude sin(sine_omega t)"),
        real_param("wind_speed", _P.wind_speed, "m/s", "wind speed U at 19.5 m above the surface (PM spectrum)"),
        real_param("depth", _P.depth, "m", "depth of the vehicle below the mean surface (>= 0); "
                   "the orbital velocity decays as exp(-w^2 depth/g)"),
        real_param("mean_current", _P.mean_current, "m/s", "steady current along +x added in every mode"),
        int_param("seed", _P.seed, "seed of the random frequencies and phases (numpy PCG64), >= 0"),
        int_param("n_components", _P.n_components, "number of wave components (equal bins in "
                  "[omega_min, omega_max], one jittered frequency per bin)"),
        real_param("omega_min", _P.omega_min, "rad/s", "lower end of the synthesized band"),
        real_param("omega_max", _P.omega_max, "rad/s", "upper end of the synthesized band"),
        real_param("sine_amplitude", _P.sine_amplitude, "m/s", "amplitude of the single-sine current (mode 2)"),
        real_param("sine_omega", _P.sine_omega, "rad/s", "angular frequency of the single-sine current (mode 2)"),
        real_output("current_velocity", "m/s", "water velocity along +x (inertial) at the vehicle's depth, "
                    "at the end of the step"),
        real_output("current_acceleration", "m/s2", "exact time derivative of current_velocity"),
        real_output("surface_elevation", "m", "sea-surface elevation above the vehicle "
                    "(waves travel along +x; PM mode only, else 0)"),
        calc_param("current_std", "m/s", "standard deviation of the current about its mean: sqrt of the "
                   "integral of the velocity spectrum over all frequencies (mode 2: amplitude/sqrt 2)"),
        calc_param("current_acceleration_std", "m/s2", "standard deviation of current_acceleration "
                   "(over the synthesized band)"),
        calc_param("band_energy_fraction", "1", "fraction of the velocity spectrum's energy inside "
                   "[omega_min, omega_max], i.e. synthesized"),
        calc_param("peak_omega", "rad/s", "peak of the PM elevation spectrum (4B/5)^(1/4) = 0.877 g/U "
                   "(mode 2: sine_omega)"),
        calc_param("velocity_peak_omega", "rad/s", "peak of the orbital-velocity spectrum at depth "
                   "(mode 2: sine_omega)"),
        calc_param("significant_wave_height", "m", "H_s = 4 sqrt(m0) = 0.21 U^2/g (PM mode, else 0)"),
    )

    @staticmethod
    def make_model(params):
        return OceanModel.from_dict(params)
