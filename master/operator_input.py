"""A person's input as the master's 1 kHz target: bounded speed and acceleration, no step, held on loss.

Input samples u_j (a target position from the operator console, common/console/) arrive at the browser's
rate, irregularly; the master offers each to the filter in the tick it drains it. The goal is the newest
sample, clamped to the soft limits [lo, hi] (before any sample: the start position x_0), and the pointer's
speed is taken from the browser's own event times tb over at least B = 30 ms (a shorter base makes a
speed of a pixel's noise):

    g   = clamp(u_j, lo, hi)
    v_g = clamp((u_j - u_i) / (tb_j - tb_i), -v_max, v_max)   u_i the newest earlier sample with tb_j - tb_i >= B
                                                             (0 if there is none within 150 ms)

The samples taken are one console's (its process's epoch, common/console/bridge.py), numbered by it: a sample
not numbered above the last one taken is stale. Another console's samples are refused while the current one's
input is live; once it is lost (below), the next console to send is taken, its numbering from the start.

Per master tick k (period T):

    input lost    no sample for more than input_timeout_s: v_g = 0, g = x + v |v| / (2 a_max) (a soft stop
                  at the braking distance; the target then rests there until input returns)
    e             = g - x
    v*            = clamp(v_g + sign(e) min(sqrt((a_max T / 2)^2 + 2 a_max |e|) - a_max T / 2, |e| / T),
                          -v_max, v_max)
                    (the discrete braking curve: with v_g = 0, moving v* T this period, then braking at
                    a_max, covers v* T + v* (v* - a_max T) / (2 a_max) <= |e|: the target does not
                    overshoot a goal at rest; v_g carries it at the pointer's speed, so that it does not
                    brake to rest between two samples of a steady drag)
    v[k]          = v[k-1] + clamp(v* - v[k-1], -a_max T, a_max T)
    x[k]          = x[k-1] + v[k] T,   a[k] = (v[k] - v[k-1]) / T

so |v| <= v_max and |a| <= a_max at every tick, and x never jumps. The filter is deterministic in the
samples (with their browser times) and the ticks they were offered at: a recorded trace (tick, sample)
replayed in the lockstep simulator gives the same target series, bit for bit (``teleop sim
--operator-trace``).

:class:`LiveTarget` makes the filter a reference generator (master/reference.Reference):
position(t) = x[k] + v[k] (t - t_k), velocity(t) = v[k] + a[k] (t - t_k), for the master's reference
(master.kind = "reference", inside master/reference.AlignedStart: when the master re-anchors on the slave,
after an e-stop or a lost link, its reference blends from the slave's position into the target, while the
target itself never depends on the slave) or the operator's intention (master.kind = "device": the hand's
spring then pulls the simulated device toward it). Nothing here reads a clock or a socket.
"""

from __future__ import annotations

import math

from typing import Final

from common.messages import OperatorSample
from master.reference import Reference
from common.params.ticks import at_least_one_tick

SPEED_BASE_MS: Final = 30.0  # B: the shortest time base of the pointer's speed
MAX_SPEED_GAP_MS: Final = 150.0  # no earlier sample within this: no pointer speed (v_g = 0)
HISTORY: Final = 32  # samples kept for the speed's base (at 500 samples/s, 64 ms)


def braking_speed(distance_m: float, a_max: float, period_s: float) -> float:
    """The speed v* from which moving v* T this period and then braking at a_max stops within ``distance_m``
    (the module docstring's discrete braking curve; 0 for a distance at or below 0), and in the last
    micrometres the speed that lands in one period (the curve alone would ring about the goal)."""
    if distance_m <= 0.0:
        return 0.0
    half = 0.5 * a_max * period_s
    v = math.sqrt(half * half + 2.0 * a_max * distance_m) - half
    return distance_m / period_s if v * period_s > distance_m else v


