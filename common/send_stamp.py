"""The stamp ``ts`` a process puts on a tick's message (the relay takes it as the link entry time):

    ts(k) = max(ts(previous), clock())         for a tick run live (the clock at encode)
    ts(k) = max(ts(previous), t0 + k T)        for a tick computed late under the skip policy (its deadline)

so that a stall shorter than the link's delay costs the receiver nothing, and a link's entry times never go
backwards. ``loop`` is the process's real-time loop (common/rtloop.py): its clock, tick-0 instant and period.
Compiled with the processes' ticks (master/process_tick.py, slave/process_tick.py).
"""

from __future__ import annotations

from typing import Any


class SendStamp:
    __slots__ = ("loop", "last_s")

    def __init__(self, loop: Any) -> None:
        self.loop = loop
        self.last_s = -float("inf")

    def at(self, tick: int, live: bool) -> float:
        """The stamp of tick ``tick`` (``live``: run on time, else computed late)."""
        loop = self.loop
        t: float = float(loop.clock()) if live else float(loop.t0_s) + tick * float(loop.period_s)
        if t < self.last_s:
            t = self.last_s
        self.last_s = t
        return t
