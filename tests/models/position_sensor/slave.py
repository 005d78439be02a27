"""pythonfmu slave of the noisy position sensor (thin: the physics is in physics.py)."""
from ..common.glue import VrtSlave, int_param, real_input, real_output, real_param
from .physics import SensorModel, SensorParams

_P = SensorParams()


class PositionSensor(VrtSlave):
    DESCRIPTION = "Position sensor: the position plus white Gaussian noise (seeded, held over each step)"
    DEFAULT_EXPERIMENT = (0.0, 1.0, 0.01)
    SPEC = (
        real_param("noise_level", _P.noise_level, "m", "standard deviation of the measurement noise"),
        int_param("seed", _P.seed, "seed of the noise sequence (numpy PCG64), >= 0"),
        real_input("position", 0.0, "m", "true position"),
        real_output("measured_position", "m", "position + noise_level * n_k", depends=("position",)),
        real_output("noise", "m", "the noise added this step, noise_level * n_k"),
    )

    @staticmethod
    def make_model(params):
        return SensorModel.from_dict(params)
