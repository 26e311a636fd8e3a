"""The telemetry of a run as its viewers and recorders receive it (``teleop viz``, ``teleop record``, the console's
status): one zenoh session subscribed to teleop/<id>/telemetry/{master,slave,netem}, whose callbacks only append
``(CLOCK_MONOTONIC arrival, role, payload bytes)`` to a deque; a loop thread wakes every ``period_s`` (0.1 s),
decodes what arrived (``common.codec.Decoder``: refusals counted, dropped; a batch must name the key it came on)
and hands the list of ``(t_recv, TelemetryBatch)`` to its consumers (common.lab.viz.RerunFeeder,
common.lab.recorder.Recorder, common.status.StatusTracker). Batch numbers that jump count as gaps.
"""

from __future__ import annotations

import threading
import time
from collections import deque

ROLES = ("master", "slave", "netem")


class TelemetryTap:
    """Subscribes to the telemetry of ``roles``; callbacks only enqueue bytes; a loop thread decodes
    and feeds ``consumers`` (objects with ``consume(items)`` and ``close()``; items = [(t_recv, batch)])."""

    def __init__(self, keys, config, consumers, roles=ROLES, period_s: float = 0.1, role_name: str = "viz"):
        from common.codec import Decoder
        from common.transport.endpoint import Endpoint

        self.consumers = list(consumers)
        self.period_s = period_s
        self.decoder = Decoder()
        self._q: deque = deque()
        self.received = {r: 0 for r in roles}
        self.ticks = {r: 0 for r in roles}
        self.batches = {r: 0 for r in roles}
        self.batch_gaps = {r: 0 for r in roles}
        self._last_n: dict[str, int] = {}
        self.errors: list[str] = []
        self._stop = threading.Event()
        self.ep = Endpoint(role_name, keys, config, watch=False)
        for r in roles:
            self.ep.subscribe_callback(keys.telemetry(r), self._callback(r))
        self._thread = threading.Thread(target=self._loop, name="telemetry-tap", daemon=True)
        self._thread.start()

    def _callback(self, role: str):
        q, clock = self._q, time.perf_counter

        def cb(sample) -> None:  # zenoh's thread: enqueue only
            q.append((clock(), role, sample.payload.to_bytes()))

        return cb

    def _drain(self) -> None:
        q = self._q
        items = []
        while q:
            t, role, data = q.popleft()
            self.received[role] = self.received.get(role, 0) + 1
            b = self.decoder.telemetry(data)
            if b is None:
                continue
            if b.role != role:  # a batch must name the key it came on
                self.decoder.refuse("role_mismatch")
                continue
            last = self._last_n.get(role)
            if last is not None and b.n > last + 1:
                self.batch_gaps[role] += b.n - last - 1
            self._last_n[role] = b.n if last is None else max(last, b.n)
            self.batches[role] += 1
            self.ticks[role] += b.rows
            items.append((t, b))
        if items:
            for c in self.consumers:
                try:
                    c.consume(items)
                except Exception as e:  # a consumer bug must not stop the others
                    if len(self.errors) < 10:
                        self.errors.append(f"{type(c).__name__}: {type(e).__name__}: {e}")

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self._drain()

    def close(self) -> None:
        """Undeclare the subscribers and close the session, then drain what arrived and close the consumers."""
        self.ep.close()
        self._stop.set()
        self._thread.join(5.0)
        self._drain()
        for c in self.consumers:
            try:
                c.close()
            except Exception as e:
                self.errors.append(f"{type(c).__name__}.close: {type(e).__name__}: {e}")

    def stats(self) -> dict:
        return {"received": dict(self.received), "batches": dict(self.batches), "ticks": dict(self.ticks),
                "batch_gaps": dict(self.batch_gaps), "decode": self.decoder.counts(), "errors": list(self.errors)}