class OperatorInputFilter:
    __slots__ = ("period_s", "v_max", "a_max", "lo", "hi", "timeout_ticks", "position_m", "velocity_m_per_s",
                 "acceleration_m_per_s2", "goal_m", "goal_velocity_m_per_s", "last_n", "last_input_tick", "lost",
                 "samples", "clamped", "stale", "losses", "_offered", "_tb", "_u", "_head", "_count", "epoch",
                 "foreign", "consoles")

    def __init__(self, period_s: float, max_speed_m_per_s: float, max_acceleration_m_per_s2: float,
                 input_timeout_s: float, soft_min_m: float, soft_max_m: float, initial_position_m: float):
        self.period_s = period_s
        self.v_max = max_speed_m_per_s
        self.a_max = max_acceleration_m_per_s2
        self.lo, self.hi = soft_min_m, soft_max_m
        self.timeout_ticks = at_least_one_tick(input_timeout_s, period_s)
        self.position_m = initial_position_m
        self.velocity_m_per_s = 0.0
        self.acceleration_m_per_s2 = 0.0
        self.goal_m = initial_position_m  # g
        self.goal_velocity_m_per_s = 0.0  # v_g
        self.last_n = -1
        self.last_input_tick = -1  # no input yet: held at the start position, not "lost"
        self.lost = False
        self.samples = 0  # taken
        self.clamped = 0  # outside the range [lo, hi], clamped
        self.stale = 0  # older than one already taken (n not above the last)
        self.losses = 0  # times the input was lost (a soft stop)
        self.epoch = 0  # the console whose samples are taken (its process's epoch; 0 before the first)
        self.foreign = 0  # samples of another console, refused while this one's input is live
        self.consoles = 0  # consoles taken: a console started again (a new epoch) is taken once the input is lost
        self._offered = False
        self._tb: list[float] = [0.0] * HISTORY  # the recent samples' browser times and goals (a ring)
        self._u: list[float] = [0.0] * HISTORY
        self._head = 0
        self._count = 0

    def offer(self, sample: OperatorSample) -> bool:
        """A sample drained this tick; False (counted) if not newer than the last one taken, or from another
        console while the current one's input is live."""
        if sample.epoch != self.epoch:
            if self.epoch != 0 and not self.lost:
                self.foreign += 1
                return False
            self.epoch = sample.epoch  # the first console, or a new one after the last one's input was lost
            self.last_n = -1
            self.consoles += 1
        if sample.n <= self.last_n:
            self.stale += 1
            return False
        self.last_n = sample.n
        u = sample.target_m
        if u < self.lo or u > self.hi:
            self.clamped += 1
            u = self.lo if u < self.lo else self.hi
        tb = sample.browser_time_ms
        vg = 0.0
        for j in range(1, self._count + 1):  # the newest earlier sample at least B before this one
            i = (self._head - j) % HISTORY
            dt = tb - self._tb[i]
            if dt >= SPEED_BASE_MS:
                if dt <= MAX_SPEED_GAP_MS:
                    vg = (u - self._u[i]) * 1e3 / dt
                    vg = self.v_max if vg > self.v_max else (-self.v_max if vg < -self.v_max else vg)
                break
        self._tb[self._head], self._u[self._head] = tb, u
        self._head = (self._head + 1) % HISTORY
        self._count = min(self._count + 1, HISTORY)
        self.goal_m, self.goal_velocity_m_per_s = u, vg
        self.samples += 1
        self._offered = True
        return True

    def update(self, tick: int) -> float:
        """One period: the target x[k] (position_m; velocity_m_per_s, acceleration_m_per_s2 beside it)."""
        T, a_max = self.period_s, self.a_max
        x, v = self.position_m, self.velocity_m_per_s
        if self._offered:
            self._offered = False
            self.last_input_tick = tick
            self.lost = False
        elif self.last_input_tick >= 0 and not self.lost and tick - self.last_input_tick > self.timeout_ticks:
            self.lost = True
            self.losses += 1
            self.goal_velocity_m_per_s = 0.0
            self._count = 0  # the speed starts afresh when input returns
            g = x + v * abs(v) / (2.0 * a_max)
            self.goal_m = self.lo if g < self.lo else (self.hi if g > self.hi else g)
        e = self.goal_m - x
        curve = braking_speed(abs(e), a_max, T)
        v_star = self.goal_velocity_m_per_s + (curve if e > 0.0 else -curve)
        v_star = self.v_max if v_star > self.v_max else (-self.v_max if v_star < -self.v_max else v_star)
        # the range's ends are goals at rest too: the pointer's speed must not carry the target past them
        cap = braking_speed(self.hi - x, a_max, T)
        if v_star > cap:
            v_star = cap
        cap = braking_speed(x - self.lo, a_max, T)
        if v_star < -cap:
            v_star = -cap
        dv = v_star - v
        dv_max = a_max * T
        if dv > dv_max:
            dv = dv_max
        elif dv < -dv_max:
            dv = -dv_max
        v += dv
        self.position_m = x + v * T
        self.velocity_m_per_s = v
        self.acceleration_m_per_s2 = dv / T
        return self.position_m

    def counts(self) -> dict:
        return {"samples": self.samples, "clamped": self.clamped, "stale": self.stale, "losses": self.losses,
                "lost": self.lost, "foreign": self.foreign, "consoles": self.consoles}


class LiveTarget(Reference):
    """The filter as a reference generator; ``tick(k)`` (after the samples of tick k were offered) before the
    master node steps."""

    __slots__ = ("filter", "period_s", "_t")

    def __init__(self, input_filter: OperatorInputFilter):
        self.filter = input_filter
        self.period_s = input_filter.period_s
        self._t = 0.0

    def tick(self, k: int) -> None:
        self.filter.update(k)
        self._t = k * self.period_s

    def position(self, t: float) -> float:
        f = self.filter
        return f.position_m + f.velocity_m_per_s * (t - self._t)

    def velocity(self, t: float) -> float:
        f = self.filter
        return f.velocity_m_per_s + f.acceleration_m_per_s2 * (t - self._t)


OPERATOR_ROW: Final = ("target", "target_v", "input_lost")  # the station's row entries with a live target


def live_target(s) -> LiveTarget:
    """The operator's filter of scenario ``s`` (its ``[console]`` table, the slave's soft limits less
    ``console.limit_margin_m``), started at the
    device's position (master.kind = "device": the hand's intention) or the slave's (the master's reference)."""
    c, safety = s.console, s.safety
    x0 = s.master.device.initial_position_m if s.bilateral else s.plant.initial_position_m
    m = c.limit_margin_m
    return LiveTarget(OperatorInputFilter(s.run.period_s, c.max_speed_m_per_s, c.max_acceleration_m_per_s2,
                                          c.input_timeout_s, safety.soft_min_m + m, safety.soft_max_m - m, x0))
