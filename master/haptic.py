"""The master device side of a bilateral run (master.kind = "device", issue 12 items 1 and 4).

The device is a second linear motor behind the hardware boundary (drives/interface.MotorDrive),
read and written exactly as the slave reads and writes its motor. :func:`device_drive` is its
simulation: :class:`drives.simulated.SimulatedDrive` on ``[master.device]`` with the operator's
hand (master/operator.py) as its load, the hand's mass moving with it, its spring-damper pulling
toward the intention (the ``[reference]`` generator, started at the device's position: ``[start]``).

:class:`HapticSide` is the pure per-tick part, around the master's supervisor:

    feedback = device.read(t_k)
    side.sense(k, x_e[k])           x_r = x_e (DeviceReference, the master node's reference),
                                    v = (x_e[k] - x_e[k-n]) / (n T), n the ticks since the last sense
                                    (> 1 after ticks not run: a device master cannot compute them late)
    supervisor.update(k, ...)       states' force estimates and models reach side.renderer
    I = side.control(enabled)       F = renderer.step(x_e, v) (none | direct | model, master/feedback.py),
                                    I = sat(-F / K_t^) with the calibrated force constant K_t^ of the
                                    device; 0 and the renderer told so when not enabled
    device.write(t_k, I, enabled)

The device renders force only while the master commands (linked, no e-stop): an e-stop or a lost
peer switches its current off (enabled = False, the drive's torque off), so the operator then holds
a passive device; whatever the renderer would show is not what the slave is doing while it holds.

Device DOB: the device's current is open loop, I = -F / K_t^ (calibrated, common/lab/calibration.py);
it has no disturbance observer in its current loop. A DOB compensates every force that is not the
nominal model's, and on a handle the largest such force is the operator's own: a DOB in the loop makes
the device a stiff nominal mass that ignores the hand unless it is paired with a force loop on an
operator-force estimate (acceleration-based bilateral control), which would replace the position
channel this project's MFC architecture is built on. What remains of the device's own dynamics
(0.55 kg, 3 N s/m, 0.5 N of Coulomb friction, felt by the operator together with the rendered force)
does not enter the force-feedback error, which compares the force the motor applies with the true
environment force (common/lab/bilateral_metrics.py). The device's DOB is there as an observer:
``hand_force_estimate_n`` is the reaction-force observer of common/force_estimate.py on the device,
with its calibrated model, i.e. the operator's force on the handle, F_h^ = -(K_t^ I - m^ x'' - b^ x'
- F_c^ s(x')) (the hand's own mass is part of the hand: its inertial force counts in F_h).
"""

from __future__ import annotations

from typing import Final

from common.params import Scenario
from common.velocity import BackwardDifference
from drives.encoder import Encoder
from drives.simulated import SimulatedDrive
from master.device_reference import DeviceReference
from master.feedback import FeedbackRenderer, device_current_a
from master.operator import Operator, device_with_hand
from master.operator_input import OperatorInputFilter
from master.reference import ExploratoryApproach, Reference, make_aligned
from common.force_estimate import ForceModel, ReactionForceObserver

_NO_TICK: Final = -(1 << 62)  # no reading yet (an int, not None: the tick is stored every tick, unboxed)


def device_drive(s: Scenario, intention: Reference | None = None) -> tuple[SimulatedDrive, Operator]:
    """The simulated master device with the operator's hand on it, and the operator, whose intention starts
    at the device's position and blends into the [reference] trajectory ([start], master/reference.AlignedStart),
    or is ``intention`` (a person's, master/operator_input.LiveTarget)."""
    if intention is None:
        intention = make_aligned(s.reference, s.start)
        op = s.operator
        if op.approach:
            intention = ExploratoryApproach(intention, op.approach_from_m, op.approach_speed_m_per_s,
                                            s.start.blend_speed_m_per_s, s.start.blend_acceleration_m_per_s2)
        intention.align(0.0, s.master.device.initial_position_m)
    operator = Operator(s.operator, intention)
    device = device_with_hand(s.master.device, s.operator)
    drive = SimulatedDrive(device, s.run.period_s, s.drive.setpoint_watchdog_s, operator, operator)
    return drive, operator


class HapticSide:
    """``attach(supervisor)`` once; per master tick ``sense(k, x_enc)`` before the supervisor's update and
    ``control(enabled)`` after it."""

    def __init__(self, s: Scenario, device_model: ForceModel):
        T = s.run.period_s
        self.period_s = T
        dev = s.master.device
        x0 = Encoder(dev.encoder_resolution_m).read(dev.initial_position_m)
        # a re-join catches up with the device as a person's target may move (the console's bounds, within the
        # slave's setpoint limits): a slower one would not catch a hand that keeps moving
        c, safety = s.console, s.safety
        rejoin = OperatorInputFilter(T, c.max_speed_m_per_s, c.max_acceleration_m_per_s2, c.input_timeout_s,
                                     safety.soft_min_m + c.limit_margin_m, safety.soft_max_m - c.limit_margin_m, x0)
        self.reference = DeviceReference(T, s.master.acceleration_cutoff_rad_s, x0, rejoin)
        self.velocity = BackwardDifference(T, x0)
        self.renderer = FeedbackRenderer(s.feedback, T)
        self.model = device_model
        self.kt = device_model.force_constant_n_per_a
        self.current_limit_a = dev.current_limit_a
        self.hand = ReactionForceObserver.from_params(device_model, s.estimator, T, x0)
        self.position_m = x0
        self.velocity_m_per_s = 0.0
        self.force_n = 0.0  # rendered (commanded) force, + pushes the device toward -x
        self.current_a = 0.0
        self.enabled = True
        self.hand_force_estimate_n = 0.0
        self._last_tick = _NO_TICK
        self.periods = 1  # since the previous sense (the hand's observer takes its differences over them)

    def attach(self, supervisor) -> None:
        """The supervisor's node takes the device as its reference; its accepted states and models feed
        the renderer."""
        supervisor.node.reference = self.reference
        supervisor.feedback = self.renderer

    def sense(self, tick: int, position_encoder_m: float, drive_fault: bool = False) -> None:
        """``drive_fault``: the device's drive switched itself off since the last sense (the current over the gap
        is not known: the hand's observer restarts its differences)."""
        x = position_encoder_m
        if self._last_tick == _NO_TICK:  # the first reading: no motion before it
            self.velocity.prime(x)
            periods = 1
        else:
            periods = max(1, tick - self._last_tick)
        self._last_tick = tick
        self.reference.update(tick * self.period_s, x, periods, self.renderer.received_wall_m())
        self.velocity_m_per_s = self.velocity.update(x, periods)
        self.position_m = x
        self.periods = periods
        if drive_fault:  # the drive switched itself off in the gap: its force was not applied for a while
            self.hand.restart()
            self.renderer.gap()

    def control(self, enabled: bool) -> float:
        f = self.renderer.step(self.position_m, self.velocity_m_per_s)
        if enabled:
            i = device_current_a(f, self.kt, self.current_limit_a)
        else:
            self.renderer.suppress()
            f = i = 0.0
        self.force_n, self.current_a, self.enabled = f, i, enabled
        self.hand_force_estimate_n = -self.hand.step(self.position_m, i, 0.0, 0.0, self.periods).force_n
        return i
