"""The slave process's tick k: its inboxes drained into the station's inputs, the station stepped, the state (and
a due environment model) put and the row handed to the telemetry batcher (slave/process.py builds one
:class:`SlaveTick` and gives it to the real-time loop; compiled with the station, so that the tick is native
code; what it calls out to is zenoh's put, the liveliness flag and the batcher's hand-over queue).

    commands       commands drained and decoded (each one's sender tick logged in ``arrivals``, with --out)
    inputs         SlaveInputs(commands, latch requests, peers alive, refusals so far)
    outputs, row   station.tick(k, inputs)
    put            encode_state(n, state, ts, epoch, mode, latch), ts = the clock at encode (a slave tick is
                   only ever run live); encode_model(m, model, ts, epoch) when one is due (a bilateral run)
    row            (k, k T, lateness, compute time, skipped, *station row) to ``tel.add``; skipped: the ticks not
                   run before this one (the loop does not compute them: the motor ran on meanwhile)
"""

from __future__ import annotations

from typing import Any, Callable

from common.codec import Decoder, encode_model, encode_state
from common.messages import CommandMessage
from common.send_stamp import SendStamp
from common.transport.arrivals import ArrivalLog
from common.transport.decoded import decoded_commands, latch_requests
from common.transport.inbox import ChannelInbox, KeyedInbox
from common.transport.telemetry import TelemetryBatcher
from slave.station import SlaveInputs, SlaveStation


class SlaveTick:
    """``tick(k)``: one tick of the slave process (the module docstring). ``loop``: the real-time loop (its
    last lateness and compute time go in the row); ``put_model``: None unless the run is bilateral."""

    def __init__(self, station: SlaveStation, dec: Decoder, keys: Any, inbox: ChannelInbox, latch_inbox: KeyedInbox,
                 peers_up: Any, loop: Any, put: Callable[[bytes], Any], put_model: Callable[[bytes], Any] | None,
                 tel: TelemetryBatcher, arrivals: ArrivalLog | None, epoch: int) -> None:
        self.station = station
        self.dec = dec
        self.keys = keys
        self.inbox = inbox
        self.latch_inbox = latch_inbox
        self.peers_up = peers_up
        self.loop = loop
        self.stamp = SendStamp(loop)
        self.put = put
        self.put_model = put_model
        self.tel = tel
        self.arrivals = arrivals
        self.epoch = epoch
        self.period_s: float = station.period_s
        self.sent = 0  # states published
        self.models_sent = 0
        self.last_tick = -1

    def tick(self, k: int) -> None:
        dec = self.dec
        commands: list[CommandMessage] = decoded_commands(self.inbox, dec)
        arrivals = self.arrivals
        if arrivals is not None:  # the link as received (netem.replay): each command's sender tick, at this tick
            for m in commands:
                arrivals.add(k, m.command.seq)
        inputs = SlaveInputs(commands, latch_requests(self.keys, self.latch_inbox, dec), bool(self.peers_up.value),
                             dec.refused)
        out, row = self.station.tick(k, inputs)
        self.put(encode_state(self.sent, out.state, self.stamp.at(k, True), self.epoch, out.mode, out.latch))
        self.sent += 1
        model = out.model
        if model is not None and self.put_model is not None:
            self.put_model(encode_model(self.models_sent, model, self.stamp.at(k, True), self.epoch))
            self.models_sent += 1
        gap = k - self.last_tick - 1  # ticks not run before this one
        self.last_tick = k
        loop = self.loop
        self.tel.add((k, k * self.period_s, loop.last_lateness_s, loop.last_compute_s, float(gap), *row))
