"""Acceptance of one sender's message stream before its playout buffer: epochs, duplicates, stale and far-ahead ticks.

A sender's run is an *epoch* e (a random number it draws at start; a restarted sender draws a new
one and counts its ticks from 0 again); each message carries e, its publish number n and its tick.
At local tick j a message (e, n, tick) is, in this order:

    foreign_epoch  e is not the epoch followed while that epoch is live (a message of it accepted in
                   the last ``silence_ticks``): a second sender cannot cut into a running stream
    old_epoch      e was followed before and given up: a restarted sender's old packets, still in flight
                   (otherwise a new e is *adopted*: the high-water mark, the duplicate window and the
                   anchor start afresh and ``epoch_changed`` is set, so that the receiver resets its
                   playout buffer: the new sender's ticks are a new time line)
    conflict       n was accepted already with another payload (the receiver gave ``payload``): two senders
                   in one stream, one of them forging; counted apart from the duplicates and flagged
                   (``conflicted``, which the receiver clears), neither copy goes to the playout buffer
    duplicate      n was accepted already (the newest, or one of the WINDOW before it), the same payload
    stale          tick <= the high-water mark, the newest tick played (kept across rests, so that a
                   message replayed after a rest is not played)
    ahead          tick > reference + window_ticks, the reference being the tick due now (j minus the
                   playout offset) or the high-water mark, whichever is later, or before anything was
                   played the first tick accepted in this epoch: a chain of small jumps cannot queue
                   messages arbitrarily far ahead, and the playout buffer's pending set stays below
                   window_ticks + 1 entries
    accepted       otherwise (an older n with a tick still to come is counted ``reordered`` and accepted)

The duplicate window remembers, for each residue r of n modulo WINDOW, the newest n accepted with
that residue: an n within WINDOW of the newest was accepted iff its slot holds n (a later n with the
same residue would be at least WINDOW newer). Runs of consecutive n accepted in order (a steady
stream's every message) are kept as their first and last n instead, not in the slots: the run going on
(from its first n to the newest) and, in one list, the runs a gap ended that still reach into the window:
an n within one of them was accepted. The slots hold the n accepted out of order. Each slot's payload keeps a reference to the message accepted
there, so that telling a conflict from a genuine copy (a relay's duplicate, the same bytes decoded again)
is one comparison by value (common/messages.py), made only for a message whose n was seen: no hashing or
copying per accepted message, and no digest a forger could make collide. Nothing here reads a clock: the
caller gives the local tick.
"""

from __future__ import annotations

from typing import ClassVar, Final

_WINDOW: Final = 256  # publish numbers remembered for the duplicate check (a power of two)
_SLOT: Final = _WINDOW - 1

REASONS = ("foreign_epoch", "old_epoch", "conflict", "duplicate", "stale", "ahead")


