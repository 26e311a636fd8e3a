"""Simulated delay line for the lockstep simulator: packets leave at the times the profile gives.

``send(t, packet)`` hands a packet to the link at time t; ``deliver(t)`` returns, in departure
order, every packet whose departure time is <= t (``deliver_over(t, out)`` puts them in the caller's
list, in place of what it held, and says whether there were any). The schedule is :class:`netem.profiles.LinkSchedule`, the same object the networked relay uses. A constant delay without loss or duplication needs no
schedule draws: its packets leave at t + base_s in the order they came (the departures a
LinkSchedule would give, to the bit). Without reordering the schedule's departures never decrease
(t_n = max(a_n + d_n, t_{n-1}), copies included), so its packets too leave in the order they are
scheduled, from a FIFO; only a reordering profile needs the heap (departure, then arrival order).
"""

from __future__ import annotations

import heapq
from typing import Any, Final

from common.params.link import DelayParams
from netem.profiles import LinkSchedule

# Departure times within this of a tick count as "at" the tick (float rounding of k * T + d).
_EPS_S: Final = 1e-9
# The FIFO's left part is cut off in blocks of this many: the departure times it frees (boxed floats) then fit in
# CPython's float free list (100), where the next sends' times are taken from, instead of going back to the allocator.
_COMPACT: Final = 64


class DelayLine:
    __slots__ = ("schedule", "_heap", "_count", "sent", "dropped", "_fifo", "_times", "_packets", "_head",
                 "_constant", "_single", "_base", "_last")
    # The FIFO: departure times and packets in two lists from _head on (what is before it has left),
    # cut off in blocks of _COMPACT.

    def __init__(self, params: DelayParams):
        self.schedule = LinkSchedule(params)
        self._heap: list[tuple[float, int, Any]] = []
        self._count = 0
        self.sent = 0
        self.dropped = 0
        self._constant = params.kind == "constant" and params.loss == 0.0 and params.duplicate == 0.0 \
            and params.loss_model == "bernoulli" and not params.reorder
        self._fifo = not params.reorder
        self._single = params.duplicate == 0.0  # one departure per packet at most
        self._times: list[float] = []
        self._packets: list[Any] = []
        self._head = 0
        self._base = params.base_s
        self._last = float("-inf")

    def send(self, t_s: float, packet: Any) -> None:
        self.sent += 1
        if self._constant:
            d = t_s + self._base
            if d < self._last:  # a FIFO link: never before the previous packet (LinkSchedule._leave)
                d = self._last
            self._last = d
            self._times.append(d)
            self._packets.append(packet)
            return
        if self._single:
            d = self.schedule.departure_s(t_s)
            if d != d:  # lost
                self.dropped += 1
            elif self._fifo:
                self._times.append(d)
                self._packets.append(packet)
            else:
                self._count += 1
                heapq.heappush(self._heap, (d, self._count, packet))
            return
        departures = self.schedule.departures(t_s)
        if not departures:
            self.dropped += 1
            return
        if self._fifo:  # non-decreasing departures (no reordering): in order
            for departure in departures:  # two when the profile duplicates the packet
                self._times.append(departure)
                self._packets.append(packet)
            return
        for departure in departures:
            self._count += 1
            heapq.heappush(self._heap, (departure, self._count, packet))

    def deliver(self, t_s: float) -> list[Any]:
        out: list[Any] = []
        self.deliver_over(t_s, out)
        return out

    def deliver_over(self, t_s: float, out: list[Any]) -> bool:
        """:meth:`deliver` into ``out``: True, and ``out`` holds exactly the packets due, its places overwritten;
        False when none is due, ``out`` left as it was (the lockstep's own list, refilled each tick: cheaper than
        a new list a call, and than a list emptied and grown again, whose storage CPython frees when it is
        emptied and allocates again at the first append)."""
        limit = t_s + _EPS_S
        size = len(out)
        n = 0
        if self._fifo:
            times, head = self._times, self._head
            end = len(times)
            if head == end or times[head] > limit:
                return False
            packets = self._packets
            while True:  # (the first one is due: its time read once)
                if n < size:
                    out[n] = packets[head]
                else:
                    out.append(packets[head])
                n += 1
                head += 1
                if head == end or times[head] > limit:
                    break
            if head >= _COMPACT:
                del times[:head]
                del packets[:head]
                head = 0
            self._head = head
        else:
            heap = self._heap
            while heap and heap[0][0] <= limit:
                p = heapq.heappop(heap)[2]
                if n < size:
                    out[n] = p
                else:
                    out.append(p)
                n += 1
            if n == 0:
                return False
        if n < size:
            del out[n:]
        return True
