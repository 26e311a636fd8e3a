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

Re-join (``align(t, x_0)``: the master anchors its model on the slave at the start and when it re-joins the slave
after an e-stop or a lost link). The hand may have carried the switched-off device far from the resting slave,
and a step of the reference would send the slave after the device at its speed limit. From x_0 the reference
is instead a target that catches up with the device: the console's filter (master/operator_input.py,
``OperatorInputFilter``: bounded speed and acceleration, the console's (console.max_speed_m_per_s,
console.max_acceleration_m_per_s2: a slower catch-up would not catch a hand that keeps moving), the braking curve,
within the slave's soft limits less console.limit_margin_m) with the device's position and velocity as its goal
each tick, until it is within
REJOIN_TOLERANCE_M of the device at the device's speed (within one period's acceleration); the device itself from
then on. It moves from the anchor toward the device without a jump; a device that comes toward it may be passed by
the braking distance of their speed difference before it turns. The ends of its range (the soft limits) are braked
for, never passed. An anchor where the device is (the usual start) is the device at once.

The wall the slave reported (``update(..., wall_m)``: the environment model's wall x_w the master received, the
contact side x > x_w) bounds the catch-up: with x_0 the anchor and x_e the device,

    goal = min(x_e, max(x_w, x_0)),    and max(x_w, x_0) the upper end of its range while it catches up

(braked for as a soft limit is, so a target moving in comes to rest at the wall, not past it; a wall that appears
or moves out behind the target, a first model arriving late, is passed by its braking distance and then returned
to), so a re-join does not carry the slave into its environment after a device the hand left inside the wall (the
device switched off during an e-stop, say): the slave re-joins up to the wall, or holds the contact it rested in
(neither further in nor out of it), and follows the device once the hand brings it out. ``held_ticks`` counts
the ticks the bound held the goal short of the device.

``position(t)`` / ``velocity(t)`` make it a reference generator for master/node.MasterNode, which asks
for x_r(t_k), v_r(t_k) and v_r(t_k + T): velocity(t) = v_r[k] + a_r[k] (t - t_k), so that
(velocity(t_k + T) - velocity(t_k)) / T = a_r[k]. Call ``update(t_k, x_e[k])`` before the master steps.
"""

from __future__ import annotations

import math

from typing import Final

from master.operator_input import OperatorInputFilter
from master.reference import Reference

REJOIN_TOLERANCE_M: Final = 1e-6  # the re-join ends this close to the device (a step of at most this)


class DeviceReference(Reference):
    __slots__ = ("_inv_t", "_w", "_t", "_x1", "_v1", "_n", "position_m", "velocity_m_per_s", "acceleration_m_per_s2",
                 "rejoin", "_catching", "_anchor_m", "_hi_m", "held_ticks")

    def __init__(self, period_s: float, acceleration_cutoff_rad_s: float, initial_position_m: float,
                 rejoin: OperatorInputFilter | None = None):
        """``rejoin``: the catch-up filter of a re-join (its bounds and range); None: the reference steps to the
        device at an anchor (as before there was a re-join)."""
        self._inv_t = 1.0 / period_s
        self._w = 1.0 - math.exp(-acceleration_cutoff_rad_s * period_s)
        self._t = 0.0
        self._x1 = initial_position_m
        self._v1 = 0.0
        self._n = 0
        self.position_m = initial_position_m
        self.velocity_m_per_s = 0.0
        self.acceleration_m_per_s2 = 0.0
        self.rejoin = rejoin
        self._catching: OperatorInputFilter | None = None  # the re-join filter while it catches up, else None
        self._anchor_m = initial_position_m  # x_0 of the re-join under way
        self._hi_m = rejoin.hi if rejoin is not None else math.inf  # the catch-up's range's upper end, no wall
        self.held_ticks = 0  # ticks a re-join's goal was held at the wall short of the device

    def align(self, t_s: float, position_m: float) -> None:
        """The node anchored on ``position_m``: catch up with the device from there (the module docstring)."""
        f = self.rejoin
        if f is None or position_m == self.position_m:
            self._catching = None
            return
        f.position_m, f.velocity_m_per_s, f.acceleration_m_per_s2 = position_m, 0.0, 0.0
        f.goal_m, f.goal_velocity_m_per_s = self.position_m, self.velocity_m_per_s
        f.hi = self._hi_m
        self._anchor_m = position_m
        self._catching = f

    def update(self, t_s: float, position_encoder_m: float, periods: int = 1, wall_m: float = math.inf) -> None:
        """``wall_m``: the wall the slave reported (inf: none), bounding a re-join's goal (the module docstring)."""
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
        f = self._catching
        if f is not None:
            bound = wall_m if wall_m > self._anchor_m else self._anchor_m
            # the bound is the end of the catch-up's range, braked for as a soft limit is (a target moving in
            # does not overshoot it); one that appears or moves behind the target (a first model arriving late)
            # stops it moving further in, after its braking distance, and the goal then brings it back to the wall
            hi = bound if bound > f.position_m else f.position_m
            f.hi = hi if hi < self._hi_m else self._hi_m
            if x > bound:  # the device inside the wall: the goal waits at it
                f.goal_m, f.goal_velocity_m_per_s = bound, 0.0
                self.held_ticks += periods
            else:
                f.goal_m, f.goal_velocity_m_per_s = x, v
            for _ in range(periods):
                f.update(0)  # (the tick only times out offered input, which a re-join has none of)
            if (abs(f.position_m - x) <= REJOIN_TOLERANCE_M
                    and abs(f.velocity_m_per_s - v) <= f.a_max * f.period_s):
                self._catching = None  # caught up: the device itself from here on
                f.hi = self._hi_m

    def position(self, t_s: float) -> float:
        f = self._catching
        if f is not None:
            return f.position_m + f.velocity_m_per_s * (t_s - self._t)
        return self.position_m

    def velocity(self, t_s: float) -> float:
        f = self._catching
        if f is not None:
            return f.velocity_m_per_s + f.acceleration_m_per_s2 * (t_s - self._t)
        return self.velocity_m_per_s + self.acceleration_m_per_s2 * (t_s - self._t)
