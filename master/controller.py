"""Master position controller in acceleration units, acting on the CDOB's slave estimate.

    a_ref = ff * a_r + kp (x_r - x^_s) + kd (v_r - v^_s)
    i_c   = sat((a_n / K_n) a_ref)                       (eq. 2 inverted on the nominal plant)
"""

from __future__ import annotations

from common.params.control import ControllerParams


class PositionController:
    __slots__ = ("kp", "kd", "ff", "scale", "limit")

    def __init__(self, p: ControllerParams, mass_kg: float, force_constant_n_per_a: float, current_limit_a: float):
        self.kp, self.kd = p.kp, p.kd
        self.ff = 1.0 if p.feedforward else 0.0
        self.scale = mass_kg / force_constant_n_per_a
        self.limit = current_limit_a

    def current(self, x_r: float, v_r: float, a_r: float, x_hat: float, v_hat: float) -> float:
        i = self.scale * (self.ff * a_r + self.kp * (x_r - x_hat) + self.kd * (v_r - v_hat))
        lim = self.limit
        return lim if i > lim else (-lim if i < -lim else i)
