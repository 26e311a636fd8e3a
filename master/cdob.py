"""Communication disturbance observer on the master (Fig. 3, eq. 6-8).

    tau_nw(t)   = K_n i_c(t) - a_n q''_s(t - D_m)                              (6)
    dq'_s(t)    = (1 / a_n) int G tau_nw,   G = g_c / (s + g_c)                 (7)
    q'^_s(t)    = q'_s(t - D_m) + dq'_s(t)                                      (8)

G commutes with the integral, and (1 / a_n) int K_n i_c is the master's nominal model velocity
q'_n (common.nominal), so (7) is dq'_s = G (q'_n - q'_s(t - D_m)): the CDOB blends the nominal model
(below g_c) with the delayed measurement (above g_c),

    q'^_s = G q'_n + (1 - G) q'_s(t - D_m),   q^_s = G q_n + (1 - G) q_s(t - D_m)

the position being the same construction one integral up (the "modified CDOB" that also predicts
position). Computed in this integrated form the estimate needs no differentiation of the quantised,
delayed velocity, and a missing or repeated slave sample cannot accumulate into a drift. A
disturbance that moves the slave off its nominal response is lumped into tau_nw and removed with the
delay: at low frequency q'^_s = q'_n, blind to it (eq. 13). G is discretised by backward Euler,
y[k] = y[k-1] + (g_c T / (1 + g_c T)) (u[k] - y[k-1]), which keeps the continuous DC lag 1 / g_c.
"""

from __future__ import annotations


class CommunicationDisturbanceObserver:
    __slots__ = ("gamma", "_dx", "_dv", "position_m", "velocity_m_per_s")

    def __init__(self, cutoff_rad_s: float, period_s: float):
        gt = cutoff_rad_s * period_s
        self.gamma = gt / (1.0 + gt)
        self._dx = 0.0  # G (q_n - q_d): the position correction
        self._dv = 0.0  # G (q'_n - q'_d): dq'_s of eq. (7)
        self.position_m = 0.0
        self.velocity_m_per_s = 0.0

    def update(self, model_x: float, model_v: float, delayed_x: float, delayed_v: float) -> tuple[float, float]:
        g = self.gamma
        self._dx += g * (model_x - delayed_x - self._dx)
        self._dv += g * (model_v - delayed_v - self._dv)
        self.position_m = delayed_x + self._dx
        self.velocity_m_per_s = delayed_v + self._dv
        return self.position_m, self.velocity_m_per_s
