"""The master's supervision, one tick at a time: when to command, and on which slave state to anchor.

Per tick k, with whether the peers' liveliness tokens are there and the messages that arrived since
the last tick (:meth:`state`, :meth:`engage`, :meth:`release`, :meth:`arm`):

    latch       an e-stop engage (from any station) stops the commanding; a release (from a release
                station, the master's) alone does not restart it; an arm (from an arm station, the master's,
                once released) does, as the slave's latch does (a request the slave refuses, refused here too);
                logged (:attr:`log`, common/event_log.py): each change kept, refused and unchanged
                requests rate-limited and summarised per second
    link        commanding needs the peers' tokens and no e-stop; when that is lost the master stops
                publishing (it keeps stepping its model and reference), and when it is back it forgets its
                playout history, waits for a fresh slave state, re-anchors its nominal model on that
                position and commands again. At its tick 0 with the peers there and no slave state yet it
                commands at once from the scenario's initial position (as master and slave started
                together, and the lockstep simulator, do); a master that joins a running slave (states
                already arriving) anchors on the newest of them. A master whose ticks were not run for at least
                the slave's command watchdog (a device master: a reference master computes them late;
                safety.command_watchdog_s: the slave has rested, its virtual slave bridged only that long) loses
                the link the same way and re-anchors (``stall_relinks``)
    states      through the stream gate (common/stream_gate.py: the slave's epoch, conflicts, duplicates,
                stale, too far ahead); a new slave epoch (a restarted slave) is a new time line: re-anchor;
                a backlog (common/playout.py is_backlog) is not measured
    conflict    a state with the (epoch, tick) of one accepted but another payload: someone else publishes
                on the slave's stream, and whichever copy came first may be the forged one. From then on
                neither is trusted: the playout buffer is dropped (a forged state still waiting is never
                played), the slave's mode and latch are shown as unknown (-1), the master stops commanding
                and waits until ``silence`` ticks (safety.command_watchdog_s) have passed without a conflict,
                then re-anchors on a fresh state as after a lost link
    shown       the slave's mode and latch (:attr:`slave_mode`, :attr:`slave_latch`: telemetry, recording)
                are those of the state the master plays, not of the newest arrival: a state played has
                waited out the playout delay, within which a genuine copy racing a forged one arrives and
                conflicts; a forged state can only be shown if its genuine copy comes later than the
                playout delay (it would then have been late anyway)
    command     node.step(k); published (returned) while linked, numbered n = 0, 1, ... in this epoch
    feedback    (bilateral runs, ``feedback`` set: master/haptic.py) the force estimate of each accepted
                state goes to the force renderer, and an environment model (:meth:`model`) of the slave
                epoch followed, while its states are trusted, and not made later than MODEL_LEAD_TICKS after
                the newest state accepted (the renderer orders models by the tick they were made: one forged
                far ahead would make it refuse every genuine one after it); a new slave epoch restarts the
                renderer's message order

``live=False`` marks a tick computed late under the loop's skip policy (the reference mode's master
computes the ticks it missed: its models are pure functions of time); their arrivals are not counted
as delay measurements (common/playout.StallMask). A master with a device (master.kind = "device")
cannot compute ticks it missed (the device's position then was not measured): its tick index jumps,
and the node advances its nominal model over the ticks not run under the current held meanwhile,
which is what the slave's virtual slave does while it bridges the missing commands (slave/node.py),
so that the next command re-anchors it exactly. Nothing here reads a clock or a socket.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Final

from common.event_log import EventLog
from common.latch_requests import LatchKind, LatchRequest, LatchRequests
from common.messages import CommandMessage, ModelMessage, SlaveState, StateMessage
from common.params import Scenario
from common.playout import BURST_PACKETS, NO_DUE, StallMask, is_backlog
from common.stream_gate import StreamGate
from master.feedback import FeedbackRenderer
from master.node import MasterNode
from common.params.ticks import at_least_one_tick

# The link state (MasterSupervisor.link): DOWN, not commanding (before the first command, or since the link
# was lost); ANCHORING, waiting for a fresh slave state to anchor the nominal model on; UP, commanding.
LINK_DOWN: Final = 0
LINK_ANCHORING: Final = 1
LINK_UP: Final = 2
LINK_NAMES: Final = ("down", "anchoring", "up")
# The e-stop latch (MasterSupervisor.estop_state): CLEAR, no e-stop since the last arm (or ever); ENGAGED, an e-stop
# seen and no release since; RELEASED, released but not armed (a release alone does not restart the commanding).
# An engage makes it ENGAGED from any state, a release from a release station ENGAGED -> RELEASED, an arm from an
# arm station RELEASED -> CLEAR (an arm while ENGAGED is refused, as the slave refuses it).
ESTOP_CLEAR: Final = 0
ESTOP_ENGAGED: Final = 1
ESTOP_RELEASED: Final = 2
ESTOP_NAMES: Final = ("clear", "engaged", "released")
_NO_TICK: Final = -(1 << 62)  # no tick run yet (an int, not None: the tick is stored every tick, unboxed)
_MAX_ARRIVALS: Final = 4096  # states kept of one tick (the rest are not taken)
# a model rides the backward link behind the state of the tick it was made at (one FIFO schedule): it may come
# ahead of the newest state accepted only by states lost
MODEL_LEAD_TICKS: Final = 100


@dataclass
class MasterCounters:
    states: int = 0  # accepted into the playout buffer
    links_lost: int = 0
    links_regained: int = 0
    ticks_commanding: int = 0
    skipped_stepped: int = 0  # ticks computed late (live=False)
    engages: int = 0
    releases: int = 0
    arms: int = 0
    arms_refused: int = 0
    releases_refused: int = 0  # a release from a station not in release_stations
    models: int = 0  # environment models passed to the renderer (bilateral)
    models_refused: int = 0  # of another epoch than the slave's followed, while untrusted, or too far ahead
    gaps: int = 0  # times the tick index jumped (a device master not run on time)
    stall_relinks: int = 0  # of them at least the slave's command watchdog long: re-anchored as after a lost link
    conflicts: int = 0  # states conflicting with an accepted one (same epoch and n, another payload)
    untrusted_ticks: int = 0  # ticks not commanding because of a recent conflict

    def to_dict(self) -> dict:
        return asdict(self)


class MasterSupervisor(LatchRequests):
    def __init__(self, scenario: Scenario, epoch: int = 1, arm_stations=("master",), release_stations=("master",)):
        s = scenario
        T = s.run.period_s
        self.period_s = T
        self.epoch = epoch
        self.node = MasterNode(T, s.plant, s.nominal, s.cdob, s.controller, s.link, s.reference, s.start)
        self.node.anchor(s.plant.initial_position_m)
        silence = at_least_one_tick(s.safety.command_watchdog_s, T)
        self.watchdog_ticks = silence
        self.gate = StreamGate(self.node.playout.window_ticks, silence)
        self.arm_stations = frozenset(arm_stations)
        self.release_stations = frozenset(release_stations)  # the slave's rule (slave/latch.py): the others refused
        self.stall = StallMask()
        self.counters = MasterCounters()
        self.n = 0  # publish number of the next command
        self.link = LINK_DOWN
        self.estop_state = ESTOP_CLEAR
        self.log = EventLog(T)  # engage, release, arm, epoch, conflict: kept; refused, unchanged: rate-limited
        self._first_tick = _NO_TICK
        self._own_arrivals: list[StateMessage] = []  # the supervisor's own buffer (state())
        self._arrived = self._own_arrivals  # ... or the station's list of the tick, taken as it is (states())
        self._requests: list[LatchRequest] = []
        self._last_sseq = -1
        self._newest_state_seq = -1  # of the slave epoch followed (a model is bounded by it)
        self.slave_mode = -1  # the slave's node mode and latch, of the state played (-1: unknown)
        self.slave_latch = -1
        self.silence_ticks = silence
        self._conflict_tick: int | None = None  # the newest conflict's local tick, while untrusted
        size = 1
        while size < self.node.playout.window_ticks + 2:
            size <<= 1
        self._shown_mask = size - 1  # by slave tick mod size: the message of the state accepted (its mode and latch)
        self._shown: list[StateMessage | None] = [None] * size
        self.feedback: FeedbackRenderer | None = None  # bilateral: receive_force, receive_model, new_sender
        self._models: list[ModelMessage] = []
        self._last_tick = _NO_TICK

    # ----------------------------------------------------------------------------- inputs

    def state(self, message: StateMessage) -> None:
        if self._arrived is not self._own_arrivals:  # after states(): never into the caller's list
            self._own_arrivals.extend(self._arrived)
            self._arrived = self._own_arrivals
        if len(self._arrived) < _MAX_ARRIVALS:
            self._arrived.append(message)

    def states(self, messages: list[StateMessage]) -> None:
        """The states that arrived since the last tick, all at once (the station's hand-over): the list itself is
        taken, not copied, when nothing came before it this tick and it is within the bound (the caller leaves it
        as it is until :meth:`update`, which lets go of it); otherwise each as :meth:`state`."""
        if messages and not self._arrived and len(messages) <= _MAX_ARRIVALS:
            self._arrived = messages
            return
        for m in messages:
            self.state(m)

    def model(self, message: ModelMessage) -> None:
        """A ModelMessage (common/messages.py) of the slave's environment estimate."""
        if len(self._models) < 256:
            self._models.append(message)

    def _apply_requests(self, tick: int) -> None:
        c, log = self.counters, self.log
        for req in self._requests:
            station = req.station
            kind = req.kind.label
            changed = False
            state = self.estop_state
            if req.kind == LatchKind.ENGAGE:
                changed = state == ESTOP_CLEAR
                c.engages += changed
                self.estop_state = ESTOP_ENGAGED
            elif req.kind == LatchKind.RELEASE and station in self.release_stations:
                c.releases += 1
                changed = state == ESTOP_ENGAGED
                if changed:
                    self.estop_state = ESTOP_RELEASED
            elif req.kind == LatchKind.ARM and station in self.arm_stations and state != ESTOP_ENGAGED:
                changed = state != ESTOP_CLEAR
                c.arms += changed
                self.estop_state = ESTOP_CLEAR
            else:
                if req.kind == LatchKind.ARM:  # (not an arm station, or not released first: the slave refuses it)
                    c.arms_refused += 1
                else:
                    c.releases_refused += 1
                log.repetitive(tick, "refused", f"{kind} from {station}")
                continue
            if changed:
                log.safety(tick, kind, station)
            else:  # accepted, changed nothing: anyone can repeat it
                log.repetitive(tick, "unchanged", f"{kind} from {station}")
        self._requests.clear()

    # ----------------------------------------------------------------------------- per tick

    def update(self, tick: int, peers_alive: bool, live: bool = True) -> CommandMessage | None:
        node, c = self.node, self.counters
        if self._first_tick == _NO_TICK:
            self._first_tick = tick
        stall = self.stall
        last = self._last_tick
        self._last_tick = tick
        if last == _NO_TICK or tick - last == 1:
            gap = 1
            measure = True if live and tick > stall.quiet_after else stall.measure(tick, live)
        else:  # the tick index jumped: a device master not run on time
            gap = tick - last
            c.gaps += 1
            measure = stall.measure_after_gap(tick, gap)
        if not live:
            c.skipped_stepped += 1
        self.log.tick(tick)
        if self._requests:
            self._apply_requests(tick)
        if self._conflict_tick is not None and tick - self._conflict_tick >= self.silence_ticks:
            self._conflict_tick = None  # quiet again: anchor on a fresh state
        ok = peers_alive and self.estop_state == ESTOP_CLEAR and self._conflict_tick is None
        if self._conflict_tick is not None:
            c.untrusted_ticks += 1
        arrived = self._arrived
        link = self.link
        if gap - 1 >= self.watchdog_ticks and link == LINK_UP:
            # the commands stopped for at least the slave's command watchdog: it has rested, and its virtual slave
            # bridged only that long; the model run on under the held current over the whole gap is no longer the
            # slave's. As after a lost link: re-anchor on the slave's newest state (and re-join it from there)
            link = LINK_DOWN
            c.links_lost += 1
            c.stall_relinks += 1
        if link == LINK_UP and not ok:
            link = LINK_DOWN
            c.links_lost += 1
        elif link == LINK_DOWN and ok:
            if c.ticks_commanding == 0 and tick == self._first_tick and not arrived:
                link = LINK_UP  # started together with the slave: command from the initial position
            else:
                node.reset_link()
                link = LINK_ANCHORING  # wait for a fresh state to anchor on
        fb = self.feedback
        if arrived:
            gate = self.gate
            due = node.playout.due_tick(tick)
            mask, shown = self._shown_mask, self._shown
            anchor_on: SlaveState | None = None  # anchoring: on the newest state accepted this tick, not the oldest
            if len(arrived) > BURST_PACKETS and is_backlog(tick, [m.state.seq for m in arrived],
                                                           node.playout.offset_ticks, self.watchdog_ticks):
                measure = False  # a backlog (common/playout.py): not measured
            for msg in arrived:
                st = msg.state
                if gate.offer(tick, msg.epoch, msg.n, st.seq, due, msg):
                    if gate.conflicted:
                        gate.conflicted = False
                        self._conflicted(tick)
                        ok = False
                        due = NO_DUE
                        if link == LINK_UP:
                            c.links_lost += 1
                        link = LINK_DOWN
                    continue
                if gate.epoch_changed or gate.rebased:
                    self.log.safety(tick, "epoch" if gate.epoch_changed else "reanchor", str(msg.epoch))
                    self._newest_state_seq = -1
                    anchor_on = None
                    if gate.epochs_adopted > 1 or gate.rebased:  # a restarted slave, or the live one of a stream
                        # followed in its past (a replay, stream_gate.py): its ticks are a new time line
                        node.reset_link()
                        if fb is not None:
                            fb.new_sender()
                        due = NO_DUE
                        if link == LINK_UP:
                            c.links_lost += 1
                        link = LINK_ANCHORING if ok else LINK_DOWN
                    gate.epoch_changed = gate.rebased = False
                c.states += 1
                if st.seq > self._newest_state_seq:
                    self._newest_state_seq = st.seq
                if fb is not None:
                    fb.receive_force(st.seq, st.force_n, st.position_m, st.velocity_m_per_s)
                if link == LINK_ANCHORING:
                    if not ok:
                        continue
                    if anchor_on is None or st.seq > anchor_on.seq:
                        anchor_on = st
                node.playout.push(tick, st.seq, st, measure)
                shown[st.seq & mask] = msg  # (a reference: no int boxed per state)
            if anchor_on is not None and link == LINK_ANCHORING:
                node.anchor(anchor_on.position_m, tick * self.period_s)
                gap = 1  # the model starts at the anchor now: nothing to bridge
                link = LINK_UP
                if c.ticks_commanding > 0:  # commanded before: the link is regained
                    c.links_regained += 1
            if arrived is self._own_arrivals:
                arrived.clear()
            else:  # the station's list: let go of it (no list emptied and grown again each tick)
                self._arrived = self._own_arrivals
        if self._models:
            trusted = self._conflict_tick is None
            lead = self._newest_state_seq + MODEL_LEAD_TICKS
            for mm in self._models:
                if fb is not None and mm.epoch == self.gate.epoch and trusted and mm.model.seq <= lead:
                    c.models += 1
                    fb.receive_model(mm.model)
                else:
                    c.models_refused += 1
            self._models.clear()
        if link == LINK_ANCHORING and not ok:
            link = LINK_DOWN
        self.link = link
        cmd = node.step(tick, gap)
        sseq = node.slave_seq
        if sseq != self._last_sseq:
            self._last_sseq = sseq
            self.gate.played(sseq)
            played = self._shown[sseq & self._shown_mask]
            if self._conflict_tick is None and sseq >= 0 and played is not None and played.state.seq == sseq:
                self.slave_mode, self.slave_latch = played.mode, played.latch
        if link != LINK_UP:
            return None
        out = CommandMessage(self.n, self.epoch, tick * self.period_s, cmd)
        self.n += 1
        c.ticks_commanding += 1
        return out

    def _conflicted(self, tick: int) -> None:
        """A conflicting state: nothing of the slave's stream is trusted until ``silence_ticks`` without one (the
        caller takes the link down)."""
        c = self.counters
        c.conflicts += 1
        if self._conflict_tick is None:
            self.log.safety(tick, "conflict", "slave states: untrusted, not commanding")
        else:
            self.log.repetitive(tick, "conflict", "slave states")
        self._conflict_tick = tick
        self.node.reset_link()  # a forged state still waiting is never played
        self.slave_mode = self.slave_latch = -1

    @property
    def linked(self) -> bool:
        """Commanding (the link is up)."""
        return self.link == LINK_UP

    @property
    def estop(self) -> bool:
        """An e-stop was seen and no arm since (engaged, or released and not armed)."""
        return self.estop_state != ESTOP_CLEAR

    def summary(self) -> dict:
        node = self.node
        self.log.finish()
        return {"counters": self.counters.to_dict(), "gate": self.gate.counts(),
                "playout": {"late": node.playout.late, "superseded": node.playout.superseded,
                            "overflow": node.playout.overflow},
                "commands_sent": self.n, "estop": self.estop, "estop_state": ESTOP_NAMES[self.estop_state],
                "events": [list(e) for e in self.log.events], "event_log": self.log.counts()}
