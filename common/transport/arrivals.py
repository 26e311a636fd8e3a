"""A receiver's record of its own arrivals: for each message a process's tick drained, (that tick, the sender tick
it carries), the link as this process received it (netem.replay.received_link replays it in the simulator).

    log.add(tick, seqs)      per tick, the sender ticks of the messages drained for it (the loop's thread: a
                             list append, nothing else)
    log.write(path)          at exit: CSV ``tick,seq``, one row per message in arrival order
    read_arrivals(path)      (tick, seq) arrays, checked: integers, ticks in order; ValueError naming the row

Bounded: at most MAX_ARRIVALS rows are kept (a day of one message a tick at 1 kHz, and some); beyond it the log
stops and says so (``truncated``), and a replay of it covers the run up to there.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

MAX_ARRIVALS = 100_000_000
HEADER = "tick,seq"


class ArrivalLog:
    __slots__ = ("_ticks", "_seqs", "truncated")

    def __init__(self) -> None:
        self._ticks: list[int] = []
        self._seqs: list[int] = []
        self.truncated = False

    def __len__(self) -> int:
        return len(self._ticks)

    def add(self, tick: int, seqs: Iterable[int]) -> None:
        ticks, out = self._ticks, self._seqs
        for s in seqs:
            if len(ticks) >= MAX_ARRIVALS:
                self.truncated = True
                return
            ticks.append(tick)
            out.append(s)

    def counts(self) -> dict:
        return {"arrivals": len(self._ticks), "truncated": self.truncated}

    def write(self, path: Path) -> None:
        """The CSV, written to a temporary file renamed into place (a reader never sees half of it)."""
        tmp = path.with_name(path.name + ".tmp")
        data = np.column_stack((np.asarray(self._ticks, dtype=np.int64), np.asarray(self._seqs, dtype=np.int64)))
        np.savetxt(tmp, data.reshape(-1, 2), fmt="%d", delimiter=",", header=HEADER, comments="")
        tmp.replace(path)


def read_arrivals(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(tick, seq) of an arrivals file (:meth:`ArrivalLog.write`); OSError if it is missing, ValueError if it is
    not one."""
    with open(path) as fh:
        head = fh.readline().strip()
        if head != HEADER:
            raise ValueError(f"{path}: not an arrivals file (header {head!r}, expected {HEADER!r})")
        try:
            data = np.loadtxt(fh, dtype=np.int64, delimiter=",", ndmin=2)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
    if data.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if data.shape[1] != 2:
        raise ValueError(f"{path}: {data.shape[1]} columns, expected 2 ({HEADER})")
    tick, seq = data[:, 0], data[:, 1]
    back = np.flatnonzero(np.diff(tick) < 0)
    if back.size:
        raise ValueError(f"{path}: row {int(back[0]) + 3}: tick {int(tick[back[0] + 1])} after {int(tick[back[0]])}")
    return tick, seq
