"""Safety monitors on the slave's measured values, independent of the setpoint path (IEC 61800-5-2 style).

Once per tick, with the encoder position x and velocity v of this tick, and the DOB's disturbance
estimate F^, the applied current I and the following error e = x_vir - x_enc (the SMC's input: the
virtual slave, the setpoint, minus the encoder) of the previous period:

    position_hard  x < soft_min - margin  or  x > soft_max + margin          -> torque off
    position       x + v |v| / (2 a_stop) beyond the soft limits plus half the margin: the axis, braked at
                   a_stop from now, would stop there (safely limited position, on the braking curve); the
                   stop it starts ends inside that, and the other half of the margin is the stop law's own
                   lag behind its ramp, so that a stop begun on the braking curve does not end in position_hard
    speed          |v| > v_lim                                                  (safely limited speed)
    following      |e| > e_win  for longer than t_fe  (following error window and time, CiA 402 0x6065 and
                   0x6066: the axis is not where its controller takes it: a drive that cannot deliver
                   the current, a control law gone wrong; monitored only with the SMC on, see __init__)
    force          |F^| > F_lim  for longer than t_ov                           (contact or collision force)
    current        |I|  > I_mon  for longer than t_ov

and, while a controlled stop is running (stop_check), the stop itself:

    stop_failed    |v| > max(0, |v_0| - a_stop (t - t_0)) + v_tol for longer than t_ov, or the axis not
                   at rest stop_timeout_s after |v_0| / a_stop                   -> torque off

After a gap of n > 1 periods (the slave was not run: v is then the mean over the gap, not the speed
now, and the drive may have dropped the current meanwhile, its setpoint watchdog) the stop is not
judged on that sample; on the next on-time one, if |v| is above the envelope, the envelope starts
again from there: t_0 := t, |v_0| := |v|. Without this, a slave stalled in contact (the drive dropping
the current, the wall pushing the axis back at 0.1 m/s) with the command stream cut (the relay stalled
with it) found its stop "failed" against the gap's mean speed within t_ov and went torque off, latched.
A stop started on such a sample (a drive fault found after the gap) has only the gap's mean for v_0;
its setpoint is set again from the first on-time sample (slave/node.py), and so is its envelope, whether
|v| is above or below it: an envelope kept on a mean above the speed now would let a runaway go on for
longer than the stop it watches allows.

A reading that is not a number (NaN, inf: a broken encoder or its cable) is its own trip, ``encoder``
(:meth:`encoder_fault`, the supervisor's: no monitor above can judge it) -> torque off. A reading that stays a number
but does not move as the applied force must move the axis is ``encoder_stuck`` (slave/encoder_plausibility.py,
the supervisor's) -> torque off.

The supervisor runs :meth:`check` while the slave follows commands, and :meth:`check_hard` plus
:meth:`stop_check` while it stops or holds. The first trip of a tick is returned (the order above; its
reason, one of :data:`TRIP_REASONS`), None when nothing trips; every trip returned is counted by reason.
"""

from __future__ import annotations

import math
from typing import Final

from common.params.safety import SafetyParams
from common.params.ticks import at_least_one_tick

# Trip reasons (a check returns one, or None for no trip); the names are those of the counters, the events
# and the latch file.
TRIP_POSITION_HARD: Final = "position_hard"
TRIP_POSITION: Final = "position"
TRIP_SPEED: Final = "speed"
TRIP_FOLLOWING: Final = "following"
TRIP_FORCE: Final = "force"
TRIP_CURRENT: Final = "current"
TRIP_SETPOINT_LIMIT: Final = "setpoint_limit"
TRIP_STOP_FAILED: Final = "stop_failed"
TRIP_ENCODER: Final = "encoder"
TRIP_ENCODER_STUCK: Final = "encoder_stuck"
TRIP_REASONS: Final = (TRIP_POSITION_HARD, TRIP_POSITION, TRIP_SPEED, TRIP_FOLLOWING, TRIP_FORCE, TRIP_CURRENT,
                       TRIP_SETPOINT_LIMIT, TRIP_STOP_FAILED, TRIP_ENCODER, TRIP_ENCODER_STUCK)
TORQUE_OFF_TRIPS = frozenset((TRIP_POSITION_HARD, TRIP_STOP_FAILED, TRIP_ENCODER,
                              TRIP_ENCODER_STUCK))  # the others: a controlled stop
FROM_REST_TRIPS = frozenset((TRIP_FORCE, TRIP_CURRENT))  # their stop's setpoint starts from rest (not the speed)


