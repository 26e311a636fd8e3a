"""Receiver-side delay regulator: turns bounded jitter into a constant delay (NOTES.md finding 3).

Each packet carries the sender's tick ``seq``. On arrival at local tick j the receiver notes the
arrival offset o = j - seq (network delay plus the offset between the two tick counters, so no
clock synchronisation is needed). The playout offset is the largest offset seen in the last
``window`` ticks,

    O[j] = max { o_n : packet n arrived in (j - window, j] }

and at local tick j the packet due is seq = j - O[j]. A packet is therefore used exactly O ticks
after it was sent, whatever its own delay was, as long as the jitter stays within the window's
range. :meth:`pop` returns the newest packet with last_played < seq <= j - O (older arrivals are
superseded), or None when nothing new is due (a loss, or O grew): the caller holds its last value.

With ``enabled = False`` it degrades to the naive receiver: the newest packet that has arrived.

A sequence number more than one window behind the last one played means the sender restarted its
tick counter: the buffer starts over (:meth:`reset`) rather than discarding the new sender as late.
"""

from __future__ import annotations

from collections import deque
from typing import Any


class PlayoutBuffer:
    __slots__ = ("enabled", "window_ticks", "_pending", "_max", "_last_seq", "offset_ticks", "late", "superseded")

    def __init__(self, window_ticks: int, enabled: bool = True):
        self.enabled = enabled
        self.window_ticks = max(1, int(window_ticks))
        self._pending: dict[int, Any] = {}
        self._max: deque[tuple[int, int]] = deque()  # (arrival tick, offset), offsets decreasing
        self._last_seq = -(1 << 62)
        self.offset_ticks: int | None = None
        self.late = 0  # arrived after a newer packet had already been played: discarded
        self.superseded = 0  # due in the same tick as a newer one: skipped

    def reset(self) -> None:
        self._pending.clear()
        self._max.clear()
        self._last_seq = -(1 << 62)
        self.offset_ticks = None

    def push(self, local_tick: int, seq: int, packet: Any) -> None:
        if seq <= self._last_seq:
            if seq >= self._last_seq - self.window_ticks:
                self.late += 1
                return
            self.reset()
        offset = local_tick - seq
        mx = self._max
        while mx and mx[-1][1] <= offset:
            mx.pop()
        mx.append((local_tick, offset))
        self._pending[seq] = packet

    def pop(self, local_tick: int) -> Any | None:
        pending = self._pending
        if not pending:
            return None
        mx = self._max
        horizon = local_tick - self.window_ticks
        while len(mx) > 1 and mx[0][0] <= horizon:
            mx.popleft()
        if self.enabled:
            self.offset_ticks = mx[0][1]
            due = local_tick - self.offset_ticks
        else:
            due = max(pending)
        lo = self._last_seq + 1 if self._last_seq > -(1 << 62) else min(pending)
        if due - lo > 2 * len(pending) + 8:  # a gap in the sequence: visit what is there, not every number
            seqs = sorted(q for q in pending if q <= due)
        else:
            seqs = range(lo, due + 1)
        best = None
        for seq in seqs:
            packet = pending.pop(seq, None)
            if packet is not None:
                if best is not None:
                    self.superseded += 1
                best = packet
                self._last_seq = seq
        return best
