"""Where received samples wait for the loop: payload bounds checked before any byte is copied or decoded.

:class:`Inbox`: a zenoh callback appends ``(CLOCK_MONOTONIC arrival, payload bytes)`` to a deque (one
appender, one drainer: thread-safe); the loop drains it once per tick. :class:`ChannelInbox`: a zenoh ring
channel drained by the loop, so that no Python callback (and no GIL) runs in zenoh's threads per sample;
the ring holds at most ``capacity`` samples and, when full, drops the oldest (a backlog of commands is
stale anyway; the receiver's sequence checks count the gap).

Both take ``max_payload`` (default :func:`common.transport.keys.payload_limit` of the key): a sample with a
larger payload is dropped and counted in ``oversize`` without being copied.

:class:`KeyedInbox`: one inbox for the rare messages of several subscriptions (the latch's e-stop and arm
keys): their callbacks append ``(key, payload bytes)`` to one deque of at most ``capacity`` (when full the
oldest goes, counted in ``overflow``), so the loop's tick pays one empty check, not one channel poll per key.
Samples whose key holds ``keep`` (the e-stop engage keys) wait in a deque of their own, of the same bound:
a flood on the other keys (releases, arms from anyone in open mode) pushes out only its own samples, never
an engage; the drain hands both back merged in arrival order.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Callable


class Inbox:
    """Callback side: ``push(sample)`` appends (arrival monotonic s, bytes). Loop side: ``drain()``."""

    __slots__ = ("_q", "received", "oversize", "on_push", "max_payload")

    def __init__(self, on_push: Callable[[], None] | None = None, max_payload: int | None = None):
        self._q: deque = deque()
        self.received = 0
        self.oversize = 0
        self.on_push = on_push
        self.max_payload = max_payload

    def push(self, sample) -> None:
        payload = sample.payload
        if self.max_payload is not None and len(payload) > self.max_payload:
            self.oversize += 1
            return
        self._q.append((time.perf_counter(), payload.to_bytes()))
        self.received += 1
        if self.on_push is not None:
            self.on_push()

    def push_bytes(self, data: bytes, t: float | None = None) -> None:
        if self.max_payload is not None and len(data) > self.max_payload:
            self.oversize += 1
            return
        self._q.append((time.perf_counter() if t is None else t, data))
        self.received += 1

    def drain(self) -> list[tuple[float, bytes]]:
        q = self._q
        out = []
        pop = q.popleft
        while q:
            out.append(pop())
        return out

    def counts(self) -> dict:
        return {"received": self.received, "oversize": self.oversize}

    def __len__(self) -> int:
        return len(self._q)


class ChannelInbox:
    """Loop-side inbox on a zenoh ring channel; ``drain()`` empties it once per tick."""

    __slots__ = ("_sub", "received", "oversize", "max_payload", "_clock")

    def __init__(self, subscriber, max_payload: int | None = None):
        self._sub = subscriber
        self.received = 0
        self.oversize = 0
        self.max_payload = max_payload
        self._clock = time.perf_counter

    def drain(self) -> list[tuple[float, bytes]]:
        out = []
        try_recv = self._sub.try_recv
        limit = self.max_payload
        t = self._clock()
        while True:
            sample = try_recv()
            if sample is None:
                break
            payload = sample.payload
            if limit is not None and len(payload) > limit:
                self.oversize += 1
                continue
            out.append((t, payload.to_bytes()))
        self.received += len(out)
        return out

    def drain_keyed(self) -> list[tuple[str, bytes]]:
        """As :meth:`drain`, with each sample's key expression instead of the arrival time."""
        out = []
        try_recv = self._sub.try_recv
        limit = self.max_payload
        while True:
            sample = try_recv()
            if sample is None:
                break
            payload = sample.payload
            if limit is not None and len(payload) > limit:
                self.oversize += 1
                continue
            out.append((str(sample.key_expr), payload.to_bytes()))
        self.received += len(out)
        return out

    def counts(self) -> dict:
        return {"received": self.received, "oversize": self.oversize}


class KeyedInbox:
    """Callback side: ``push(sample)`` (any number of subscriptions). Loop side: ``drain_keyed()``."""

    __slots__ = ("_q", "_kept", "_lock", "capacity", "keep", "received", "oversize", "overflow", "max_payload")

    def __init__(self, max_payload: int, capacity: int, keep: str | None = None):
        self._q: deque = deque()  # (arrival number, key, payload)
        self._kept: deque = deque()  # the same, for the keys holding ``keep``
        self._lock = threading.Lock()  # the callbacks of several subscriptions (zenoh threads) push
        self.capacity = capacity
        self.keep = keep
        self.max_payload = max_payload
        self.received = 0
        self.oversize = 0
        self.overflow = 0

    def push(self, sample) -> None:
        payload = sample.payload
        with self._lock:
            if len(payload) > self.max_payload:
                self.oversize += 1
                return
            key = str(sample.key_expr)
            keep = self.keep
            q = self._kept if keep is not None and keep in key else self._q
            if len(q) >= self.capacity:
                q.popleft()
                self.overflow += 1
            q.append((self.received, key, payload.to_bytes()))
            self.received += 1

    def drain_keyed(self) -> list[tuple[str, bytes]]:
        """The (key, payload) of every sample pushed since the last drain (and not pushed out), in arrival order."""
        q, kept = self._q, self._kept
        if not q and not kept:
            return []
        items = []  # popped one by one without the lock (one drainer, deque operations atomic), as the pushes go on
        while q:
            items.append(q.popleft())
        if kept:
            while kept:
                items.append(kept.popleft())
            items.sort()  # arrival numbers are unique: the keys and payloads are never compared
        return [(key, data) for _n, key, data in items]

    def counts(self) -> dict:
        return {"received": self.received, "oversize": self.oversize, "overflow": self.overflow}