class SafetyMonitor:
    __slots__ = ("lo", "hi", "brake_lo", "brake_hi", "inv_two_a", "v_lim", "f_lim", "i_mon", "ov_ticks", "a", "v_tol", "timeout_ticks",
                 "e_win", "fe_ticks", "period_s", "_force_run", "_current_run", "_follow_run", "_stop_run",
                 "_stop_t0", "_stop_v0", "_reanchor", "_anchor_always", "trips", "following_checks", "following_error_peak_m")

    def __init__(self, p: SafetyParams, period_s: float, smc_enabled: bool):
        T = period_s
        self.period_s = T
        self.lo = p.soft_min_m - p.position_margin_m
        self.hi = p.soft_max_m + p.position_margin_m
        self.brake_lo = p.soft_min_m - 0.5 * p.position_margin_m  # the braking curve's window (position)
        self.brake_hi = p.soft_max_m + 0.5 * p.position_margin_m
        self.a = p.stop_deceleration_m_per_s2
        self.inv_two_a = 0.5 / p.stop_deceleration_m_per_s2
        self.v_lim = p.speed_limit_m_per_s
        self.f_lim = p.force_limit_n
        self.i_mon = p.current_monitor_a
        self.ov_ticks = at_least_one_tick(p.overload_time_s, T)
        self.v_tol = p.stop_speed_tolerance_m_per_s
        self.timeout_ticks = at_least_one_tick(p.stop_timeout_s, T)
        # Only while the SMC closes the slave's position loop: without it (smc.enabled = false, the paper's
        # uncompensated comparison) the slave closes none (feed-forward and DOB only), and its drift from the
        # virtual slave is what that experiment measures (a drive watches following error only in the modes
        # in which it closes the position loop itself; here that loop is the SMC).
        self.e_win = p.following_error_window_m if smc_enabled else math.inf
        self.fe_ticks = at_least_one_tick(p.following_error_time_s, T)
        self._force_run = 0
        self._current_run = 0
        self._follow_run = 0
        self._stop_run = 0
        self._stop_t0: int | None = None
        self._stop_v0 = 0.0
        self._reanchor = False  # a gap: judge and anchor the stop on the next on-time sample
        self._anchor_always = False  # ... from that sample's speed even below the envelope (v_0 was a gap's mean)
        self.trips: dict[str, int] = {}
        # the following error seen in FOLLOW: how many checks, and its largest |e| (a drive's peak
        # following-error readout, for telemetry and the run's summary)
        self.following_checks = 0
        self.following_error_peak_m = 0.0

    def _trip(self, reason: str) -> str:
        self.trips[reason] = self.trips.get(reason, 0) + 1
        return reason

    def setpoint_limit(self) -> str | None:
        """The setpoint limits acted for too long (the supervisor counts that, slave/limits.py)."""
        return self._trip(TRIP_SETPOINT_LIMIT)

    def encoder_fault(self) -> str:
        """The encoder's reading is not a number."""
        return self._trip(TRIP_ENCODER)

    def encoder_stuck(self) -> str:
        """The encoder's reading does not move as the applied force must move the axis."""
        return self._trip(TRIP_ENCODER_STUCK)

    def check_hard(self, x_m: float) -> str | None:
        if x_m < self.lo or x_m > self.hi:
            return self._trip(TRIP_POSITION_HARD)
        return None

    def check(self, x_m: float, v_m_per_s: float, force_n: float, current_a: float, periods: int,
              following_error_m: float) -> str | None:
        lo, hi = self.lo, self.hi
        if x_m < lo or x_m > hi:
            return self._trip(TRIP_POSITION_HARD)
        x_stop = x_m + v_m_per_s * abs(v_m_per_s) * self.inv_two_a
        if x_stop < self.brake_lo or x_stop > self.brake_hi:
            return self._trip(TRIP_POSITION)
        if abs(v_m_per_s) > self.v_lim:
            return self._trip(TRIP_SPEED)
        e = abs(following_error_m)
        self.following_checks += 1
        if e > self.following_error_peak_m:
            self.following_error_peak_m = e
        self._follow_run = self._follow_run + periods if e > self.e_win else 0
        if self._follow_run > self.fe_ticks:
            self._follow_run = 0
            return self._trip(TRIP_FOLLOWING)
        self._force_run = self._force_run + periods if abs(force_n) > self.f_lim else 0
        if self._force_run > self.ov_ticks:
            self._force_run = 0
            return self._trip(TRIP_FORCE)
        self._current_run = self._current_run + periods if abs(current_a) > self.i_mon else 0
        if self._current_run > self.ov_ticks:
            self._current_run = 0
            return self._trip(TRIP_CURRENT)
        return None

    def stop_started(self, tick: int, v0_m_per_s: float, periods: int = 1) -> None:
        """A controlled stop from |v0| at ``tick``; ``periods`` > 1: v0 is a mean over a gap (anchored later)."""
        self._stop_t0 = tick
        self._stop_v0 = abs(v0_m_per_s)
        self._stop_run = self._force_run = self._current_run = self._follow_run = 0
        self._reanchor = self._anchor_always = periods != 1

    def stop_ended(self) -> None:
        """The stop is over (the slave follows again, or it went torque off): nothing carried into the next run."""
        self._stop_t0 = None
        self._reanchor = self._anchor_always = False
        self._force_run = self._current_run = self._follow_run = 0

    def stop_check(self, tick: int, v_m_per_s: float, periods: int = 1) -> str | None:
        t0 = self._stop_t0
        if t0 is None:
            return None
        if periods != 1:  # the mean over a gap: the stop is judged, and anchored, on the next on-time sample
            self._reanchor = True
            return None
        speed = abs(v_m_per_s)
        if self._reanchor:
            self._reanchor = False
            always, self._anchor_always = self._anchor_always, False
            if always or speed > self._stop_v0 - self.a * (tick - t0) * self.period_s:
                t0 = self._stop_t0 = tick
                self._stop_v0 = speed
                self._stop_run = 0
        dt = (tick - t0) * self.period_s
        envelope = self._stop_v0 - self.a * dt
        if envelope <= 0.0:
            if speed <= self.v_tol:
                self._stop_t0 = None  # at rest: the stop is complete
                return None
            envelope = 0.0
        self._stop_run = self._stop_run + periods if speed > envelope + self.v_tol else 0
        if self._stop_run > self.ov_ticks or dt > self._stop_v0 / self.a + self.timeout_ticks * self.period_s:
            self._stop_t0 = None
            return self._trip(TRIP_STOP_FAILED)
        return None

    @property
    def stopping(self) -> bool:
        return self._stop_t0 is not None

    def counts(self) -> dict:
        return dict(self.trips)
