"""Where an operator input sample's time goes before it leaves the console, and the page's clock against ours.

The page's clock (``performance.timeOrigin + performance.now()``, milliseconds since the Unix epoch) and the
console's wall clock (``time.time()``, the clock the master stamps its drains with) are different clocks even on
one host: the browser fixes its time origin once per page and counts on a monotonic clock from there. Their
offset is measured NTP's way over the page's own WebSocket. The server sends ``{"type": "clock", "k": k}`` at
its time s0, the page answers ``{"type": "clock", "k": k, "b": b}`` with its time b at once, the answer arrives
at s1:

    offset = b - (s0 + s1) / 2        (browser minus console), within +-(s1 - s0) / 2

exact when the two halves of the round trip are equally long, and wrong by at most half the round trip
otherwise. Of a tab's exchanges the one with the shortest round trip is used (a page busy drawing answers late;
that makes its exchanges wide, not wrong). A browser time tb is then ``tb - offset`` on the console's clock.

Per input sample the console keeps (tab, n, the page's event time, the page's send time, its own arrival and
put times): event -> send is the page's own (one clock), send -> arrival is the WebSocket (offset-corrected),
arrival -> put is the server's. Everything is bounded; nothing here reads a clock.
"""

from __future__ import annotations

import math
from typing import Final

MAX_EXCHANGES: Final = 10_000
MAX_INPUTS: Final = 1_000_000
# per input: the tab, its number in the console's stream (OperatorSample.n, operator-trace.csv's n), its times
INPUT_COLUMNS: Final = ("tab", "n", "event_ms", "send_ms", "arrival_ms", "put_ms")


class ClockSync:
    """The clock exchanges with the tabs: at most one outstanding per tab, MAX_EXCHANGES kept."""

    def __init__(self) -> None:
        self.exchanges: list[tuple[int, float, float, float]] = []  # (tab, s0, b, s1), ms
        self._asked: dict[int, tuple[int, float]] = {}  # tab -> (k, s0)
        self._k = 0
        self.refused = 0  # answers to nothing asked, or not a time

    def ask(self, tab: int, now_ms: float) -> int:
        """A new exchange with ``tab`` (replacing one unanswered); its k for the message."""
        self._k += 1
        self._asked[tab] = (self._k, now_ms)
        return self._k

    def answer(self, tab: int, k, b, now_ms: float) -> bool:
        asked = self._asked.get(tab)
        if (asked is None or type(k) is not int or k != asked[0] or not isinstance(b, (int, float))
                or not math.isfinite(b) or not 0 <= b <= 1e13):
            self.refused += 1
            return False
        del self._asked[tab]
        if len(self.exchanges) < MAX_EXCHANGES:
            self.exchanges.append((tab, asked[1], float(b), now_ms))
        return True

    def forget(self, tab: int) -> None:
        self._asked.pop(tab, None)

    def offset(self, tab: int) -> tuple[float, float]:
        """(browser minus console, its uncertainty) in ms from ``tab``'s shortest exchange; (nan, nan) if none."""
        best = None
        for t, s0, b, s1 in self.exchanges:
            if t == tab and (best is None or s1 - s0 < best[2] - best[0]):
                best = (s0, b, s1)
        if best is None:
            return math.nan, math.nan
        s0, b, s1 = best
        return b - 0.5 * (s0 + s1), 0.5 * (s1 - s0)


class InputTimes:
    """Per input sample: INPUT_COLUMNS (ms on the page's clock for event and send, the console's for the rest)."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, int, float, float, float, float]] = []

    def add(self, tab: int, n: int, event_ms: float, send_ms: float, arrival_ms: float, put_ms: float) -> None:
        if len(self.rows) < MAX_INPUTS:
            self.rows.append((tab, n, event_ms, send_ms, arrival_ms, put_ms))

    def hops(self, sync: ClockSync) -> dict[str, list[float]]:
        """Per sample (of the tabs with a clock offset): page (event -> send), websocket (send -> arrival), server
        (arrival -> put) and console (event -> put, all of it), in ms."""
        offsets = {}
        out: dict[str, list[float]] = {"page": [], "websocket": [], "server": [], "console": []}
        for tab, _, ev, snd, arr, put in self.rows:
            if tab not in offsets:
                offsets[tab] = sync.offset(tab)[0]
            off = offsets[tab]
            if math.isnan(off):
                continue
            out["page"].append(snd - ev)
            out["websocket"].append(arr - (snd - off))
            out["server"].append(put - arr)
            out["console"].append(put - (ev - off))
        return out

    def to_dict(self, sync: ClockSync) -> dict:
        tabs = sorted({r[0] for r in self.rows})
        return {"columns": {c: [r[i] for r in self.rows] for i, c in enumerate(INPUT_COLUMNS)},
                "clock": {str(t): {k: (None if math.isnan(v) else v) for k, v in
                                   zip(("offset_ms", "uncertainty_ms"), sync.offset(t))} for t in tabs},
                "clock_exchanges": [list(e) for e in sync.exchanges]}


def percentile(xs: list[float], q: float) -> float:
    """The q-quantile (0..1) of ``xs`` by rank, nan when empty."""
    if not xs:
        return math.nan
    a = sorted(xs)
    return a[min(len(a) - 1, int(q * len(a)))]
