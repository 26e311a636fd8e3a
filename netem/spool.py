"""The relay's record of every packet, off the packet path: spooled to disk, kept recent, published as telemetry.

:class:`RecordSpool`: the scheduler thread hands it lists of finished rows (:data:`netem.scheduler.ROW_FIELDS`,
one per packet or copy, departed or dropped) with :meth:`add`, a put_nowait on a bounded queue (full: the
rows are dropped and counted, ``dropped_rows``; the scheduler never waits). A writer thread turns each list
into an (n, 8) float64 array and

    appends it to the crash-safe row spool (common.transport.spool) ``<out>/netem.rows`` (with ``--out``;
                 else an unlinked temporary file): a killed relay leaves every finished row up to ~0.5 s
                 before the kill, which ``teleop recover DIR`` turns into netem.parquet / netem-packets.csv
    keeps the most recent ``keep_rows`` in memory for ``teleop netem status`` (:meth:`recent`)
    publishes them on teleop/<id>/telemetry/netem in messages of at most ``batch`` rows (columns direction,
                 arrival_s, intended_delay_s, held_delay_s, error_s; a lost packet has NaN delays); a failed
                 put is counted (``publish_failed``)

:meth:`finished` (at exit, after :meth:`close`) reads the whole run back from the spool, so the relay's memory
stays flat however long it runs (64 bytes a packet would be ~77 MB in 10 min at 1 kHz each way).
"""

from __future__ import annotations

import queue
import threading
from collections import deque
from pathlib import Path

import numpy as np

# At module level, not in the writer thread on its first batch: an import during the run holds the GIL while
# it compiles the module's source (no bytecode cache, e.g. PYTHONDONTWRITEBYTECODE=1), and the scheduler
# thread waited for it: packets tens of ms late right after the first departures.
from common.codec import encode_telemetry
from common.transport.spool import RowSpool
from common.transport.outputs import write_json
from netem.records import write_records
from netem.scheduler import ROW_FIELDS, Column
from common.rtloop import helper_thread_priority  # at module level: no import in a running thread

TELEMETRY_COLUMNS = ("direction", "arrival_s", "intended_delay_s", "held_delay_s", "error_s")
_STOP = object()


class RecordSpool:
    def __init__(self, out: Path | None, publish=None, keep_rows: int = 20_000, batch: int = 200,
                 queue_lists: int = 1024, meta: dict | None = None):
        self.spool = RowSpool(ROW_FIELDS, out, "netem", {"role": "netem", **(meta or {})})
        self.publish = publish
        self.keep_rows = max(1, keep_rows)
        self.batch = max(1, batch)
        self._chunks: deque = deque()
        self._chunk_rows = 0
        self._chunk_lock = threading.Lock()
        self.rows_written = 0
        self.messages = 0
        self.publish_failed = 0
        self.dropped_rows = 0
        self.last_error: str | None = None
        self._q: queue.Queue = queue.Queue(maxsize=queue_lists)
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="netem-spool", daemon=True)
        self._thread.start()

    def add(self, rows: list) -> None:
        """Scheduler thread: hand finished rows over (never blocks)."""
        try:
            self._q.put_nowait(rows)
        except queue.Full:
            self.dropped_rows += len(rows)

    def _run(self) -> None:
        helper_thread_priority()  # it takes the GIL beside the relay's scheduler (common/rtloop.py)
        get = self._q.get
        while True:
            rows = get()
            if rows is _STOP:
                return
            try:
                self._write(np.asarray(rows, dtype=np.float64).reshape(-1, len(ROW_FIELDS)))
            except Exception as e:  # never let the record stop the relay
                self.last_error = repr(e)[:200]

    def _write(self, a: np.ndarray) -> None:
        self.spool.append(a)
        with self._chunk_lock:
            self._chunks.append(a)
            self._chunk_rows += a.shape[0]
            while self._chunk_rows - self._chunks[0].shape[0] >= self.keep_rows:
                self._chunk_rows -= self._chunks.popleft().shape[0]
        if self.publish is not None:
            for i in range(0, a.shape[0], self.batch):
                b = a[i:i + self.batch]
                arr, intd, act = b[:, Column.ARRIVAL], b[:, Column.INTENDED], b[:, Column.ACTUAL]
                cols = {"direction": b[:, Column.DIRECTION], "arrival_s": arr, "intended_delay_s": intd - arr,
                        "held_delay_s": act - arr, "error_s": act - intd}
                try:
                    self.publish(encode_telemetry("netem", self.messages, self.rows_written + i, cols))
                except Exception as e:
                    self.publish_failed += 1
                    self.last_error = repr(e)[:200]
                self.messages += 1
        self.rows_written += a.shape[0]

    def recent(self, n_rows: int) -> np.ndarray:
        """The last >= n_rows finished rows (fewer if the run has fewer), (m, 8)."""
        with self._chunk_lock:
            got, total = [], 0
            for c in reversed(self._chunks):
                got.append(c)
                total += c.shape[0]
                if total >= n_rows:
                    break
        return np.concatenate(got[::-1]) if got else np.zeros((0, len(ROW_FIELDS)))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._q.put(_STOP)
            self._thread.join()

    def finished(self) -> np.ndarray:
        """Every row of the run (call after close())."""
        return self.spool.read()

    def remove(self) -> None:
        """After the outputs are written: the spool file is no longer needed."""
        self.spool.close(remove=True)

    def counts(self) -> dict:
        return {"rows": self.rows_written, "telemetry_messages": self.messages, "publish_failed": self.publish_failed,
                "dropped_rows": self.dropped_rows, "last_error": self.last_error}


def write_recovered(out: Path, cols: dict, summary: dict) -> None:
    """teleop recover: netem.parquet, netem-packets.csv and netem.json from a killed relay's spool."""
    rows = np.column_stack([cols[c] for c in ROW_FIELDS]) if cols else np.zeros((0, len(ROW_FIELDS)))
    write_records(Path(out), rows, [], summary)
    write_json(Path(out) / "netem.json", summary)
