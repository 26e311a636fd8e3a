"""Simulated delay line for the lockstep simulator: packets leave at the times the profile gives.

``send(t, packet)`` hands a packet to the link at time t; ``deliver(t)`` returns, in departure
order, every packet whose departure time is <= t. The schedule is :class:`netem.profiles.LinkSchedule`,
the same object the networked relay uses.
"""

from __future__ import annotations

import heapq
from typing import Any

from common.params import DelayParams
from netem.profiles import LinkSchedule

# Departure times within this of a tick count as "at" the tick (float rounding of k * T + d).
_EPS_S = 1e-9


class DelayLine:
    __slots__ = ("schedule", "_heap", "_count", "sent", "dropped")

    def __init__(self, params: DelayParams):
        self.schedule = LinkSchedule(params)
        self._heap: list[tuple[float, int, Any]] = []
        self._count = 0
        self.sent = 0
        self.dropped = 0

    def send(self, t_s: float, packet: Any) -> None:
        self.sent += 1
        departures = self.schedule.departures(t_s)
        if not departures:
            self.dropped += 1
            return
        for departure in departures:  # two when the profile duplicates the packet
            self._count += 1
            heapq.heappush(self._heap, (departure, self._count, packet))

    def deliver(self, t_s: float) -> list[Any]:
        heap = self._heap
        if not heap or heap[0][0] > t_s + _EPS_S:
            return []
        out = []
        limit = t_s + _EPS_S
        while heap and heap[0][0] <= limit:
            out.append(heapq.heappop(heap)[2])
        return out
