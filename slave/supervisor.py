"""The slave's supervision, one tick at a time: what may reach the control law, and when the axis must stop.

Per tick k, with the drive's feedback (x_enc, fault), whether the peers' liveliness tokens are there,
and the messages that arrived since the last tick (:meth:`command`, :meth:`engage`, :meth:`release`,
:meth:`arm`):

    sense       node.sense(x_enc, n), n = k - (last tick run): n > 1 is a stall of this process (counted)
    drive       a drive fault (its setpoint watchdog: no new current for drive.setpoint_watchdog_s while
                this process was stalled) -> reset it, controlled stop, rest
    latch       e-stop engage -> controlled stop, blocked; release -> still blocked; arm -> may follow again;
                the latch's store failing (slave/latch_file.py) -> controlled stop, blocked, arm refused
    link        a peer's token gone while commands had flowed -> controlled stop, rest
    monitors    measured position, speed, following error, force, current (slave/monitor.py), and the
                setpoint limits acting for longer than safety.setpoint_limit_time_s (slave/limits.py): a
                trip while following -> controlled stop (from rest after a force or current trip),
                latched; the controlled stop failing or the position outside the soft limits plus the
                margin -> torque off, latched; both wait for an arm
    commands    while blocked (a peer missing, e-stop, latched, torque off) discarded; else through the
                stream gate (common/stream_gate.py: epoch, conflict, duplicate, stale, too far ahead) and the
                soft position limits into the playout buffer (a backlog: common/playout.py is_backlog,
                not measured: common/playout.py)
    conflict    a command with the (epoch, tick) of one accepted but another payload: someone else publishes
                on the master's stream, and the copy played may have been the forged one. A latched trip
                (``command_conflict``): controlled stop (the playout buffer, forged commands waiting in it
                too, is dropped), rest, wait for an arm; the commands after it in that tick are discarded
    control     current = node.control(k)
    watchdog    no new command played for safety.command_watchdog_s once commands flowed -> rest
    retreat     in a hold, the setpoint backed away from a push (slave/node.py, above hold_force_max_n) by
                another HOLD_RETREAT_STEP_M since the hold began -> an event (the axis of a stopped, even
                e-stopped, slave moves by design; nobody is left unaware of it), counted

A rest is a controlled stop then a hold (slave/node.py); the slave resumes with the first command
played once nothing blocks (re-joining the master's model through a decaying offset). Everything is
counted (:class:`SlaveCounters`) and logged (:attr:`log`, common/event_log.py: trips, rests, resumes,
torque off, latch changes, epochs and a hold's retreat always; refused or unchanged requests, stalls and drive faults
rate-limited and summarised per second). Nothing here reads a clock or a socket:
the slave process and the lockstep simulator both run this object (slave/process.py, common/lab/lockstep.py).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Final

from common.event_log import EventLog, SupervisorEvent  # noqa: F401 (SupervisorEvent re-exported)
from common.latch_requests import LatchKind, LatchRequest, LatchRequests
from common.messages import (LATCH_ARMED, LATCH_DISARMED, LATCH_ESTOP, LATCH_ESTOP_UNSTORED, LATCH_UNSTORED,
                             CommandMessage, SlaveState)
from common.params import Scenario
from common.playout import BURST_PACKETS, NO_DUE, StallMask, is_backlog
from common.stream_gate import StreamGate
from slave.encoder_plausibility import EncoderPlausibility
from slave.latch import SafetyLatch
from slave.monitor import FROM_REST_TRIPS, TORQUE_OFF_TRIPS, SafetyMonitor
from slave.node import FOLLOW, HOLD, OFF, STOP, SlaveNode
from common.params.ticks import at_least_one_tick

MAX_ARRIVALS_PER_TICK: Final = 4096
# A drive's fault reset takes a few cycles (CiA 402: the reset edge in one frame, the statusword in a later one,
# then the state machine back to operation enabled): a fault still there after its resets over this long, each
# period run on time, is one that stays (torque off, latched ``drive_fault``); one cleared sooner was a rest.
DRIVE_FAULT_CLEAR_S: Final = 0.010
HOLD_RETREAT_STEP_M: Final = 1e-3  # a hold's retreat is told each time it has backed away by another this much
CONFLICT_TRIP: Final = "command_conflict"  # a command conflicting with an accepted one (stream_gate.py)
_NO_TICK: Final = -(1 << 62)  # no tick run yet (an int, not None: the tick is stored every tick, unboxed)


@dataclass
class SlaveCounters:
    commands: int = 0  # accepted into the playout buffer
    discarded_blocked: int = 0  # arrived while blocked (a peer missing, e-stop, latched, torque off)
    soft_limit: int = 0  # model state or reference outside the soft limits
    overflow: int = 0  # arrivals beyond MAX_ARRIVALS_PER_TICK in one tick
    conflicts: int = 0  # commands conflicting with an accepted one (same epoch and tick, another payload)
    resumes: int = 0
    hold_retreats: int = 0  # holds that backed away by HOLD_RETREAT_STEP_M or more from a push
    hold_retreat_max_m: float = 0.0  # the farthest a hold backed away from where it began
    rests: dict = field(default_factory=dict)  # by reason: link, watchdog, estop, drive, and the trips
    torque_offs: int = 0
    drive_faults: int = 0
    drive_faults_persistent: int = 0  # faults a reset did not clear (torque off, latched)
    stalls: int = 0  # times this process was not run on time (the tick index jumped)
    stalled_ticks: int = 0
    longest_stall_ticks: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def _latch_key(state) -> tuple:
    """What a latch change is: e-stop, armed, fault (not who asked last: a sender may vary its station name)."""
    return state.estop, state.armed, state.fault


class SlaveSupervisor(LatchRequests):
    def __init__(self, scenario: Scenario, latch: SafetyLatch | None = None, epoch: int = 1):
        s = scenario
        T = s.run.period_s
        self.period_s = T
        self.epoch = epoch
        self.node = SlaveNode(T, s.plant, s.nominal, s.dob, s.smc, s.link, s.safety)
        self.watchdog_ticks = at_least_one_tick(s.safety.command_watchdog_s, T)
        self.gate = StreamGate(self.node.playout.window_ticks, self.watchdog_ticks)
        self.fault_clear_ticks = at_least_one_tick(DRIVE_FAULT_CLEAR_S, T)
        self._fault_run = 0  # on-time periods a drive fault has stayed after its resets
        self.monitor = SafetyMonitor(s.safety, s.run.period_s, s.smc.enabled)
        self.plausibility = EncoderPlausibility(s.nominal.force_constant_n_per_a, s.run.period_s,
                                                s.safety.encoder_stuck_force_n,
                                                at_least_one_tick(s.safety.encoder_stuck_time_s, s.run.period_s))
        self.latch = latch if latch is not None else SafetyLatch()
        self.soft_min_m, self.soft_max_m = s.safety.soft_min_m, s.safety.soft_max_m
        self.setpoint_limit_ticks = at_least_one_tick(s.safety.setpoint_limit_time_s, T)
        self.stall = StallMask()
        self.counters = SlaveCounters()
        self.log = EventLog(T)
        self.events = self.log.events  # the log's list, in tick order (the process's reporter prints it)
        self._own_arrivals: list[CommandMessage] = []  # the supervisor's own buffer (command())
        self._arrived = self._own_arrivals  # ... or the station's list of the tick, taken as it is (commands())
        self._requests: list[LatchRequest] = []
        self._last_tick = _NO_TICK
        self._last_cseq = -1
        self._last_change = -1
        self.resting = self.latch.blocked  # not following: stopping, holding, off, or waiting to resume
        self.reason: str | None = "latched" if self.resting else None  # why it rests (None: it follows)
        if self.resting:
            self.node.hold()
        # outputs of the last update, for the loop's write to the drive and for telemetry
        self.current_a = 0.0
        self.drive_enabled = True
        self.reset_drive_fault = False
        self.last_trip: str | None = None
        self._retreat_hold = -1  # the hold (node.holds) whose retreat was told last, and in how many steps
        self._retreat_steps = 0

    # ----------------------------------------------------------------------------- inputs

    def command(self, message: CommandMessage) -> None:
        if self._arrived is not self._own_arrivals:  # after commands(): never into the caller's list
            self._own_arrivals.extend(self._arrived)
            self._arrived = self._own_arrivals
        if len(self._arrived) >= MAX_ARRIVALS_PER_TICK:
            self.counters.overflow += 1
            return
        self._arrived.append(message)

    def commands(self, messages: list[CommandMessage]) -> None:
        """The commands that arrived since the last tick, all at once (the station's hand-over): the list itself is
        taken, not copied, when nothing came before it this tick and it is within MAX_ARRIVALS_PER_TICK (the caller
        leaves it as it is until :meth:`update`, which lets go of it); otherwise each as :meth:`command`."""
        if messages and not self._arrived and len(messages) <= MAX_ARRIVALS_PER_TICK:
            self._arrived = messages
            return
        for m in messages:
            self.command(m)

    # ----------------------------------------------------------------------------- helpers

    def _event(self, tick: int, kind: str, detail: str = "") -> None:
        """A safety event (common/event_log.py): always kept."""
        self.log.safety(tick, kind, detail)

    def _rest(self, tick: int, reason: str, from_rest: bool = False) -> None:
        """Controlled stop, then hold; resting until a command is played again. ``from_rest``: the stop's setpoint
        starts at rest (it must not run on into a contact); the monitor judges the stop from the speed the axis
        has all the same, since no drive brings a moving axis to rest at once (judged from rest, a trip at speed
        would fail its stop within the overload time and go torque off, and in contact the wall's stored
        energy would then throw the free axis back)."""
        node = self.node
        node.stop(from_rest)
        self.monitor.stop_started(tick, node.velocity_m_per_s, node.periods)
        self.resting = True
        self.reason = reason
        r = self.counters.rests
        r[reason] = r.get(reason, 0) + 1
        self._event(tick, "rest", reason)

    def _torque_off(self, tick: int, reason: str) -> None:
        self.node.torque_off()
        self.monitor.stop_ended()
        self.latch.trip(reason)
        self.resting = True
        self.reason = reason
        self.counters.torque_offs += 1
        self._event(tick, "torque_off", reason)

    def _apply_requests(self, tick: int) -> None:
        latch = self.latch
        before = latch.state
        for req in self._requests:
            kind, station = req.kind.label, req.station
            if req.kind == LatchKind.ENGAGE:
                ok = latch.engage(station)
                if ok and (not self.resting or self.node.mode == FOLLOW):
                    self._rest(tick, "estop")
            elif req.kind == LatchKind.RELEASE:
                ok = latch.release(station)
            else:
                ok = latch.arm(station)
                if ok and self.node.mode == OFF:
                    self.node.hold()  # re-enabled: hold where the axis is until commands are played
            if not ok:
                self.log.repetitive(tick, "refused", f"{kind} from {station}")
            elif _latch_key(latch.state) != _latch_key(before):
                self._event(tick, kind, station)
            else:  # accepted, changed nothing (engaged again, armed again): anyone can repeat it
                self.log.repetitive(tick, "unchanged", f"{kind} from {station}")
            before = latch.state
        self._requests.clear()

    def _trip(self, tick: int, trip: str) -> None:
        self.last_trip = trip
        mode = self.node.mode
        if trip in TORQUE_OFF_TRIPS:
            if mode != OFF:
                self._torque_off(tick, trip)
            return
        self._event(tick, "trip", trip)
        self.latch.trip(trip)
        self._rest(tick, trip, from_rest=trip in FROM_REST_TRIPS)

    # ----------------------------------------------------------------------------- per tick

    def update(self, tick: int, position_encoder_m: float, fault: str | None, peers_alive: bool) -> SlaveState:
        node, counters = self.node, self.counters
        self.log.tick(tick)
        gap = 1 if self._last_tick == _NO_TICK else tick - self._last_tick
        self._last_tick = tick
        encoder_ok = math.isfinite(position_encoder_m)
        if not encoder_ok:  # nothing can be judged on it: the node keeps the last reading, the axis goes torque off
            position_encoder_m = node.position_encoder_m
        node.sense(position_encoder_m, gap)
        stall = self.stall
        measure = True if gap == 1 and tick > stall.quiet_after else stall.measure_after_gap(tick, gap)
        if gap > 1:
            counters.stalls += 1
            counters.stalled_ticks += gap - 1
            if gap - 1 > counters.longest_stall_ticks:
                counters.longest_stall_ticks = gap - 1
            self.log.repetitive(tick, "stall", str(gap - 1))
        reset_before = self.reset_drive_fault
        self.reset_drive_fault = False
        if not encoder_ok and node.mode != OFF:
            self._trip(tick, self.monitor.encoder_fault())
        if fault is not None:
            counters.drive_faults += 1
            self.reset_drive_fault = True
            node.drive_fault()
            self.log.repetitive(tick, "drive_fault", fault)
            # reset every period since, each run on time, and still there after DRIVE_FAULT_CLEAR_S: it stays
            self._fault_run = self._fault_run + 1 if reset_before and gap == 1 else 0
            if self._fault_run >= self.fault_clear_ticks:
                counters.drive_faults_persistent += 1
                if node.mode != OFF:
                    self._torque_off(tick, "drive_fault")
            elif node.mode != OFF and self._fault_run == 0:  # (a fault still clearing does not stop it again)
                self._rest(tick, "drive")
        else:
            self._fault_run = 0
        if self._requests:
            self._apply_requests(tick)
        if not self.resting and self.latch.store_error is not None:  # the latch cannot keep its word: stop
            self._rest(tick, "latch_store")
        if not peers_alive and not self.resting and counters.commands > 0:
            self._rest(tick, "link")
        mode = node.mode
        monitor = self.monitor
        if mode != OFF and fault is None and encoder_ok:
            if self.plausibility.check(position_encoder_m, node.current_a, gap):
                self._trip(tick, monitor.encoder_stuck())  # not the axis's reading: nothing below can judge it
                mode = node.mode
        else:
            self.plausibility.reset()
        if mode != OFF:
            v = node.velocity_m_per_s
            if mode == FOLLOW:
                trip = monitor.check(position_encoder_m, v, node.dob_estimate_n, node.current_a, gap,
                                     node.following_error_m)
                if trip is None and node.limits.active_ticks > self.setpoint_limit_ticks:
                    trip = monitor.setpoint_limit()
            else:  # stopping or holding: the stop is watched, and the position window
                trip = monitor.check_hard(position_encoder_m)
                if trip is None and monitor.stopping:
                    trip = monitor.stop_check(tick, v, gap)
            if trip is not None:
                self._trip(tick, trip)
        arrived = self._arrived
        if arrived:
            if not peers_alive or self.latch.blocked or node.mode == OFF:
                counters.discarded_blocked += len(arrived)
            else:
                gate, due = self.gate, node.playout.due_tick(tick)
                lo, hi = self.soft_min_m, self.soft_max_m
                if len(arrived) > BURST_PACKETS and is_backlog(tick, [m.command.seq for m in arrived],
                                                               node.playout.offset_ticks, self.watchdog_ticks):
                    measure = False  # a backlog (common/playout.py): not measured
                for i in range(len(arrived)):
                    msg = arrived[i]
                    cmd = msg.command
                    if gate.offer(tick, msg.epoch, msg.n, cmd.seq, due, msg):
                        if gate.conflicted:
                            gate.conflicted = False
                            counters.conflicts += 1
                            self._trip(tick, CONFLICT_TRIP)
                            counters.discarded_blocked += len(arrived) - i - 1
                            break
                        continue
                    if gate.epoch_changed or gate.rebased:  # a new time line: a new sender, or the live one of
                        # a stream the gate followed in its past (a replay), re-anchored on (stream_gate.py)
                        self._event(tick, "epoch" if gate.epoch_changed else "reanchor", str(msg.epoch))
                        gate.epoch_changed = gate.rebased = False
                        node.new_sender()
                        due = NO_DUE
                    if not (lo <= cmd.model_position_m <= hi and lo <= cmd.reference_position_m <= hi):
                        counters.soft_limit += 1
                        continue
                    counters.commands += 1
                    node.playout.push(tick, cmd.seq, cmd, measure)
            if arrived is self._own_arrivals:
                arrived.clear()
            else:  # the station's list: let go of it (no list emptied and grown again each tick)
                self._arrived = self._own_arrivals
        if self.resting and self.latch.blocked:  # no command is played while the latch holds the axis
            node.playout.clear_pending()
        self.current_a = node.control(tick)
        if node.mode == HOLD:  # where this tick's setpoint is
            self._tell_retreat(tick)
        self.drive_enabled = node.mode != OFF
        cseq = node.command_seq
        if cseq != self._last_cseq:
            self._last_cseq = cseq
            self._last_change = tick
            self.gate.played(cseq)
            if self.resting and node.mode == FOLLOW:
                self.resting = False
                self.reason = None
                self.monitor.stop_ended()
                counters.resumes += 1
                self._event(tick, "resume")
        elif not self.resting and cseq >= 0 and tick - self._last_change >= self.watchdog_ticks:
            self._rest(tick, "watchdog")
        return node.state(tick)

    def _tell_retreat(self, tick: int) -> None:
        node, counters = self.node, self.counters
        d = node.hold_retreat_m
        if d > counters.hold_retreat_max_m:
            counters.hold_retreat_max_m = d
        steps = int(d / HOLD_RETREAT_STEP_M)
        if node.holds != self._retreat_hold:
            self._retreat_hold, self._retreat_steps = node.holds, 0
        if steps > self._retreat_steps:
            if self._retreat_steps == 0:
                counters.hold_retreats += 1
            self._retreat_steps = steps
            self._event(tick, "hold_retreat", f"{1e3 * d:.1f} mm from where it stopped, "
                                              f"disturbance {node.dob_estimate_n:.1f} N")

    # ----------------------------------------------------------------------------- telemetry

    @property
    def latch_code(self) -> int:
        """The latch as reported to the other stations: a change once its store holds it (slave/latch.py)."""
        latch = self.latch
        s = latch.reported
        if latch.store_error is not None:  # nothing certain is kept: stopped, and said so
            return LATCH_ESTOP_UNSTORED if s.estop else LATCH_UNSTORED
        return LATCH_ESTOP if s.estop else (LATCH_DISARMED if not s.armed else LATCH_ARMED)

    @property
    def stopping(self) -> bool:
        return self.node.mode == STOP

    def summary(self) -> dict:
        node = self.node
        self.log.finish()
        return {"counters": self.counters.to_dict(), "gate": self.gate.counts(), "trips": self.monitor.counts(),
                "latch": self.latch.counts(), "setpoint": {"feedforward_clipped": node.limits.ff_clipped,
                                                           "setpoint_clipped": node.limits.setpoint_clipped},
                "playout": {"late": node.playout.late, "superseded": node.playout.superseded,
                            "overflow": node.playout.overflow, "peak_pending": node.playout.peak_pending,
                            "max_pending": node.playout.max_pending},
                "following": {"checks": self.monitor.following_checks,
                              "peak_error_m": self.monitor.following_error_peak_m},
                "feedback": {"still_force_peak_n": self.plausibility.peak_n},
                "events": [list(e) for e in self.events], "event_log": self.log.counts()}
