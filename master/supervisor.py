"""The master's supervision, one tick at a time: when to command, and on which slave state to anchor.

Per tick k, with whether the peers' liveliness tokens are there and the messages that arrived since
the last tick (:meth:`state`, :meth:`engage`, :meth:`release`, :meth:`arm`):

    latch       an e-stop engage (from any station) stops the commanding; a release alone does not
                restart it; an arm (from an arm station, the master's) does, as the slave's latch does
    link        commanding needs the peers' tokens and no e-stop; when that is lost the master stops
                publishing (it keeps stepping its model and reference), and when it is back it forgets its
                playout history, waits for a fresh slave state, re-anchors its nominal model on that
                position and commands again. At its tick 0 with the peers there and no slave state yet it
                commands at once from the scenario's initial position (as master and slave started
                together, and the lockstep simulator, do); a master that joins a running slave (states
                already arriving) anchors on the newest of them
    states      through the stream gate (common/stream_gate.py: the slave's epoch, duplicates, stale,
                too far ahead); a new slave epoch (a restarted slave) is a new time line: re-anchor
    command     node.step(k); published (returned) while linked, numbered n = 0, 1, ... in this epoch
    feedback    (bilateral runs, ``feedback`` set: master/haptic.py) the force estimate of each accepted
                state goes to the force renderer, and an environment model (:meth:`model`) of the slave
                epoch followed; a new slave epoch restarts the renderer's message order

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
from typing import Any

from common.latch_requests import LatchRequests
from common.messages import CommandMessage, ModelMessage, StateMessage
from common.params import Scenario
from common.playout import StallMask
from common.stream_gate import StreamGate
from master.node import MasterNode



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
    models: int = 0  # environment models passed to the renderer (bilateral)
    models_refused: int = 0  # of another epoch than the slave's followed
    gaps: int = 0  # times the tick index jumped (a device master not run on time)

    def to_dict(self) -> dict:
        return asdict(self)


class MasterSupervisor(LatchRequests):
    def __init__(self, scenario: Scenario, epoch: int = 1, arm_stations=("master",)):
        s = scenario
        T = s.run.period_s
        self.period_s = T
        self.epoch = epoch
        self.node = MasterNode(s)
        self.node.anchor(s.plant.initial_position_m)
        silence = max(1, int(round(s.safety.command_watchdog_s / T)))
        self.gate = StreamGate(self.node.playout.window_ticks, silence)
        self.arm_stations = frozenset(arm_stations)
        self.stall = StallMask()
        self.counters = MasterCounters()
        self.n = 0  # publish number of the next command
        self.linked = False
        self.anchoring = False
        self.ever = False  # commanded at least once
        self.estop = False  # an e-stop was seen and no arm since
        self._first_tick: int | None = None
        self._arrived: list[StateMessage] = []
        self._requests: list[tuple[str, str]] = []
        self._last_sseq = -1
        self.slave_mode = -1  # the slave's node mode and latch, from its newest accepted state
        self.slave_latch = -1
        self.feedback: Any = None  # bilateral: the FeedbackRenderer (receive_force, receive_model, new_sender)
        self._models: list[ModelMessage] = []
        self._last_tick: int | None = None

    # ----------------------------------------------------------------------------- inputs

    def state(self, message: StateMessage) -> None:
        if len(self._arrived) < 4096:
            self._arrived.append(message)

    def model(self, message: ModelMessage) -> None:
        """A ModelMessage (common/messages.py) of the slave's environment estimate."""
        if len(self._models) < 256:
            self._models.append(message)

    def _apply_requests(self) -> None:
        c = self.counters
        for kind, station in self._requests:
            if kind == "engage":
                c.engages += not self.estop
                self.estop = True
            elif kind == "release":
                c.releases += 1
            elif station in self.arm_stations:
                c.arms += self.estop
                self.estop = False
            else:
                c.arms_refused += 1
        self._requests.clear()

    # ----------------------------------------------------------------------------- per tick

    def update(self, tick: int, peers_alive: bool, live: bool = True) -> CommandMessage | None:
        node, c = self.node, self.counters
        if self._first_tick is None:
            self._first_tick = tick
        stall = self.stall
        last = self._last_tick
        self._last_tick = tick
        if last is None or tick - last == 1:
            gap = 1
            measure = True if live and tick > stall.quiet_after else stall.measure(tick, live)
        else:  # the tick index jumped: a device master not run on time
            gap = tick - last
            c.gaps += 1
            measure = stall.measure_after_gap(tick, gap)
        if not live:
            c.skipped_stepped += 1
        if self._requests:
            self._apply_requests()
        ok = peers_alive and not self.estop
        arrived = self._arrived
        if self.linked and not ok:
            self.linked = False
            c.links_lost += 1
        elif not self.linked and not self.anchoring and ok:
            if not self.ever and tick == self._first_tick and not arrived:
                self.linked = True  # started together with the slave: command from the initial position
            else:
                node.reset_link()
                self.anchoring = True  # wait for a fresh state to anchor on
        fb = self.feedback
        if arrived:
            gate = self.gate
            due = node.playout.due_tick(tick)
            newest = None
            for msg in arrived:
                st = msg.state
                if gate.offer(tick, msg.epoch, msg.n, st.seq, due):
                    continue
                if gate.epoch_changed:
                    gate.epoch_changed = False
                    if gate.epochs_adopted > 1:  # a restarted slave: its ticks are a new time line
                        node.reset_link()
                        if fb is not None:
                            fb.new_sender()
                        due = None
                        if self.linked:
                            self.linked = False
                            c.links_lost += 1
                        self.anchoring = ok
                c.states += 1
                if fb is not None:
                    fb.receive_force(st.seq, st.force_n)
                if self.anchoring:
                    if not ok:
                        continue
                    node.anchor(st.position_m, tick * self.period_s)
                    self.anchoring = False
                    self.linked = True
                    if self.ever:
                        c.links_regained += 1
                node.playout.push(tick, st.seq, st, measure)
                newest = msg
            arrived.clear()
            if newest is not None:
                self.slave_mode, self.slave_latch = newest.mode, newest.latch
        if self._models:
            for mm in self._models:
                if fb is not None and mm.epoch == self.gate.epoch:
                    c.models += 1
                    fb.receive_model(mm.model)
                else:
                    c.models_refused += 1
            self._models.clear()
        if self.anchoring and not ok:
            self.anchoring = False
        cmd = node.step(tick, gap)
        if node.slave_seq != self._last_sseq:
            self._last_sseq = node.slave_seq
            self.gate.played(node.slave_seq)
        if not self.linked:
            return None
        self.ever = True
        out = CommandMessage(self.n, self.epoch, tick * self.period_s, cmd)
        self.n += 1
        c.ticks_commanding += 1
        return out

    def summary(self) -> dict:
        node = self.node
        return {"counters": self.counters.to_dict(), "gate": self.gate.counts(),
                "playout": {"late": node.playout.late, "superseded": node.playout.superseded,
                            "overflow": node.playout.overflow},
                "commands_sent": self.n, "estop": self.estop}
