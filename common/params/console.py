"""The operator console's table ``[console]``: how a person's input becomes the master's 1 kHz target
(master/operator_input.py), and what the page shows (common/console/).

Every bound says why: the filter's speed and acceleration stay within what the slave's setpoint limits
accept (``safety.setpoint_speed_max_m_per_s``, ``safety.setpoint_acceleration_max_m_per_s2``), so that a
person's fast drag is shaped by the master, not clipped by the slave.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.params.schema import ScenarioError, _f, _non_negative, _positive

MAX_INPUT_TIMEOUT_S = 10.0  # beyond it a lost browser would hold the master's target moving for too long
MAX_KEY_STEP_M = 0.01  # an arrow key moving the target by more than 10 mm is a jump, not a step


@dataclass(frozen=True)
class ConsoleParams:
    """max_speed_m_per_s, max_acceleration_m_per_s2: the filter's bounds; input_timeout_s: no input for
    longer than this and the target comes to a soft stop; key_step_m: one arrow-key press; limit_margin_m: the
    target stays this far inside the slave's soft limits (the pad's edges are the soft limits; the master's
    model, following a target that comes to rest, overshoots it by tens of µm, and the slave refuses a
    command beyond its soft limits)."""

    max_speed_m_per_s: float = _f(0.15, _positive)
    max_acceleration_m_per_s2: float = _f(3.0, _positive)
    input_timeout_s: float = _f(0.25, _positive)
    key_step_m: float = _f(0.001, _positive)
    limit_margin_m: float = _f(0.0005, _non_negative)


def validate_console(c: ConsoleParams, safety, period_s: float) -> ConsoleParams:
    """Cross-table checks; errors name the key."""
    if c.max_speed_m_per_s > safety.setpoint_speed_max_m_per_s:
        raise ScenarioError(f"console.max_speed_m_per_s: must not exceed safety.setpoint_speed_max_m_per_s "
                            f"({safety.setpoint_speed_max_m_per_s}): the slave would clip it; got {c.max_speed_m_per_s}")
    if c.max_acceleration_m_per_s2 > safety.setpoint_acceleration_max_m_per_s2:
        raise ScenarioError(f"console.max_acceleration_m_per_s2: must not exceed "
                            f"safety.setpoint_acceleration_max_m_per_s2 ({safety.setpoint_acceleration_max_m_per_s2}): "
                            f"the slave would clip it; got {c.max_acceleration_m_per_s2}")
    if not period_s <= c.input_timeout_s <= MAX_INPUT_TIMEOUT_S:
        raise ScenarioError(f"console.input_timeout_s: must be between one period ({period_s} s) and "
                            f"{MAX_INPUT_TIMEOUT_S} s (a lost browser must stop the target soon), got {c.input_timeout_s}")
    half_range = 0.5 * (safety.soft_max_m - safety.soft_min_m)
    if not c.limit_margin_m < half_range:
        raise ScenarioError(f"console.limit_margin_m: must be below half the soft limits' range ({half_range} m), "
                            f"got {c.limit_margin_m}")
    if c.key_step_m > MAX_KEY_STEP_M:
        raise ScenarioError(f"console.key_step_m: at most {MAX_KEY_STEP_M} m (a larger step is a jump), got {c.key_step_m}")
    return c
