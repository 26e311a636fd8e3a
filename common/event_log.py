"""A supervisor's event log: safety events kept, repetitive ones rate-limited and summarised per second.

Two classes of event, each a :class:`SupervisorEvent` (tick, kind, detail) in one list in tick order:

    safety       a change of what the axis or the latch does: trips, rests and resumes, torque off, an
                 e-stop engaged or released, an arm, a new sender's epoch, a conflicting stream, a hold
                 giving way to a push. Always appended (:meth:`safety`). Their rate is bounded by what
                 they are: each is a state change that the next one of its kind must wait for (a rest
                 waits for a resume, an epoch for the watchdog's silence, a latch change for a request
                 that changes it), and a hold's retreat is told per millimetre it backs away, at most its
                 retreat speed over that a second (20 at the default 0.02 m/s) and the travel over it
                 in all
    repetitive   what a sender can repeat at will or a loaded machine produces in bursts: refused
                 requests, requests that change nothing, stalls, drive faults (:meth:`repetitive`).
                 Per one-second window of ticks (``ticks_per_s``), for each (kind, detail), the first
                 ``PER_KEY`` are appended; the rest are counted, and when the window closes one
                 ``repeated`` event per such key says how many ("refused: arm from x: 9987 more in
                 [12.000, 13.000) s"). At most ``KEYS`` distinct keys per window are told apart (a
                 sender can vary the station name): the others are summed per kind under "(others)".
                 Beyond ``MAX_REPETITIVE`` appended in all, only the totals are kept

so that a flood of refused requests costs at most (PER_KEY + 1) x KEYS + kinds lines a second and never
pushes a safety event out. :attr:`totals` counts every repetitive event by kind and detail (at most
``TOTAL_KEYS`` details per kind, the rest under "(others)"). The window closes in :meth:`tick` (the
supervisor calls it each tick, one comparison), :meth:`close` or :meth:`finish`. Nothing here reads a clock: ticks are
given. :class:`EventReporter` (common/event_reporter.py) prints the list on stderr off the loop thread.
"""

from __future__ import annotations

from typing import Final, NamedTuple

from common.params.ticks import at_least_one_tick

PER_KEY: Final = 3  # repetitive events of one (kind, detail) appended per window
KEYS: Final = 16  # distinct (kind, detail) told apart per window
MAX_REPETITIVE: Final = 10_000  # repetitive events (and their summaries) appended in all
TOTAL_KEYS: Final = 256  # details counted apart per kind in the totals
OTHERS: Final = "(others)"
REPEATED: Final = "repeated"


class SupervisorEvent(NamedTuple):
    tick: int
    kind: str  # rest, resume, trip, torque_off, engage, release, arm, refused, epoch, drive_fault, stall, repeated
    detail: str


class EventLog:
    __slots__ = ("events", "period_s", "ticks_per_s", "totals", "repetitive_appended", "repetitive_suppressed",
                 "_window_start", "_window_end", "_counts", "_others", "_last")

    def __init__(self, period_s: float):
        self.events: list[SupervisorEvent] = []
        self.period_s = period_s
        self.ticks_per_s = at_least_one_tick(1.0, period_s)
        self.totals: dict[str, dict[str, int]] = {}
        self.repetitive_appended = 0  # repetitive events and summaries in ``events``
        self.repetitive_suppressed = 0  # counted only
        self._window_start = 0
        self._window_end = -1  # no window open
        self._counts: dict[tuple[str, str], int] = {}  # this window's count per key told apart
        self._others: dict[str, int] = {}  # ... and per kind beyond KEYS keys
        self._last = 0  # the newest tick given

    def safety(self, tick: int, kind: str, detail: str = "") -> None:
        self.events.append(SupervisorEvent(tick, kind, detail))

    def repetitive(self, tick: int, kind: str, detail: str = "") -> None:
        self.tick(tick)
        self._total(kind, detail)
        key = (kind, detail)
        counts = self._counts
        n = counts.get(key)
        if n is None:
            if len(counts) >= KEYS:
                self._others[kind] = self._others.get(kind, 0) + 1
                self.repetitive_suppressed += 1
                return
            n = 0
        counts[key] = n + 1
        if n < PER_KEY and self.repetitive_appended < MAX_REPETITIVE:
            self.repetitive_appended += 1
            self.events.append(SupervisorEvent(tick, kind, detail))
        else:
            self.repetitive_suppressed += 1

    def _total(self, kind: str, detail: str) -> None:
        per = self.totals.get(kind)
        if per is None:
            per = self.totals[kind] = {}
        if detail not in per and len(per) >= TOTAL_KEYS:
            detail = OTHERS
        per[detail] = per.get(detail, 0) + 1

    def tick(self, tick: int) -> None:
        """Close the window if ``tick`` is past it; open the one containing ``tick`` lazily."""
        self._last = tick
        if tick < self._window_end:
            return
        self.close(tick)
        w = self.ticks_per_s
        self._window_start = tick - tick % w
        self._window_end = self._window_start + w

    def close(self, tick: int) -> None:
        """Summarise the open window (at ``tick``, the first after it or the last of the run)."""
        if not self._counts and not self._others:
            return
        t0, t1 = self._window_start * self.period_s, self._window_end * self.period_s
        span = f"in [{t0:.3f}, {t1:.3f}) s"
        for (kind, detail), n in self._counts.items():
            if n > PER_KEY:
                self._summary(tick, f"{kind}: {detail}: {n - PER_KEY} more {span}")
        for kind, n in self._others.items():
            self._summary(tick, f"{kind}: {OTHERS}: {n} more from other stations or reasons {span}")
        self._counts.clear()
        self._others.clear()

    def finish(self) -> None:
        """The run is over: summarise the open window at the newest tick given."""
        self.close(self._last)

    def _summary(self, tick: int, detail: str) -> None:
        if self.repetitive_appended < MAX_REPETITIVE:
            self.repetitive_appended += 1
            self.events.append(SupervisorEvent(tick, REPEATED, detail))

    def counts(self) -> dict:
        return {"repetitive_appended": self.repetitive_appended, "repetitive_suppressed": self.repetitive_suppressed,
                "totals": {k: dict(v) for k, v in self.totals.items()}}
