"""Receiver-side delay regulator: turns bounded jitter into a constant delay (the paper's variable delay; docs/paper-notes.md).

Each packet carries the sender's tick ``seq``. On arrival at local tick j the receiver notes the
arrival offset o = j - seq (network delay plus the offset between the two tick counters, so no
clock synchronisation is needed). The playout offset is the largest offset seen in the last
``window`` ticks,

    O[j] = max { o_n : packet n arrived in (j - window, j] }

and at local tick j the packet due is seq = j - O[j]. O grows at once (a longer delay costs only
a held value), but comes down by at most one tick per ``release_ticks`` (every step down skips a
packet, and a re-anchored virtual slave jumps by one period of motion), so a transient burst,
such as a sender or relay paused by the OS, does not make the delay drop back in one step.
``headroom_ticks`` h is added on top, O = max + h, and O only grows when a packet comes later than
O itself: every growth is a hold followed by a jump back of the re-anchored virtual slave by one
period of motion per tick of growth, so a little headroom keeps small extra lateness (a process
held off by the OS for a few ms) from moving the delay at all. A packet is therefore used exactly O ticks
after it was sent, whatever its own delay was, as long as the jitter stays within the window's
range. :meth:`pop` returns the newest packet with last_played < seq <= j - O (older arrivals are
superseded), or None when nothing new is due (a loss, or O grew): the caller holds its last value.

With ``quantile`` q < 1 the offset is the q-quantile of the window's offsets instead of its maximum
(an adaptive jitter buffer, as in VoIP playout): a heavy-tailed delay (Pareto) then costs the rare
packets that come later than that (dropped as late, bridged by holding the previous one) instead
of raising the delay of every packet to the tail's worst value.

With ``enabled = False`` it degrades to the naive receiver: the newest packet that has arrived.

A real-time receiver that was itself not run for a while (the whole machine stalled: the packets
queued for it, and the relay's backlog, all arrive late at once) pushes what arrives during and
just after its stall with ``measure=False``: those offsets say nothing about the link, and counting
them would grow the delay by the stall (every growth a hold and a jump of the re-anchored virtual
slave). The lockstep simulator never stalls, so it always measures.

A receiver that runs on time can be handed a backlog too: a relay (or a router) that was itself not run for a
while delivers what queued in it at once, and a sender that was not run publishes its missed ticks at once. A
tick of more than :data:`BURST_PACKETS` arrivals whose oldest waited longer than the delay played now by more
than the command watchdog is a backlog (:func:`is_backlog`), not measured (the receivers say so,
slave/supervisor.py and master/supervisor.py): the stream was held back longer than the receiver waits for a
command, and the offsets of what queued meanwhile are the queue's, not the link's (a 2 s relay stall measured
would raise the delay by 2 s, and bring it down by a tick per ``release_ticks``: half an hour at the default). A
backlog the relay hands out over several ticks is that many such ticks; its tail, under the bound, was sent last
and waited least; the stream after it measures the link again. A link's own jitter delivers bunches too: on a
FIFO link each packet waits for the one before it, so a late one brings those behind it at once (tens of them on
a normal profile of 20 ms jitter); their oldest waited no longer than the link's worst delay, which the delay
played comes to cover, so they are measured. A stall shorter than the watchdog looks the same and is measured
too: it raises the delay by its length, for the window and the release after it.

A sequence number more than one window behind the last one played means the sender restarted its
tick counter: the buffer starts over (:meth:`reset`) rather than discarding the new sender as late.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Any, Final

from common.params.link import LinkParams
from common.params.ticks import seconds_to_ticks


_COMPACT: Final = 1024  # list heads past this are cut off (the lists' consumed fronts)
_NO_SEQ: Final = -(1 << 62)
_NO_TOP: Final = -(1 << 62)  # _top_tick when there is no candidate of the running maximum
NO_DUE: Final = -(1 << 62)  # due_tick when no tick is due (no offset yet, or disabled): below every tick


BURST_PACKETS: Final = 16  # more arrivals than this in one tick may be a backlog (is_backlog)


def is_backlog(local_tick: int, seqs: list[int], offset_ticks: int | None, watchdog_ticks: int) -> bool:
    """A tick's arrivals (more than BURST_PACKETS of them, their ticks ``seqs``) are a backlog, not measured (the
    module docstring), when the oldest of them waited longer than the delay played now (``offset_ticks``; None:
    none yet, so nothing is a backlog) by more than the command watchdog: the stream was held back longer than the
    receiver waits for a command."""
    if offset_ticks is None:
        return False
    oldest = min(seqs)
    return local_tick - oldest > offset_ticks + watchdog_ticks


class PlayoutBuffer:
    __slots__ = ("enabled", "window_ticks", "quantile", "release_ticks", "headroom_ticks", "_seq_gap", "_packets",
                 "_first_seq", "_newest_seq", "_head", "_max_gap", "_max_offset", "_max_head", "_max_end",
                 "_max_first_tick", "_max_last_tick", "_top_tick", "_top_offset", "_window", "_sorted", "_last_seq",
                 "_changed_at", "_offset", "_has_offset", "late", "superseded", "max_pending", "overflow",
                 "peak_pending")

    def __init__(self, window_ticks: int, enabled: bool = True, quantile: float = 1.0, release_ticks: int = 0,
                 headroom_ticks: int = 0, max_pending: int | None = None):
        if not 0.0 < quantile <= 1.0:
            raise ValueError(f"playout quantile must be in (0, 1], got {quantile}")
        self.enabled = enabled
        self.window_ticks = max(1, int(window_ticks))
        self.quantile = quantile
        self.release_ticks = max(0, int(release_ticks))
        self.headroom_ticks = max(0, int(headroom_ticks))
        self._changed_at = 0
        # The packets waiting to be played, by sequence number: ascending, from _head on (one per number). Their
        # numbers are kept as the first and the newest (native ints, while one waits) and, in _seq_gap, each one's
        # distance from the one before it: 1 in a steady stream, a small int that CPython does not allocate (a
        # sequence number itself would be a new int object a packet).
        self._seq_gap: list[int] = []
        self._packets: list[Any] = []
        self._head = 0
        self._first_seq = 0
        self._newest_seq = 0
        # The running maximum's candidates: arrival ticks increasing, offsets decreasing. The newest is
        # (_top_tick, _top_offset), two native ints (a steady delay's packets only ever replace it: nothing boxed);
        # the older ones are in the two lists, from _max_head to _max_end (what is before the head has left the
        # window; entries from _max_end on are free places, overwritten before the lists grow: no list shrunk
        # and grown again as candidates come and go). Their arrival ticks are kept as the first and the last
        # (native ints, while there is one) and, in _max_gap, each one's distance from the one before it: a few
        # ticks, a small int that CPython does not allocate (a tick itself would be a new int object each time).
        self._max_gap: list[int] = []
        self._max_offset: list[int] = []
        self._max_head = 0
        self._max_end = 0
        self._max_first_tick = 0
        self._max_last_tick = 0
        self._top_tick = _NO_TOP
        self._top_offset = 0
        self._window: deque[tuple[int, int]] = deque()  # quantile < 1: every (arrival tick, offset) in the window
        self._sorted: list[int] = []  # ... and their offsets, sorted
        self._last_seq = _NO_SEQ
        # the playout offset O, a native int (read every pop and due_tick: nothing unboxed), once there is one
        self._offset = 0
        self._has_offset = False
        self.late = 0  # arrived after a newer packet had already been played: discarded
        self.superseded = 0  # due in the same tick as a newer one: skipped
        # a bound on the packets waiting to be played (the receiver's gate already keeps them within one
        # window ahead; this is the buffer's own guarantee): a packet beyond it is refused and counted
        self.max_pending = self.window_ticks + 1 if max_pending is None else max(1, int(max_pending))
        self.overflow = 0
        self.peak_pending = 0  # the most packets ever waiting at once

    def clear_pending(self) -> None:
        """Drop the packets waiting to be played, keep the delay measurements (a rest: the sender goes on)."""
        self._seq_gap.clear()
        self._packets.clear()
        self._head = 0

    def due_tick(self, local_tick: int) -> int:
        """The sender's tick due at ``local_tick`` under the current offset (NO_DUE before any, or when disabled:
        an int either way, so that the receivers' call every tick boxes nothing)."""
        if not self.enabled or not self._has_offset:
            return NO_DUE
        return local_tick - self._offset

    @property
    def offset_ticks(self) -> int | None:
        """The playout offset O in ticks (None before the first packet's)."""
        return self._offset if self._has_offset else None

    def reset(self) -> None:
        self.clear_pending()
        self._max_gap.clear()
        self._max_offset.clear()
        self._max_head = self._max_end = 0
        self._top_tick = _NO_TOP
        self._window.clear()
        self._sorted.clear()
        self._last_seq = _NO_SEQ
        self._has_offset = False

    def push(self, local_tick: int, seq: int, packet: Any, measure: bool = True) -> None:
        """``measure=False``: the packet is played as usual but its arrival offset is not counted (the receiver
        knows the offset is its own doing: it arrived late because the receiving process was not run)."""
        if seq < self._last_seq - self.window_ticks:
            self.reset()  # the sender restarted its counter
        # A late packet still counts towards the offset, so that the regulator grows to cover it.
        offset = local_tick - seq
        # an unmeasured packet still counts while nothing else does (the offset has to come from somewhere)
        if self.quantile < 1.0:
            if measure or not self._window:
                self._window.append((local_tick, offset))
                bisect.insort(self._sorted, offset)
        elif measure or self._top_tick == _NO_TOP:
            if self._top_tick != _NO_TOP:
                mgaps, offsets = self._max_gap, self._max_offset
                end = self._max_end
                if self._top_offset > offset:  # the newest candidate stays one: it joins the older ones
                    top = self._top_tick
                    if end > self._max_head:
                        gap = top - self._max_last_tick
                    else:  # the only one: the first
                        gap = 0
                        self._max_first_tick = top
                    self._max_last_tick = top
                    if end < len(mgaps):
                        mgaps[end] = gap
                        offsets[end] = self._top_offset
                    else:
                        mgaps.append(gap)
                        offsets.append(self._top_offset)
                    self._max_end = end + 1
                else:  # it dominates the newest candidate, and perhaps older ones: they leave
                    head = self._max_head
                    last = self._max_last_tick
                    while end > head and offsets[end - 1] <= offset:
                        end -= 1
                        last -= mgaps[end]  # (the tick of the one before; unused once none is left)
                    self._max_last_tick = last
                    self._max_end = end
            self._top_tick = local_tick
            self._top_offset = offset
        if seq <= self._last_seq:
            self.late += 1
            return
        gaps, head = self._seq_gap, self._head
        size = len(gaps) - head
        if size and self._newest_seq >= seq:  # not the newest: its place among the waiting ones, from the newest back
            i = len(gaps) - 1
            n = self._newest_seq  # the number at i
            while n > seq and i > head:
                n -= gaps[i]
                i -= 1
            if n == seq:  # the same number again: the later arrival is kept
                self._packets[i] = packet
                if size >= self.peak_pending:
                    self.peak_pending = size + 1
                return
            if size >= self.max_pending:
                self.overflow += 1
                return
            if n > seq:  # (i == head) before the first: the new first
                gaps[head] = n - seq  # (the old first's distance from it)
                gaps.insert(head, 0)
                self._packets.insert(head, packet)
                self._first_seq = seq
            else:  # between i (n < seq) and i + 1
                gaps[i + 1] -= seq - n
                gaps.insert(i + 1, seq - n)
                self._packets.insert(i + 1, packet)
        else:
            if size >= self.max_pending:
                self.overflow += 1
                return
            if size:
                gaps.append(seq - self._newest_seq)
            else:
                gaps.append(0)
                self._first_seq = seq
            self._newest_seq = seq
            self._packets.append(packet)
        if size >= self.peak_pending:
            self.peak_pending = size + 1


    def pop(self, local_tick: int) -> Any | None:
        gaps, head = self._seq_gap, self._head
        end = len(gaps)
        if head == end:
            return None
        horizon = local_tick - self.window_ticks
        if self.quantile < 1.0:
            win, srt = self._window, self._sorted
            while len(win) > 1 and win[0][0] <= horizon:
                del srt[bisect.bisect_left(srt, win.popleft()[1])]
            target = srt[max(0, math.ceil(self.quantile * len(srt)) - 1)]
        else:
            mgaps, mh = self._max_gap, self._max_head
            older = self._max_end
            first = self._max_first_tick
            while mh < older and first <= horizon:  # (the newest candidate never leaves)
                mh += 1
                if mh < older:
                    first += mgaps[mh]
            self._max_first_tick = first
            if mh < older:
                target = self._max_offset[mh]
            else:
                target = self._top_offset
            if mh >= _COMPACT:
                del mgaps[:mh]
                del self._max_offset[:mh]
                self._max_end = older - mh
                mh = 0
            self._max_head = mh
        if self.enabled:
            want = target + self.headroom_ticks
            prev = self._offset
            if not self._has_offset or target > prev or self.release_ticks == 0:
                cur = want  # a packet came later than even the headroom allows: grow at once
            elif prev > want and local_tick - self._changed_at >= self.release_ticks:
                cur = prev - 1  # release slowly: each step down skips one packet
            else:
                cur = prev
            if not self._has_offset or cur != prev:
                self._changed_at = local_tick
                self._offset = cur
                self._has_offset = True
            due = local_tick - cur
        else:
            due = self._newest_seq
        # the newest waiting packet due by now; the older ones due are superseded by it (each distance read once)
        last = self._first_seq
        if last > due:
            return None
        first = head
        head += 1
        if last < due:  # (last == due, a steady stream's every tick: the next number waiting, greater, is not due)
            while head < end:
                n = last + gaps[head]
                if n > due:
                    break
                last = n
                head += 1
        if head - first > 1:
            self.superseded += head - first - 1
        self._last_seq = last
        best = self._packets[head - 1]
        if head < end:
            self._first_seq = last + gaps[head]
        if head >= _COMPACT:
            del gaps[:head]
            del self._packets[:head]
            head = 0
        self._head = head
        return best



