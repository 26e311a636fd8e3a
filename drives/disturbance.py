"""External force on the slave besides the environment, as a function of time (opposes +x drive).

    none: 0;  step: F for t >= t0;  ramp: r (t - t0) for t >= t0;  sine: F sin(2 pi f (t - t0)) for t >= t0
"""

from __future__ import annotations

import math

from common.params.environment import DisturbanceParams
from drives.load import Load


class ExternalForce(Load):
    """The scenario's disturbance: the load's time-dependent part (drives/load.py)."""

    __slots__ = ("kind", "amplitude_n", "rate", "omega", "t0")

    def __init__(self, p: DisturbanceParams):
        self.kind = p.kind
        self.amplitude_n = p.force_n  # F (step, sine)
        self.rate = p.rate_n_per_s
        self.omega = 2.0 * math.pi * p.frequency_hz
        self.t0 = p.start_s

    def at(self, t_s: float) -> float:
        kind = self.kind
        if kind == "none" or t_s < self.t0:
            return 0.0
        if kind == "step":
            return self.amplitude_n
        if kind == "ramp":
            return self.rate * (t_s - self.t0)
        return self.amplitude_n * math.sin(self.omega * (t_s - self.t0))
