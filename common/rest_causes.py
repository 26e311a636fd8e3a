"""Why the slave rests, as a small integer on its telemetry row (``rest_cause``), and in words for a person.

The slave's supervisor keeps the reason it rests (slave/supervisor.py ``reason``: None while it follows). Its
telemetry row carries ``rest_code(reason)``: 0 while it follows, else the reason's index in :data:`REST_CAUSES`
(:data:`OTHER` for a reason this table does not know, so that a newer slave's reason is still shown as a rest).
The console's status line says it (``rest_text``); the same codes go into the recorded ``slave`` series.

    code  reason          what made the slave stop and hold
    1     latched         the e-stop latch blocked it at start-up (engaged, or waiting to be re-armed)
    2     estop           an e-stop was engaged
    3     link            its peers' liveliness was lost
    4     watchdog        no new command within the command watchdog
    5     drive           the drive reported a fault
    6     latch_store     the latch could not be written (it cannot keep its word)
    7-14  the trips of slave/monitor.py (TRIP_REASONS): position_hard and stop_failed end in torque off
    15    other           a reason this table does not know
    16    encoder         the encoder's reading was not a number (torque off)
    17    drive_fault     the drive's fault stayed after a reset (torque off)
    18    encoder_stuck   the encoder did not count while the drive's force changed (torque off)
"""

from __future__ import annotations

from typing import Final

REST_CAUSES: Final = ("", "latched", "estop", "link", "watchdog", "drive", "latch_store",
                      "position_hard", "position", "speed", "following", "force", "current", "setpoint_limit",
                      "stop_failed", "other", "encoder", "drive_fault", "encoder_stuck")
OTHER: Final = REST_CAUSES.index("other")  # (the codes after it came later: a recorded code keeps its meaning)
_CODES: Final = {reason: code for code, reason in enumerate(REST_CAUSES)}

_TEXT: Final = {
    "latched": "held by the e-stop latch since start-up",
    "estop": "stopped by the e-stop",
    "link": "stopped: link lost",
    "watchdog": "stopped: no new command (command watchdog)",
    "drive": "stopped: drive fault",
    "latch_store": "stopped: the e-stop latch could not be stored",
    "position_hard": "TORQUE OFF: hard position limit",
    "position": "tripped: position limit",
    "speed": "tripped: speed limit",
    "following": "tripped: following-error limit",
    "force": "tripped: force limit",
    "current": "tripped: current limit",
    "setpoint_limit": "tripped: setpoint limit",
    "stop_failed": "TORQUE OFF: the stop failed",
    "other": "stopped (see the slave's log)",
    "encoder": "TORQUE OFF: the encoder's reading is not a number",
    "drive_fault": "TORQUE OFF: the drive's fault stays after a reset",
    "encoder_stuck": "TORQUE OFF: the encoder did not count while the drive's force changed",
}


def rest_code(reason: str | None) -> int:
    """0 for None (following), the reason's code, or OTHER for a reason not in the table."""
    if reason is None:
        return 0
    return _CODES.get(reason, OTHER)


def rest_text(code: int) -> str:
    """The words for a code ("" for 0, following; a code out of the table reads as OTHER)."""
    if code == 0:
        return ""
    return _TEXT[REST_CAUSES[code] if 0 < code < len(REST_CAUSES) else "other"]
