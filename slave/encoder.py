"""Incremental encoder and the velocity estimate taken from it.

    x_enc[k] = r * floor(x[k] / r + 1/2)              (resolution r; r = 0: ideal)
    v_est[k] = (x_enc[k] - x_enc[k-1]) / T            (backward difference: the mean velocity over
                                                      the last period, up to one count / T of noise)
"""

from __future__ import annotations

import math


class Encoder:
    __slots__ = ("resolution_m", "_inv")

    def __init__(self, resolution_m: float):
        self.resolution_m = resolution_m
        self._inv = 1.0 / resolution_m if resolution_m > 0 else 0.0

    def read(self, x_m: float) -> float:
        if self._inv == 0.0:
            return x_m
        return math.floor(x_m * self._inv + 0.5) * self.resolution_m


class BackwardDifference:
    __slots__ = ("_prev", "_inv_t", "value")

    def __init__(self, period_s: float, initial_m: float):
        self._prev = initial_m
        self._inv_t = 1.0 / period_s
        self.value = 0.0

    def update(self, x_m: float) -> float:
        self.value = (x_m - self._prev) * self._inv_t
        self._prev = x_m
        return self.value
