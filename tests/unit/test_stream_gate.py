"""The stream gate's duplicate window (common/stream_gate.py): a tick (here equal to n) within the window of the
newest accepted is a duplicate iff it was accepted, whether it came in a run of consecutive n (kept as the run's first n), after
a gap, or reordered."""

from __future__ import annotations

import random

from common.playout import NO_DUE
from common.stream_gate import StreamGate

_WINDOW = 256  # the duplicate window these tests give the gate (remember=)


def test_duplicates_are_the_accepted_n_within_the_window_whatever_the_order():
    rng = random.Random(25)
    g = StreamGate(10**9, 10**9, remember=_WINDOW)  # no tick is stale or too far ahead: the window alone decides
    assert g.remember == _WINDOW
    accepted: set[int] = set()
    order: list[int] = []  # the n accepted, in the order they were
    last = -1
    nxt = 0
    verdicts = {"": 0, "duplicate": 0}
    runs_broken = reordered = 0
    for local in range(20000):
        u = rng.random()
        if u < 0.80 or last < 0:  # the next one (a run)
            n = nxt
        elif u < 0.86:  # a gap, short or longer than the window
            n = nxt + rng.choice((1, 1, 2, 2, 3, 5, 5, 8, 13, 40, _WINDOW - 1, _WINDOW, _WINDOW + 3))
            runs_broken += 1
        elif u < 0.96:  # one accepted before, again: a duplicate while it is within the window
            recent = [m for m in order[-_WINDOW - 40:] if last - m < _WINDOW + 10]
            edge = [m for m in recent if last - m >= _WINDOW - 60]  # near the window's far end, half the time
            n = rng.choice(edge if edge and rng.random() < 0.5 else recent)
        else:  # one skipped before, arriving late (reordered) or already out of the window
            n = max(0, last - rng.randrange(1, _WINDOW + 20))
        want = "duplicate" if (last >= 0 and n <= last and last - n < _WINDOW and n in accepted) else ""
        got = g.offer(local, 1, n, n, NO_DUE, None)
        assert got == want, (local, n, last, got, want)
        verdicts[got] += 1
        if got == "":
            if n < last:
                reordered += 1
            accepted.add(n)
            order.append(n)
            last = max(last, n)
            nxt = last + 1
    assert g.accepted == verdicts[""] and g.duplicate == verdicts["duplicate"] and g.reordered == reordered
    assert verdicts["duplicate"] > 1000 and runs_broken > 500 and reordered > 100  # every case was exercised


def test_the_duplicate_window_spans_the_playout_window():
    """By default the gate remembers every tick that can wait in the playout buffer (window_ticks + 2, as a power
    of two), so a copy of any of them is a duplicate or a conflict at the gate."""
    assert StreamGate(5000, 50).remember == 8192 and StreamGate(254, 50).remember == 256
    assert StreamGate(10**9, 50).remember == 1 << 16  # bounded
