"""Limits on the setpoint path of the slave: the feed-forward current and the virtual slave (the SMC's setpoint).

With the ``[safety]`` table (common/params/safety.py), a_max = setpoint_acceleration_max:

    feed-forward     |i_c| <= a_n a_max / K_n: a command's current accelerates the nominal model by at most a_max
    acceleration     a re-anchor may change the virtual slave's velocity by at most a_max T from what its own
                     integration gave (a master whose model jumps about cannot jerk the motor)
    position         soft_min <= x_vir <= soft_max
    speed            |v_vir| <= v_sp,max
    braking curve    toward a soft limit at distance d the speed stays stoppable at a_stop:
                     v_vir <= sqrt(2 a_stop (soft_max - x_vir)),  -v_vir <= sqrt(2 a_stop (x_vir - soft_min))

A clipped virtual slave carries no acceleration into its next period (its mean-velocity estimate
then equals its velocity). In normal operation nothing is clipped and the virtual slave is exactly
the paper's. ``active_ticks`` counts the consecutive periods in which a limit acted: a master that
keeps asking for what the slave may not do is a fault (the supervisor trips ``setpoint_limit``);
the measured-value monitors (slave/monitor.py) stand behind all of this.
"""

from __future__ import annotations

import math

from common.nominal import NominalDoubleIntegrator
from common.params.motion import NominalParams
from common.params.safety import SafetyParams


class SetpointLimits:
    __slots__ = ("lo", "hi", "v_max", "two_a", "dv_max", "i_ff_max", "ff_clipped", "setpoint_clipped",
                 "active_ticks", "_acted")

    def __init__(self, p: SafetyParams, nominal: NominalParams, period_s: float):
        self.lo, self.hi = p.soft_min_m, p.soft_max_m
        self.v_max = p.setpoint_speed_max_m_per_s
        self.two_a = 2.0 * p.stop_deceleration_m_per_s2
        self.dv_max = p.setpoint_acceleration_max_m_per_s2 * period_s
        self.i_ff_max = nominal.mass_kg * p.setpoint_acceleration_max_m_per_s2 / nominal.force_constant_n_per_a
        self.ff_clipped = 0  # commands whose feed-forward current was clipped
        self.setpoint_clipped = 0  # times the virtual slave was clipped
        self.active_ticks = 0  # consecutive ticks on which a limit acted
        self._acted = False

    def tick_done(self, periods: int = 1) -> None:
        """End of a control tick, ``periods`` after the last one: count them as limited or not (the limits act
        over a gap as over the tick that ends it)."""
        self.active_ticks = self.active_ticks + periods if self._acted else 0
        self._acted = False

    def feedforward(self, current_a: float) -> float:
        m = self.i_ff_max
        if current_a > m:
            self.ff_clipped += 1
            self._acted = True
            return m
        if current_a < -m:
            self.ff_clipped += 1
            self._acted = True
            return -m
        return current_a

    def admit(self, virtual: NominalDoubleIntegrator, v_before: float) -> bool:
        """After a re-anchor: the velocity change bounded by a_max T, then the box (:meth:`clip`)."""
        v = virtual.velocity_m_per_s
        dv = v - v_before
        if dv > self.dv_max or dv < -self.dv_max:
            virtual.velocity_m_per_s = v_before + (self.dv_max if dv > 0 else -self.dv_max)
            virtual.last_acceleration_m_per_s2 = 0.0
            self.setpoint_clipped += 1
            self._acted = True
            self.clip(virtual)
            return True
        return self.clip(virtual)

    def clip(self, virtual: NominalDoubleIntegrator) -> bool:
        """Bring the virtual slave inside the position, speed and braking-curve limits; True if it had to be moved."""
        x, v = virtual.position_m, virtual.velocity_m_per_s
        lo, hi = self.lo, self.hi
        if lo <= x <= hi and -self.v_max <= v <= self.v_max:
            if v > 0.0:
                if v * v <= self.two_a * (hi - x):
                    return False
            elif v < 0.0:
                if v * v <= self.two_a * (x - lo):
                    return False
            else:
                return False
        x = lo if x < lo else (hi if x > hi else x)
        v = self.v_max if v > self.v_max else (-self.v_max if v < -self.v_max else v)
        if v > 0.0:
            v = min(v, math.sqrt(self.two_a * (hi - x)))
        elif v < 0.0:
            v = max(v, -math.sqrt(self.two_a * (x - lo)))
        virtual.set_state(x, v)
        virtual.last_acceleration_m_per_s2 = 0.0
        self.setpoint_clipped += 1
        self._acted = True
        return True

    def box(self, x_m: float) -> float:
        """A position brought inside the soft limits."""
        return self.lo if x_m < self.lo else (self.hi if x_m > self.hi else x_m)
