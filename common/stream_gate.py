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
    conflict       the tick was accepted already with another payload (the receiver gave ``payload``): two
                   senders in one stream, one of them forging; counted apart from the duplicates and flagged
                   (``conflicted``, which the receiver clears), neither copy goes to the playout buffer
    duplicate      the tick was accepted already (the newest, or one of the ``remember`` before it), the same
                   payload
    stale          tick <= the high-water mark, the newest tick played (kept across rests, so that a
                   message replayed after a rest is not played; nor measured: a forged or replayed stale
                   message would otherwise raise the receiver's playout delay at will)
    ahead          tick > reference + window_ticks, the reference being the tick due now (j minus the
                   playout offset) or the high-water mark, whichever is later, or before anything was
                   played the first tick accepted in this epoch: a chain of small jumps cannot queue
                   messages arbitrarily far ahead, and the playout buffer's pending set stays below
                   window_ticks + 1 entries. Unless nothing of the epoch was accepted for
                   ``silence_ticks``: then the stream followed has ended and this one runs on far ahead of
                   it (the one followed was someone's replay of the sender's past, anchored on by a
                   receiver that started during it), and the gate *re-anchors* on it: the duplicate window
                   and the anchor start afresh, the high-water mark stays (the past stays stale),
                   ``rebased`` is set so that the receiver resets its playout buffer, and it is accepted.
                   From then on a message of the epoch with a tick between the high-water mark given up and
                   the tick re-anchored on is a *conflict*: two streams of one epoch in two places (the
                   stream given up was the live one, back again, and the one taken a forger's far-ahead
                   message; or the replay given up goes on)
    accepted       otherwise (a tick older than the newest accepted is counted ``reordered`` and accepted)

A message's identity is its (epoch, tick): a sender publishes one message a tick, and the receiver's
playout buffer orders and replaces on the tick. The publish number n is not trusted for it: a forged copy of
a tick with another n (far behind the newest, or one huge n that makes every later one look old) would
otherwise be new to the gate and replace the genuine copy waiting in the playout buffer. The duplicate
window remembers, for each residue r of the tick modulo ``remember`` (a power of two at least window_ticks
+ 2, so that every tick waiting in the playout buffer, and the recent ones played, are in it), the newest tick
accepted with that residue and the message accepted with it: a tick within ``remember`` of the newest
accepted was accepted iff its slot holds it, and telling a conflict from a genuine copy (a relay's duplicate,
the same bytes decoded again) is one comparison by value (common/messages.py), made only for a message whose
tick was seen: no hashing or copying per accepted message, and no digest a forger could make collide.
Nothing here reads a clock: the caller gives the local tick.
"""

from __future__ import annotations

from typing import ClassVar, Final

REMEMBER_MAX: Final = 1 << 16  # the most ticks remembered (the playout window's bound, 60 000 ticks, fits)
_NO_TICK: Final = -(1 << 62)  # a slot that holds no tick (below every tick a message can carry)

REASONS = ("foreign_epoch", "old_epoch", "conflict", "duplicate", "stale", "ahead")


class StreamGate:
    __slots__ = ("window_ticks", "silence_ticks", "epoch", "epoch_changed", "epochs_adopted", "_retired",
                 "_newest", "_ring", "_payloads", "played_tick", "_anchor_tick", "_last_accept_local", "accepted",
                 "reordered", "foreign_epoch", "old_epoch", "conflict", "conflicted", "duplicate", "stale", "ahead",
                 "rebased", "reanchors", "_gap_lo", "_gap_hi", "remember", "_slot")

    RETIRED_MAX: ClassVar[int] = 64

    def __init__(self, window_ticks: int, silence_ticks: int, remember: int | None = None):
        """``remember``: the duplicate window, in ticks (rounded up to a power of two; by default window_ticks
        + 2, at most REMEMBER_MAX)."""
        self.window_ticks = max(1, int(window_ticks))
        self.silence_ticks = max(1, int(silence_ticks))
        want = min(REMEMBER_MAX, self.window_ticks + 2) if remember is None else max(1, int(remember))
        size = 1
        while size < want:
            size <<= 1
        self.remember = size
        self._slot = size - 1
        self.epoch: int | None = None
        self.epoch_changed = False  # set when an epoch is adopted; the receiver clears it
        self.epochs_adopted = 0
        self._retired: list[int] = []
        self._reset_stream()
        self._last_accept_local = -(1 << 62)
        self.accepted = self.reordered = 0
        self.foreign_epoch = self.old_epoch = self.conflict = self.duplicate = self.stale = self.ahead = 0
        self.conflicted = False  # set by a conflict; the receiver clears it
        self.rebased = False  # set by a re-anchor on a stream far ahead of a silent one; the receiver clears it
        self.reanchors = 0

    def _reset_stream(self) -> None:
        self._newest = _NO_TICK  # the newest tick accepted
        self._ring = [_NO_TICK] * self.remember  # slot tick % remember: the newest tick accepted with that residue
        self._payloads: list[object] = [None] * self.remember  # ... and the message accepted with it
        self.played_tick = -1
        self._anchor_tick: int | None = None
        self._gap_lo = self._gap_hi = 0  # after a re-anchor, the ticks between (exclusive): a conflict

    def offer(self, local_tick: int, epoch: int, n: int, tick: int, due_tick: int,
              payload: object = None) -> str:
        """'' if the message may go to the playout buffer, else the reason it is dropped (counted).
        ``n``: the publish number (kept for the caller's records; the identity is the tick). ``due_tick``: the
        tick due at the receiver now (common/playout.py PlayoutBuffer.due_tick; a negative one, such as its
        NO_DUE when none is due, never raises the reference above the high-water mark, which is at least -1).
        ``payload``: the whole message, compared by value with the one accepted under the same tick (None: no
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
        newest, remember = self._newest, self.remember
        slot = tick & self._slot
        if tick <= newest and newest - tick < remember and self._ring[slot] == tick:
            if payload is not None and self._payloads[slot] != payload:
                self.conflict += 1
                self.conflicted = True
                return "conflict"
            self.duplicate += 1
            return "duplicate"
        if self._gap_lo < tick < self._gap_hi:  # between the stream given up and the one re-anchored on
            self.conflict += 1
            self.conflicted = True
            return "conflict"
        if tick <= self.played_tick:
            self.stale += 1
            return "stale"
        ref = self.played_tick
        if due_tick > ref:
            ref = due_tick
        if ref < 0 and self._anchor_tick is None:
            self._anchor_tick = tick
        anchor = self._anchor_tick  # (the reference until what is played or due passes it)
        if anchor is not None and anchor > ref:
            ref = anchor
        if tick > ref + self.window_ticks:
            if self.accepted == 0 or local_tick - self._last_accept_local < self.silence_ticks:
                self.ahead += 1
                return "ahead"
            played = self.played_tick  # the followed stream is silent: re-anchor on this one (see the docstring)
            self._reset_stream()
            self.played_tick = played
            self._anchor_tick = tick
            self._gap_lo, self._gap_hi = played, tick
            newest = _NO_TICK
            self.rebased = True
            self.reanchors += 1
        if tick < newest:
            self.reordered += 1
            if newest - tick < remember:
                self._ring[slot] = tick
                self._payloads[slot] = payload
        else:
            self._ring[slot] = tick
            self._payloads[slot] = payload
            self._newest = tick
        self._last_accept_local = local_tick
        self.accepted += 1
        return ""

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
                "epochs_adopted": self.epochs_adopted, "reanchors": self.reanchors}