def playout_buffer(link: LinkParams, period_s: float) -> PlayoutBuffer:
    """The receiver's playout buffer as ``[link]`` sets it (window, quantile, release, headroom in ticks of
    ``period_s``): the master's for states, the slave's for commands."""
    T = period_s
    return PlayoutBuffer(seconds_to_ticks(link.playout_window_s, T), enabled=link.playout,
                         quantile=link.playout_quantile, release_ticks=seconds_to_ticks(link.playout_release_s, T),
                         headroom_ticks=seconds_to_ticks(link.playout_headroom_s, T))


class StallMask:
    """Which ticks' arrivals a stall of the receiving process explains (for ``PlayoutBuffer.push(measure=)``).

    A stall is a run of s ticks the receiver did not run on time: either computed late under the
    loop's skip policy (:meth:`measure` with ``live`` False for each, the master) or not computed at
    all (:meth:`measure_after_gap`: the tick index jumped by s + 1, the slave). Arrivals are not
    measured during such a run and for s + ``margin_ticks`` ticks after it (the relay, stalled with
    the same machine, delivers its backlog just after)."""

    __slots__ = ("margin_ticks", "_run", "_until", "masked", "quiet_after")

    def __init__(self, margin_ticks: int = 5):
        self.margin_ticks = int(margin_ticks)
        self._run = 0
        self._until = -1
        self.masked = 0  # ticks whose arrivals were not measured
        # a tick after this one, run on time, is measured (for callers that skip the call then)
        self.quiet_after = -1

    def measure(self, tick: int, live: bool) -> bool:
        if not live:
            self._run += 1
            self.masked += 1
            self.quiet_after = 1 << 62
            return False
        if self._run:
            self._until = tick + self._run + self.margin_ticks
            self._run = 0
            self.quiet_after = self._until
        if tick <= self._until:
            self.masked += 1
            return False
        return True

    def measure_after_gap(self, tick: int, gap_ticks: int) -> bool:
        """``gap_ticks``: ticks since the previous run (1 on time; s + 1 after s ticks not run)."""
        if gap_ticks > 1:
            self._run += gap_ticks - 1
        return self.measure(tick, True)
