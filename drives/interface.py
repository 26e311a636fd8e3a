"""The hardware boundary between a controller and its motor, as ros2_control's hardware interface draws it.

Once per control period the loop that owns time does

    feedback = drive.read(t_k)                  # the encoder position sampled at t_k, and the drive's fault
    current  = controller.update(k, feedback)   # pure: no clock, no socket
    drive.write(t_k, current, enabled)          # the current setpoint, held until the next write

and nothing else touches the motor. The drive holds the last current setpoint (zero-order hold) until
the next one; if none comes for its setpoint watchdog time it latches the fault ``setpoint_timeout``
and switches its power stage off (current 0) until :meth:`MotorDrive.reset_fault`. ``enabled=False``
is torque off (safe torque off: no current whatever the setpoint).

The simulated motor (drives/simulated.py) is one implementation. A real drive plugs in as another
class with the same three methods, for example over EtherCAT in CiA 402 cyclic synchronous torque
mode: ``read`` returns "position actual value" (scaled to metres) and maps the statusword's fault bit
and error code to ``fault``; ``write`` puts the target torque (current) and the controlword's enable
operation bit (``enabled``) into the next process-data frame; ``reset_fault`` sends the controlword's
fault-reset edge; the drive's own sync-manager or setpoint watchdog does what the simulated one does.
``time_s`` is the loop's tick time; a real drive may ignore it or check it against its own clock.
"""

from __future__ import annotations

from typing import Final, Protocol

from common.messages import Record

FAULT_SETPOINT_TIMEOUT: Final = "setpoint_timeout"  # the drive faults (DriveFeedback.fault; None: no fault)


class DriveFeedback(Record):
    _fields = ("time_s", "position_m", "fault")

    def __init__(self, time_s: float, position_m: float, fault: str | None):
        self.time_s = time_s  # the instant the position was sampled (the loop's tick time)
        self.position_m = position_m  # encoder position
        self.fault = fault  # the latched drive fault (FAULT_SETPOINT_TIMEOUT, ...); None: none


class MotorDrive(Protocol):
    def read(self, time_s: float) -> DriveFeedback: ...

    def write(self, time_s: float, current_a: float, enabled: bool = True) -> None: ...

    def reset_fault(self) -> None: ...
