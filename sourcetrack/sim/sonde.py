"""A multi-parameter sonde: reads the plume frame in force at the boat's position."""

from __future__ import annotations

import numpy as np

from sourcetrack.config import SondeSettings as SondeConfig
from sourcetrack.sim.backends import ConcentrationField


class SondeReader:
    """Reads the field at the boat, adds optional noise, clips at 0."""

    def __init__(self, config: SondeConfig, plume: ConcentrationField,
                 rng: np.random.Generator) -> None:
        self.cfg = config
        self.plume = plume
        self.rng = rng

    def read(self, time_s: float, x_m: float, y_m: float) -> float:
        """Concentration (kg/m³) at a point and time, with optional noise, clipped at 0."""
        c = self.plume.sample(time_s, x_m, y_m, self.cfg.sampling)
        if self.cfg.noise_std > 0.0:
            c += float(self.rng.normal(0.0, self.cfg.noise_std))
        return max(c, 0.0)
