"""The master process's tick k: its inboxes drained into the station's inputs, the station stepped, the command
put and the row handed to the telemetry batcher (master/process.py builds one :class:`MasterTick` and gives it to
the real-time loop; compiled with the station, so that the tick is native code; what it calls out to is zenoh's
put, the liveliness flag and the batcher's hand-over queue).

    samples        operator samples drained and decoded (with --operator-input; ``trace`` keeps those taken)
    states         slave states drained and decoded (each one's sender tick logged in ``arrivals``, with --out)
    models         environment models drained and decoded (a bilateral run)
    inputs         MasterInputs(states, models, latch requests, peers alive, live, refusals so far, samples)
    command, row   station.tick(k, inputs)
    put            encode_command(n, command, ts, epoch), ts = stamp.at(k, live): the clock at encode for a tick
                   run live, the tick's deadline t0 + k T for one computed late under the skip policy
    row            (k, k T, lateness, compute time, skipped, *station row) to ``tel.add``; skipped: 1 on a row
                   computed late (a reference master), the ticks not run before this one (a device master,
                   which does not compute them)
"""

from __future__ import annotations

import time
from typing import Any, Callable

from common.codec import Decoder, encode_command
from common.messages import OperatorSample, StateMessage
from common.send_stamp import SendStamp
from common.transport.arrivals import ArrivalLog
from common.transport.decoded import decoded_models, decoded_operator, decoded_states, latch_requests
from common.transport.inbox import ChannelInbox, KeyedInbox
from common.transport.telemetry import TelemetryBatcher
from master.station import MasterInputs, MasterStation

MAX_TRACE = 20_000_000  # operator samples kept for the trace (a day at 240 Hz)

# one row of the operator trace: (master tick, n, epoch, browser ms, target m, wall ms at the drain)
TraceRow = tuple[int, int, int, float, float, float]


class MasterTick:
    """``tick(k, live)``: one tick of the master process (the module docstring). ``loop``: the real-time loop
    (its last lateness and compute time go in the row); ``put_direct``: also publish on the direct key."""

    def __init__(self, station: MasterStation, dec: Decoder, keys: Any, inbox: ChannelInbox,
                 model_inbox: ChannelInbox | None, latch_inbox: KeyedInbox, op_inbox: ChannelInbox | None,
                 peers_up: Any, loop: Any, put: Callable[[bytes], Any], put_direct: Callable[[bytes], Any] | None,
                 tel: TelemetryBatcher, arrivals: ArrivalLog | None, epoch: int) -> None:
        self.station = station
        self.dec = dec
        self.keys = keys
        self.inbox = inbox
        self.model_inbox = model_inbox
        self.latch_inbox = latch_inbox
        self.op_inbox = op_inbox
        self.peers_up = peers_up
        self.loop = loop
        self.stamp = SendStamp(loop)
        self.put = put
        self.put_direct = put_direct
        self.tel = tel
        self.arrivals = arrivals
        self.epoch = epoch
        self.period_s: float = station.period_s
        self.bilateral: bool = station.bilateral
        self.last_tick = -1
        self.trace: list[TraceRow] = []

    def tick(self, k: int, live: bool = True) -> None:
        dec = self.dec
        samples: list[OperatorSample] | None = None
        drained_ms = 0.0
        if self.op_inbox is not None:
            samples = decoded_operator(self.op_inbox, dec)
            if samples:
                drained_ms = time.time() * 1e3
        states: list[StateMessage] = decoded_states(self.inbox, dec)
        arrivals = self.arrivals
        if arrivals is not None:  # the link as received (netem.replay): each state's sender tick, at this tick
            for m in states:
                arrivals.add(k, m.state.seq)
        models = decoded_models(self.model_inbox, dec) if self.model_inbox is not None else []
        inputs = MasterInputs(states, models, latch_requests(self.keys, self.latch_inbox, dec),
                              bool(self.peers_up.value), live, dec.refused, samples)
        msg, row = self.station.tick(k, inputs)
        offered = self.station.offered
        if samples and offered and len(self.trace) < MAX_TRACE:  # the samples the filter took
            for o in offered:
                self.trace.append((k, o.n, o.epoch, o.browser_time_ms, o.target_m, drained_ms))
        if msg is not None:
            # A tick computed late under the skip policy publishes too, stamped with its deadline.
            data = encode_command(msg.n, msg.command, self.stamp.at(k, live), self.epoch)
            self.put(data)
            if self.put_direct is not None:
                self.put_direct(data)
        # a tick computed late is one row of its own; a device master's gap has none: the next row counts it
        skipped = (0.0 if live else 1.0) if not self.bilateral else float(k - self.last_tick - 1)
        self.last_tick = k
        loop = self.loop
        self.tel.add((k, k * self.period_s, loop.last_lateness_s, loop.last_compute_s, skipped, *row))

    def late(self, k: int) -> None:
        """A tick computed late under the skip policy (a reference master)."""
        self.tick(k, False)
