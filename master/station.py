"""The master station: one master tick, read -> update -> write, as the lockstep simulator and the process run it.

Per tick k (the caller owns time: t_k = (k + tick_offset) T on the device's clock), with the inputs of
:class:`MasterInputs` (what arrived since the last tick, liveliness, whether the tick runs on time):

    latch       each request -> supervisor.engage | release | arm (queued, applied by its update)
    states      the slave states -> supervisor.states();  models -> supervisor.model() (bilateral)
    operator    (a live target, the operator console) each sample -> the input filter while the master commands
                (held under an e-stop or a lost link: the samples are not taken, and the target comes to a soft
                stop; ``offered`` lists those taken), then its tick: the target x[k] (master/operator_input.py),
                the master's reference or the hand's intention
    read        (bilateral, master.kind = "device") feedback = device.read(t_k); a latched drive fault
                (its setpoint watchdog tripped while the station was not run) is reset and counted, with the
                tick it was found at and the ticks not run before it (``device_fault_ticks``, the first
                MAX_DEVICE_FAULTS_KEPT: the verdict's warning, common/lab/supervision_warnings.py);
                side.sense(k, x_enc)                                      master/haptic.py
    update      command = supervisor.update(k, peers_alive, live)        master/supervisor.py
    write       (bilateral) device.write(t_k, side.control(enabled), enabled), enabled = commanding, no e-stop
    returns     the command to publish (None while not commanding) and the row of :data:`ROW`
                (``tick``; ``step`` returns the command, and ``row(emit)`` gives the row as emit(*values) after it)

The row is named by :data:`ROW` (and :data:`BILATERAL_ROW` after it in a bilateral run): the master's
signals of the tick, the status the telemetry shows (:data:`STATUS_ROW`; not in the row of a station built
with ``status=False``, the simulator's), and the device's ground truth where the drive is a simulation
(``truth``; NaN for a drive that has none). A simulated device is sampled without a feedback object
(``SimulatedDrive.sample`` and its latched ``fault``).

A new kind of input is a field of :class:`MasterInputs` and its hand-over in :meth:`tick` (as the operator
console's samples are); each caller fills it from its own source (the process from an inbox, the simulator
from its schedule or a recorded trace). Nothing here reads a clock or a socket.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Callable, Final, TypeVar, cast

from common.latch_requests import LatchRequest, apply_latch_request
from common.messages import CommandMessage, ModelMessage, OperatorSample, StateMessage
from common.params import Scenario
from common.row_floats import HeldFloat, code_float
from common.sim_columns import BILATERAL_MASTER_COLUMNS
from drives.interface import MotorDrive
from drives.simulated import SimulatedDrive
from master.operator_input import OPERATOR_ROW, LiveTarget
from master.reference import AlignedStart
from master.supervisor import MasterSupervisor

if TYPE_CHECKING:  # types only: the bilateral side (and numpy under it) is imported by whoever builds one
    from master.haptic import HapticSide
    from master.operator import Operator
    from common.force_estimate import ForceModel

# The master's signals, then the status the telemetry adds (STATUS_ROW: the e-stop, the messages refused, the
# slave's mode and latch as seen here, and x_slave_played: the slave's position in the state the master plays,
# after the backward playout, what the CDOB compares, the anchor before the first state; the operator console
# shows it as the slave reaching the master), which a station built with ``status=False`` (the simulator's,
# whose series has the slave's own mode and latch) leaves out.
SIGNAL_ROW: Final = ("x_master", "x_estimate", "v_estimate", "x_model", "v_model", "i_command", "delay_backward",
                     "linked")
STATUS_ROW: Final = ("estop", "rejected", "slave_mode", "slave_latch", "x_slave_played")
ROW: Final = SIGNAL_ROW + STATUS_ROW
BILATERAL_ROW: Final = BILATERAL_MASTER_COLUMNS
_NAN: Final = float("nan")
_NO_AGE: Final = -(1 << 62)  # the delay's key before the first slave state (its delay NaN)
R = TypeVar("R")


def row_tuple(*values: float) -> tuple[float, ...]:
    """The station's row as a tuple of its values (what the process records and sends): the ``emit`` of
    :meth:`MasterStation.tick`."""
    return values


#: faults of the device's drive kept with their tick (the count goes on): a bound on a summary a long run grows
MAX_DEVICE_FAULTS_KEPT: Final = 100


class MasterInputs:
    """What the station is given for one tick: the messages that arrived since the last one (decoded and
    bounded by the caller), latch requests, the peers' liveliness, and ``live`` (False: a tick computed
    late under the skip policy). ``refused_before``: messages the caller refused before the station
    (the decoder's count so far), for the row's ``rejected``. ``operator``: a person's target samples
    (master/operator_input.py), for a station with a live target."""

    __slots__ = ("states", "models", "latch", "peers_alive", "live", "refused_before", "operator")

    def __init__(self, states: list[StateMessage], models: list[ModelMessage], latch: list[LatchRequest],
                 peers_alive: bool, live: bool = True, refused_before: int = 0,
                 operator: list[OperatorSample] | None = None):
        self.states = states
        self.models = models
        self.latch = latch
        self.peers_alive = peers_alive
        self.live = live
        self.refused_before = refused_before
        self.operator = operator  # a person's target samples (operator console), with a live target


class MasterStation:
    """``supervisor`` and, in a bilateral run, the device (``device``, read and written through the
    drive interface; ``truth`` the same drive where it is a simulation, for the row), the operator whose
    intention the row records, and the device's calibrated force model, on which the station builds its
    haptic side (master/haptic.py: a new renderer, attached to the supervisor)."""

    def __init__(self, s: Scenario, supervisor: MasterSupervisor, device: MotorDrive | None = None,
                 truth: SimulatedDrive | None = None, operator: Operator | None = None,
                 device_model: ForceModel | None = None, tick_offset: int = 0, live: LiveTarget | None = None,
                 replay: bool = False, status: bool = True):
        if (device is None) != (device_model is None):
            raise ValueError("a device master needs both its device and the device's force model")
        haptic: HapticSide | None = None
        if device_model is not None:
            from master.haptic import HapticSide  # the bilateral side only where there is one

            haptic = HapticSide(s, device_model)
        self.period_s = s.run.period_s
        self.supervisor = supervisor
        self.haptic = haptic
        self.device = device
        self.truth = truth
        # The device where it is the simulated one (the processes' and the simulator's): the same read and write,
        # called natively in the compiled build rather than through the MotorDrive protocol.
        self.simulated: SimulatedDrive | None = truth if device is not None and truth is device else None
        self.operator = operator
        self.tick_offset = tick_offset  # the device's tick of this station's tick 0
        self.device_faults = 0  # drive faults found latched at a read (and reset)
        # [tick found, ticks not run before it] of the first MAX_DEVICE_FAULTS_KEPT faults
        self.device_fault_ticks: list[list[int]] = []
        self._last_k = -1  # the last tick this station ran (-1: none yet)
        self.enabled = False  # the device rendered this tick
        self.live = live  # a person's target (operator console): the reference, or the hand's intention
        self.replay = replay  # the samples are a recorded trace of those taken: all are offered
        self.offered: tuple[OperatorSample, ...] = ()  # the samples the filter took this tick (the trace records them)
        self.status = status  # the row has the STATUS_ROW entries
        # what the row takes from the tick before the update (step() keeps it for row())
        self._row_k = 0
        self._row_t = 0.0
        self._refused_before = 0
        self._x_model = self._v_model = self._x_device = _NAN
        self._commanded = False
        self._delay = HeldFloat()  # the row's delay_backward, kept while the state's age stays
        if live is not None and haptic is None:  # re-anchored on the slave: blended into the target
            supervisor.node.reference = AlignedStart(live, s.start.blend_speed_m_per_s, s.start.blend_acceleration_m_per_s2)
        if haptic is not None:
            haptic.attach(supervisor)

    @property
    def bilateral(self) -> bool:
        return self.haptic is not None

    def columns(self) -> tuple[str, ...]:
        return ((ROW if self.status else SIGNAL_ROW) + (BILATERAL_ROW if self.haptic is not None else ())
                + (OPERATOR_ROW if self.live is not None else ()))

    def tick(self, k: int, inputs: MasterInputs) -> tuple[CommandMessage | None, tuple[float, ...]]:
        """One tick: :meth:`step`, then its :meth:`row` as a tuple."""
        msg = self.step(k, inputs)
        return msg, self.row(row_tuple)

    def step(self, k: int, inputs: MasterInputs) -> CommandMessage | None:
        """The tick without its row (the module docstring): the command to publish, None while not commanding.
        The signals the row takes before the update are kept for :meth:`row`."""
        sup = self.supervisor
        for req in inputs.latch:
            apply_latch_request(sup, req)
        sup.states(inputs.states)
        for mm in inputs.models:
            sup.model(mm)
        live = self.live
        if live is not None:  # before the device is written: the hand's intention over the coming period
            f = live.filter
            self.offered = ()
            if inputs.operator and (self.replay or (sup.linked and not sup.estop)):
                # held while the master does not command (e-stop, lost link); a tuple only when samples came
                self.offered = tuple([smp for smp in inputs.operator if f.offer(smp)])
            live.tick(k + self.tick_offset)
        haptic, device = self.haptic, self.device
        t = (k + self.tick_offset) * self.period_s
        sim = self.simulated
        if haptic is not None and device is not None:
            if sim is not None:  # (the simulated drive's sample and latched fault: no feedback object a tick)
                x_device_enc, fault = sim.sample(t), sim.fault
            else:
                fb = device.read(t)
                x_device_enc, fault = fb.position_m, fb.fault
            if fault is not None:  # its setpoint watchdog tripped while this station was not run
                device.reset_fault()
                self.device_faults += 1
                if len(self.device_fault_ticks) < MAX_DEVICE_FAULTS_KEPT:
                    self.device_fault_ticks.append([k, k - self._last_k - 1 if self._last_k >= 0 else 0])
            self._last_k = k
            haptic.sense(k, x_device_enc, fault is not None)
        node = sup.node
        truth = self.truth
        self._row_k, self._row_t, self._refused_before = k, t, inputs.refused_before
        self._x_model, self._v_model = node.model.position_m, node.model.mean_velocity_m_per_s
        self._x_device = truth.position_m if truth is not None else _NAN
        msg = sup.update(k, inputs.peers_alive, inputs.live)
        self._commanded = msg is not None
        enabled = False
        if haptic is not None and device is not None:
            enabled = sup.linked and not sup.estop
            current = haptic.control(enabled)
            if sim is not None:
                sim.write(t, current, enabled)
            else:
                device.write(t, current, enabled)
        self.enabled = enabled
        return msg

    def row(self, emit: Callable[..., R]) -> R:
        """The row of the tick :meth:`step` ran (:meth:`columns` names its values), as ``emit(value, ...)``:
        :func:`row_tuple` for a tuple, the simulator a ``struct`` packer (a row without the status, bilateral
        or operator entries is emitted from its values, without a tuple built for it)."""
        sup, haptic, truth, live = self.supervisor, self.haptic, self.truth, self.live
        node = sup.node
        T = self.period_s
        x_r, x_hat, v_hat, i_c = node.reference_m, node.estimate_m, node.estimate_m_per_s, node.current_a
        x_model, v_model = self._x_model, self._v_model
        # (the delay, which rarely changes, and the linked flag as float objects kept: common/row_floats.py)
        sseq = node.slave_seq
        age = self._row_k - sseq if sseq >= 0 else _NO_AGE
        delay = self._delay.of(age, age * T if sseq >= 0 else _NAN)
        linked = code_float(1 if self._commanded else 0)
        if not self.status and haptic is None and live is None:
            return emit(x_r, x_hat, v_hat, x_model, v_model, i_c, delay, linked)
        row: tuple[object, ...] = (x_r, x_hat, v_hat, x_model, v_model, i_c, delay, linked)
        if self.status:
            row += (1.0 if sup.estop else 0.0, float(self._refused_before + sup.gate.refused), float(sup.slave_mode),
                    float(sup.slave_latch), node.slave_position_m)
        if haptic is not None:
            r = haptic.renderer
            op = self.operator
            t = self._row_t
            row += (op.intention.position(t) if op is not None else _NAN, self._x_device, haptic.position_m,
                    haptic.velocity_m_per_s, haptic.force_n,
                    -truth.plant.kt * truth.current_a if truth is not None else _NAN, haptic.hand_force_estimate_n,
                    truth.current_a if truth is not None else _NAN, 1.0 if self.enabled else 0.0, r.stiffness_n_per_m,
                    r.damping_n_s_per_m, r.wall_position_m, r.budget_j, r.port_energy_j)
        if live is not None:
            f = live.filter
            row += (f.position_m, f.velocity_m_per_s, 1.0 if f.lost else 0.0)
        if emit is row_tuple:  # the processes' tick: the tuple as it is, not copied into another by *row
            return cast(R, row)
        return emit(*row)

    def summary(self) -> dict:
        """The run's supervision and link counters and, in a bilateral run, the device's: for the process's
        JSON summary."""
        sup = self.supervisor
        sv = sup.summary()
        c = sv["counters"]
        haptic, truth = self.haptic, self.truth
        bilateral = None
        if haptic is not None:
            bilateral = {"calibration": dataclasses.asdict(haptic.model), "device_faults": self.device_faults,
                         "device_fault_ticks": [list(f) for f in self.device_fault_ticks],
                         "device_setpoint_timeouts": truth.trips if truth is not None else None,
                         "models": c["models"], "updates_held": haptic.renderer.updates_held,
                         "rejoin_held_ticks": haptic.reference.held_ticks,
                         "feedback_mode": haptic.renderer.mode.label,
                         "approach": self.operator.approach() if self.operator is not None else None}
        return {"supervisor": sv,
                "link": {"links_lost": c["links_lost"], "links_regained": c["links_regained"],
                         "ticks_commanding": c["ticks_commanding"], "states": c["states"],
                         "skipped_stepped": c["skipped_stepped"], "engages": c["engages"], "arms": c["arms"],
                         "stall_masked_ticks": sup.stall.masked},
                "commands_sent": sup.n, "bilateral": bilateral,
                "operator_input": None if self.live is None else self.live.filter.counts()}


def master_station(s: Scenario, supervisor: MasterSupervisor, device_model: ForceModel | None,
                   live: LiveTarget | None = None) -> MasterStation:
    """The master station of a process on scenario ``s``: in a bilateral run with its simulated device (the
    operator's hand on it, master/haptic.device_drive) and ``device_model``, the device's calibrated force model
    (its free-motion calibration, which the process's launcher runs before the loop starts: common/lab/commands/
    master.py; None outside a bilateral run). ``live``: a person's target (master/operator_input.py) as the
    reference, or as the hand's intention on the device."""
    if not s.bilateral:
        return MasterStation(s, supervisor, live=live)
    if device_model is None:
        raise ValueError("a bilateral master station needs the device's calibrated force model")
    from master.haptic import device_drive

    device, operator = device_drive(s, live)
    return MasterStation(s, supervisor, device, device, operator, device_model, live=live)
