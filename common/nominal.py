"""Nominal double integrator a_n q'' = K_n i (eq. 2 with tau_dis = 0), exact under zero-order hold.

    q[k+1] = q[k] + T q'[k] + (T^2 / 2) a[k],   q'[k+1] = q'[k] + T a[k],   a[k] = K_n i[k] / a_n

The master's predictor model and the slave's virtual slave are both this object, so that with the
same commands they produce bit-identical trajectories.
"""

from __future__ import annotations


class NominalDoubleIntegrator:
    __slots__ = ("position_m", "velocity_m_per_s", "last_acceleration_m_per_s2", "_gain", "_t", "_half_t2")

    def __init__(self, mass_kg: float, force_constant_n_per_a: float, period_s: float, position_m: float = 0.0):
        self._gain = force_constant_n_per_a / mass_kg
        self._t = period_s
        self._half_t2 = 0.5 * period_s * period_s
        self.position_m = position_m
        self.velocity_m_per_s = 0.0
        self.last_acceleration_m_per_s2 = 0.0

    def step(self, current_a: float) -> None:
        a = self._gain * current_a
        self.position_m += self._t * self.velocity_m_per_s + self._half_t2 * a
        self.velocity_m_per_s += self._t * a
        self.last_acceleration_m_per_s2 = a

    def set_state(self, position_m: float, velocity_m_per_s: float) -> None:
        self.position_m = position_m
        self.velocity_m_per_s = velocity_m_per_s

    @property
    def mean_velocity_m_per_s(self) -> float:
        """Average velocity over the last period, (q[k] - q[k-1]) / T: what a backward difference of
        the position measures, so it compares like with like against an encoder velocity."""
        return self.velocity_m_per_s - 0.5 * self._t * self.last_acceleration_m_per_s2
