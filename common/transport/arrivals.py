"""A receiver's record of its own arrivals: for each message a process's tick drained, (that tick, the sender tick
it carries), the link as this process received it (netem.replay.received_link replays it in the simulator).

    log.add(tick, seq)       per message drained, its tick and the sender tick it carries (the loop's thread: an
                             append to an int64 array, nothing else)
    log.save(path)           at exit, after the process's series and summary: ``<role>-arrivals.npy``, an
                             int64 array of rows (tick, seq) in arrival order (one binary write, fast enough
                             for a stop signal's few seconds)
    read_arrivals(path)      (tick, seq) arrays, checked: two integer columns, ticks in order; ValueError naming
                             the row

Bounded: at most MAX_ARRIVALS rows are kept (a day of one message a tick at 1 kHz, and some); beyond it the log
stops and says so (``truncated``), and a replay of it covers the run up to there.
"""

from __future__ import annotations

from array import array
from pathlib import Path
import numpy as np

MAX_ARRIVALS = 100_000_000
HEADER = "tick, seq"  # the columns


class ArrivalLog:
    __slots__ = ("_ticks", "_seqs", "truncated")

    def __init__(self) -> None:
        self._ticks = array("q")  # 8 bytes a row and column: MAX_ARRIVALS rows are 1.6 GB at most
        self._seqs = array("q")
        self.truncated = False

    def __len__(self) -> int:
        return len(self._ticks)

    def add(self, tick: int, seq: int) -> None:
        if len(self._ticks) >= MAX_ARRIVALS:
            self.truncated = True
            return
        self._ticks.append(tick)
        self._seqs.append(seq)

    def counts(self) -> dict:
        return {"arrivals": len(self._ticks), "truncated": self.truncated}

    def save(self, path: Path) -> None:
        """The array, written to a temporary file renamed into place (a reader never sees half of it)."""
        tmp = path.with_name(path.name + ".tmp")
        data = np.column_stack((np.frombuffer(self._ticks, dtype=np.int64), np.frombuffer(self._seqs, dtype=np.int64)))
        with open(tmp, "wb") as fh:
            np.save(fh, data.reshape(-1, 2), allow_pickle=False)
        tmp.replace(path)


def read_arrivals(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(tick, seq) of an arrivals file (:meth:`ArrivalLog.save`); OSError if it is missing, ValueError if it is
    not one."""
    try:
        data = np.load(path, allow_pickle=False)
    except OSError:
        raise
    except ValueError as e:
        raise ValueError(f"{path}: not an arrivals file ({e})") from None
    if data.ndim != 2 or data.shape[1] != 2 or data.dtype.kind not in "iu":
        raise ValueError(f"{path}: not an arrivals file (an array {data.dtype} {data.shape}, expected int rows of "
                         f"{HEADER})")
    tick, seq = data[:, 0].astype(np.int64), data[:, 1].astype(np.int64)
    back = np.flatnonzero(np.diff(tick) < 0)
    if back.size:
        raise ValueError(f"{path}: row {int(back[0]) + 2} (from 1): tick {int(tick[back[0] + 1])} after {int(tick[back[0]])}")
    return tick, seq
