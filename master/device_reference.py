"""The master device's measured motion as the master's reference (issue 12, item 1: "the slave follows
the device's measured position").

At master tick k, with the device's encoder position x_e[k]:

    x_r[k] = x_e[k]                                          (no lag: the reference is the measurement)
    v_r[k] = (x_e[k] - x_e[k-n]) / (n T)                     (backward difference, common/velocity.py; n = 1
                                                              but after n - 1 ticks not run)
    a_r[k] = a_r[k-1] + w (a_raw[k] - a_r[k-1]),  a_raw[k] = (v_r[k] - v_r[k-n]) / (n T),  w = 1 - exp(-g_a T)

The acceleration is only the feed-forward of the master's PD (master/controller.py): its lag costs
about (1 / g_a) x jerk / kp of tracking (about 10 um on the paper's sine at g_a = 500 rad/s), its
quantisation noise is low-passed by the PD loop, so a first-order filter suffices.

``position(t)`` / ``velocity(t)`` make it a reference generator for master/node.MasterNode, which asks
for x_r(t_k), v_r(t_k) and v_r(t_k + T): velocity(t) = v_r[k] + a_r[k] (t - t_k), so that
(velocity(t_k + T) - velocity(t_k)) / T = a_r[k]. Call ``update(t_k, x_e[k])`` before the master steps.
"""

from __future__ import annotations

import math

from master.reference import Reference


class DeviceReference(Reference):
    __slots__ = ("_inv_t", "_w", "_t", "_x1", "_v1", "_n", "position_m", "velocity_m_per_s", "acceleration_m_per_s2")

    def __init__(self, period_s: float, acceleration_cutoff_rad_s: float, initial_position_m: float):
        self._inv_t = 1.0 / period_s
        self._w = 1.0 - math.exp(-acceleration_cutoff_rad_s * period_s)
        self._t = 0.0
        self._x1 = initial_position_m
        self._v1 = 0.0
        self._n = 0
        self.position_m = initial_position_m
        self.velocity_m_per_s = 0.0
        self.acceleration_m_per_s2 = 0.0

    def update(self, t_s: float, position_encoder_m: float, periods: int = 1) -> None:
        x = position_encoder_m
        inv = self._inv_t if periods == 1 else self._inv_t / periods
        v = (x - self._x1) * inv if self._n >= 1 else 0.0
        if self._n >= 2:
            self.acceleration_m_per_s2 += self._w * ((v - self._v1) * inv - self.acceleration_m_per_s2)
        self._n += 1
        self._x1, self._v1 = x, v
        self._t = t_s
        self.position_m = x
        self.velocity_m_per_s = v

    def position(self, t_s: float) -> float:
        return self.position_m

    def velocity(self, t_s: float) -> float:
        return self.velocity_m_per_s + self.acceleration_m_per_s2 * (t_s - self._t)
