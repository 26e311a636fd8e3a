"""Slave-side safety limits (``[safety]``) and the drive's own settings (``[drive]``), SI units.

The limits act on three levels (slave/limits.py, slave/monitor.py, slave/supervisor.py):

* **setpoints**: the feed-forward current of a command is bounded by what the nominal model needs
  for ``setpoint_acceleration_max_m_per_s2``, |i_c| <= a_n a_max / K_n, and a re-anchor may change
  the virtual slave's velocity by at most a_max T; the virtual slave (the SMC's setpoint) is kept
  inside [soft_min_m, soft_max_m], below ``setpoint_speed_max_m_per_s`` and on a braking curve
  toward each soft limit, v^2 <= 2 a_stop d (d: distance to the limit); a limit acting for longer
  than ``setpoint_limit_time_s`` without a break trips ``setpoint_limit`` (a master that keeps
  asking for what the slave may not do is faulty);
* **measured values** (IEC 61800-5-2 style, on the encoder, independent of the setpoint path but for
  the following error):
  safely limited position (the position the axis would stop at from its measured velocity,
  x + v|v| / (2 a_stop), beyond the soft limits plus half ``position_margin_m``; the hard window is the
  whole margin), safely limited speed
  (|v| > ``speed_limit_m_per_s``), force (DOB disturbance estimate above ``force_limit_n``, or
  applied current above ``current_monitor_a``, for longer than ``overload_time_s``: the stop's
  setpoint then starts from rest, it does not run on into the contact; the stop is judged from the
  axis's speed all the same), following error (the virtual slave minus
  the encoder beyond ``following_error_window_m`` for longer than ``following_error_time_s``, while
  the SMC is on: the axis is not where its controller takes it), and the encoder's plausibility (the
  force the drive applies, K_n I, changing by more than ``encoder_stuck_force_n`` while the encoder does
  not count, for longer than ``encoder_stuck_time_s``: a stuck encoder, or a blocked axis -> torque off);
* **fault reactions**: a controlled stop (the setpoint decelerates from the measured position and
  velocity at ``stop_deceleration_m_per_s2``, then holds; while the DOB's disturbance estimate is
  above ``hold_force_max_n`` the hold setpoint retreats from it, at up to
  ``hold_retreat_speed_m_per_s`` (in proportion to the excess), so that a stopped slave never keeps
  pressing into a wall harder than that, and lets the contact go gently rather than being thrown
  back by it),
  tracked by a PD law of its own with the DOB (whose estimate is held once the reading has stood for
  ``standstill_hold_s``: no integral action winds on a reading that may be stuck), a = a_sp + kp (x_sp - x) + kd (v_sp - v) with
  ``stop_kp_1_per_s2`` and ``stop_kd_1_per_s``, not by the SMC (a stop must not depend on the
  controller whose misbehaviour may be what tripped it, as a drive's quick stop uses its own loop);
  torque off (current 0) when the stop fails (speed above the ramp by more than
  ``stop_speed_tolerance_m_per_s`` for ``overload_time_s``, or not at rest ``stop_timeout_s``
  after the ramp should have ended) or when the measured position is outside the soft limits plus
  the margin.

A user setting up another stage states the travel (soft limits), the fastest motion and the largest
acceleration the experiment needs (setpoint speed and acceleration, with the speed limit above the
speed by what the axis overshoots at that acceleration), the largest contact force the experiment
may produce (force limit) and the force a stopped axis may keep (above any steady load it carries,
gravity on a vertical axis); the defaults suit the paper-like stage (0.5 kg, 20 N/A, +-50 mm of
travel, sines at up to 0.1 m/s, triangle corners at 20 m/s^2, 20 N of contact).
"""

from __future__ import annotations

from dataclasses import dataclass

from common.params.schema import ScenarioError, _f, _positive


@dataclass(frozen=True)
class SafetyParams:
    command_watchdog_s: float = _f(0.050, _positive)
    stop_deceleration_m_per_s2: float = _f(10.0, _positive)
    stop_speed_tolerance_m_per_s: float = _f(0.05, _positive)
    stop_timeout_s: float = _f(0.5, _positive)
    stop_kp_1_per_s2: float = _f(400.0, _positive)
    stop_kd_1_per_s: float = _f(40.0, _positive)
    soft_min_m: float = _f(-0.05)
    soft_max_m: float = _f(0.05)
    position_margin_m: float = _f(0.001, _positive)
    setpoint_speed_max_m_per_s: float = _f(0.20, _positive)
    speed_limit_m_per_s: float = _f(0.30, _positive)
    setpoint_acceleration_max_m_per_s2: float = _f(25.0, _positive)
    setpoint_limit_time_s: float = _f(0.050, _positive)
    force_limit_n: float = _f(50.0, _positive)
    current_monitor_a: float = _f(3.0, _positive)
    overload_time_s: float = _f(0.005, _positive)
    hold_force_max_n: float = _f(20.0, _positive)
    hold_retreat_speed_m_per_s: float = _f(0.02, _positive)
    following_error_window_m: float = _f(0.020, _positive)
    following_error_time_s: float = _f(0.050, _positive)
    encoder_stuck_force_n: float = _f(10.0, _positive)
    encoder_stuck_time_s: float = _f(0.003, _positive)
    standstill_hold_s: float = _f(0.020, _positive)


@dataclass(frozen=True)
class DriveParams:
    """The (simulated) drive's own settings; a real drive has these in its configuration."""

    setpoint_watchdog_s: float = _f(0.050, _positive)


def validate_safety(p: SafetyParams) -> None:
    if not p.soft_min_m < p.soft_max_m:
        raise ScenarioError(f"safety.soft_min_m: must be below safety.soft_max_m ({p.soft_max_m}), got {p.soft_min_m}")
    if p.setpoint_speed_max_m_per_s > p.speed_limit_m_per_s:
        raise ScenarioError(f"safety.setpoint_speed_max_m_per_s: must not exceed safety.speed_limit_m_per_s "
                            f"({p.speed_limit_m_per_s}), got {p.setpoint_speed_max_m_per_s}")
    if p.hold_force_max_n >= p.force_limit_n:
        raise ScenarioError(f"safety.hold_force_max_n: must be below safety.force_limit_n ({p.force_limit_n}), "
                            f"got {p.hold_force_max_n}")
