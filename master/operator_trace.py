"""A console run's operator input trace: every sample the master took, at the tick it took it.

One CSV row per sample, in the order the master drained them:

    tick        the master's tick that drained it (its filter offered the sample in that tick)
    n, epoch    the console's sample number and process epoch
    browser_ms  the browser's event time, ms since the Unix epoch
    target_m    the target the sample carried
    drained_ms  the master's wall clock when it drained it, ms since the Unix epoch (drained_ms - browser_ms:
                the input latency from the browser event to the master's target, on one host)

``teleop sim SCENARIO --operator-trace FILE`` offers the same samples at the same ticks
(:func:`samples_by_tick`): the master's target series comes out bit-identical to the real-time run's.
"""

from __future__ import annotations

import csv
from pathlib import Path

from common.messages import OperatorSample

HEADER = ("tick", "n", "epoch", "browser_ms", "target_m", "drained_ms")
MAX_ROWS = 20_000_000


def write_trace(path: Path, rows: list[tuple]) -> None:
    """Rows of :data:`HEADER`; floats written with repr, so that they read back to the same bits."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(HEADER)
        for k, n, e, tb, x, dm in rows:
            w.writerow((int(k), int(n), int(e), repr(float(tb)), repr(float(x)), repr(float(dm))))


def read_trace(path: Path) -> list[tuple[int, int, int, float, float, float]]:
    """The rows of a trace file, checked: the header, integer ticks in order, finite values; ValueError naming
    the row otherwise."""
    out: list[tuple[int, int, int, float, float, float]] = []
    with open(path, newline="") as fh:
        r = csv.reader(fh)
        head = next(r, None)
        if head is None or tuple(head) != HEADER:
            raise ValueError(f"{path}: not an operator trace (header {', '.join(HEADER)})")
        last = -1
        for i, row in enumerate(r, start=2):
            if len(out) >= MAX_ROWS:
                raise ValueError(f"{path}: more than {MAX_ROWS} samples")
            try:
                k, n, e = int(row[0]), int(row[1]), int(row[2])
                tb, x, dm = float(row[3]), float(row[4]), float(row[5])
            except (IndexError, ValueError):
                raise ValueError(f"{path}:{i}: expected {', '.join(HEADER)}") from None
            if k < last or k < 0 or not all(v == v and abs(v) != float("inf") for v in (tb, x, dm)):
                raise ValueError(f"{path}:{i}: ticks must not go back and values must be finite")
            last = k
            out.append((k, n, e, tb, x, dm))
    return out


def samples_by_tick(rows) -> dict[int, list[OperatorSample]]:
    """The samples of each tick, in their order, as the master's station is given them."""
    by: dict[int, list[OperatorSample]] = {}
    for k, n, e, tb, x, _dm in rows:
        by.setdefault(k, []).append(OperatorSample(n, e, tb, x))
    return by