class StreamGate:
    __slots__ = ("window_ticks", "silence_ticks", "epoch", "epoch_changed", "epochs_adopted", "_retired",
                 "_last_n", "_run_start", "_runs", "_ring", "_payloads", "played_tick", "_anchor_tick", "_last_accept_local", "accepted", "reordered",
                 "foreign_epoch", "old_epoch", "conflict", "conflicted", "duplicate", "stale", "ahead")

    RETIRED_MAX: ClassVar[int] = 64

    def __init__(self, window_ticks: int, silence_ticks: int):
        self.window_ticks = max(1, int(window_ticks))
        self.silence_ticks = max(1, int(silence_ticks))
        self.epoch: int | None = None
        self.epoch_changed = False  # set when an epoch is adopted; the receiver clears it
        self.epochs_adopted = 0
        self._retired: list[int] = []
        self._reset_stream()
        self._last_accept_local = -(1 << 62)
        self.accepted = self.reordered = 0
        self.foreign_epoch = self.old_epoch = self.conflict = self.duplicate = self.stale = self.ahead = 0
        self.conflicted = False  # set by a conflict; the receiver clears it

    def _reset_stream(self) -> None:
        self._last_n = -1
        self._run_start = 0  # the run of n accepted in order: _run_start .. _last_n (their slots not written)
        self._runs: list[int] = []  # the runs a gap ended, within the window: first, last, first, last, ... ascending
        self._ring = [-1] * _WINDOW  # slot n % WINDOW: the newest n accepted with that residue
        self._payloads: list[object] = [None] * _WINDOW  # ... and the message accepted with it
        self.played_tick = -1
        self._anchor_tick: int | None = None

    def offer(self, local_tick: int, epoch: int, n: int, tick: int, due_tick: int,
              payload: object = None) -> str:
        """'' if the message may go to the playout buffer, else the reason it is dropped (counted).
        ``n`` >= 0: publish numbers count from 0 (common/codec.py refuses a negative one). ``due_tick``: the
        tick due at the receiver now (common/playout.py PlayoutBuffer.due_tick; a negative one, such as its
        NO_DUE when none is due, never raises the reference above the high-water mark, which is at least -1).
        ``payload``: the whole message, compared by value with the one accepted under the same n (None: no
        conflict check)."""
        followed = self.epoch
        if followed is None or epoch != followed:
            if epoch in self._retired:
                self.old_epoch += 1
                return "old_epoch"
            if self.epoch is not None and local_tick - self._last_accept_local < self.silence_ticks:
                self.foreign_epoch += 1
                return "foreign_epoch"
            if self.epoch is not None:
                self._retired.append(self.epoch)
                if len(self._retired) > self.RETIRED_MAX:
                    del self._retired[0]
            self.epoch = epoch
            self.epoch_changed = True
            self.epochs_adopted += 1
            self._reset_stream()
        last = self._last_n
        if last >= 0 and n <= last and last - n < _WINDOW and (n >= self._run_start or self._ring[n & _SLOT] == n
                                                               or self._in_runs(n)):
            if payload is not None and self._payloads[n & _SLOT] != payload:
                self.conflict += 1
                self.conflicted = True
                return "conflict"
            self.duplicate += 1
            return "duplicate"
        if tick <= self.played_tick:
            self.stale += 1
            return "stale"
        ref = self.played_tick
        if due_tick > ref:
            ref = due_tick
        if ref < 0:
            if self._anchor_tick is None:
                self._anchor_tick = tick
            ref = self._anchor_tick
        if tick > ref + self.window_ticks:
            self.ahead += 1
            return "ahead"
        if n < last:
            self.reordered += 1
            if last - n < _WINDOW:
                self._ring[n & _SLOT] = n
                self._payloads[n & _SLOT] = payload
        else:
            if n != last + 1:  # a gap ends the run: kept with the others while it reaches into the window
                runs = self._runs
                if last >= self._run_start:
                    runs.append(self._run_start)
                    runs.append(last)
                lowest = n - _WINDOW + 1  # the oldest n a later check can ask about
                drop = 0
                while drop < len(runs) and runs[drop + 1] < lowest:
                    drop += 2
                if drop:
                    del runs[:drop]
                self._run_start = n
            self._payloads[n & _SLOT] = payload
            self._last_n = n
        self._last_accept_local = local_tick
        self.accepted += 1
        return ""

    def _in_runs(self, n: int) -> bool:
        runs = self._runs
        for i in range(0, len(runs), 2):
            if runs[i] <= n <= runs[i + 1]:
                return True
        return False

    def played(self, tick: int) -> None:
        """The receiver played ``tick``: the new high-water mark."""
        if tick > self.played_tick:
            self.played_tick = tick

    @property
    def refused(self) -> int:
        return self.foreign_epoch + self.old_epoch + self.conflict + self.duplicate + self.stale + self.ahead

    def counts(self) -> dict:
        return {"accepted": self.accepted, "reordered": self.reordered, "foreign_epoch": self.foreign_epoch,
                "old_epoch": self.old_epoch, "conflict": self.conflict, "duplicate": self.duplicate, "stale": self.stale, "ahead": self.ahead,
                "epochs_adopted": self.epochs_adopted}
