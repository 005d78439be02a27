"""A position sensor with additive white Gaussian noise, held over each step.

measured_position = position + noise_level * n_k, with n_k ~ N(0, 1) drawn once per step from a
numpy PCG64 generator seeded by ``seed`` (the same seed gives the same noise sequence, whatever
the step); n_0 is drawn at initialisation.  Numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict

import numpy as np


@dataclass
class SensorParams:
    noise_level: float = 0.001  # m, standard deviation of the noise
    seed: int = 0


class SensorModel:
    OUTPUTS = ("measured_position", "noise")

    def __init__(self, params: SensorParams):
        self.p = params
        self._rng = np.random.Generator(np.random.PCG64(max(int(params.seed), 0)))
        self._n = 0.0

    @classmethod
    def from_dict(cls, d) -> "SensorModel":
        return cls(SensorParams(noise_level=float(d.get("noise_level", 0.001)), seed=int(d.get("seed", 0))))

    def validate(self):
        if not (math.isfinite(self.p.noise_level) and self.p.noise_level >= 0.0):
            raise ValueError(f"'noise_level' = {self.p.noise_level!r} must be >= 0")
        if self.p.seed < 0:
            raise ValueError(f"'seed' = {self.p.seed!r} must be >= 0")

    def initialize(self, t0: float, inputs: Dict[str, float]):
        self._rng = np.random.Generator(np.random.PCG64(int(self.p.seed)))
        self._n = float(self._rng.standard_normal())

    def step(self, t: float, h: float, inputs: Dict[str, float]):
        self._n = float(self._rng.standard_normal())

    def output_list(self, inputs: Dict[str, float]) -> list:
        e = self.p.noise_level * self._n
        return [float(inputs["position"]) + e, e]

    def outputs(self, inputs: Dict[str, float]) -> Dict[str, float]:
        return dict(zip(self.OUTPUTS, self.output_list(inputs)))

    def derived(self) -> Dict[str, float]:
        return {}

    def get_state(self) -> dict:
        return {"n": self._n, "rng": self._rng.bit_generator.state}

    def set_state(self, state: dict):
        self._n = float(state["n"])
        self._rng.bit_generator.state = state["rng"]
