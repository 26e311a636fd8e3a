"""Telemetry off the loop thread: the loop hands batches of rows to a bounded queue, a writer thread encodes,
publishes and spools them (as ros2_control's realtime publisher: the real-time side never waits).

    loop thread     add(row): append to a list; every ``batch`` rows flush(): one put_nowait of the list on a
                    queue of at most ``queue_batches`` batches; if it is full the batch is dropped and counted
                    (``dropped_batches``, ``dropped_rows``), never waited for
    writer thread   per batch: numpy array, ``encode_telemetry`` and ``publish`` (a failed put is counted in
                    ``publish_failed``), then one append to the row spool (``keep``)

A batch is at most :data:`common.transport.keys.TELEMETRY_BYTES` when encoded: ``batch`` is capped to the rows
that fit. With ``keep`` every row is also appended to a :class:`common.transport.spool.RowSpool`: the named
file ``<spool_dir>/<role>.rows`` when ``spool_dir`` is given (a killed process leaves its rows up to the last
batch, ~50 ms at the default batch), else an unlinked temporary file. :meth:`series` waits for the writer and
reads the spool back, so the process's memory stays flat however long it runs.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import Callable

from common.transport.keys import TELEMETRY_BYTES
from common.transport.spool import RowSpool
from common.rtloop import helper_thread_priority  # at module level: no import in a running thread

_STOP = object()


def max_rows_per_message(n_columns: int) -> int:
    """Rows of ``n_columns`` float64 columns that fit one telemetry message (with room for the envelope)."""
    return max(1, (TELEMETRY_BYTES - 2048) // (8 * n_columns + 8))


class TelemetryBatcher:
    """Per-tick rows into batches; every ``batch`` rows one telemetry message (published by a writer thread)."""

    def __init__(self, role: str, columns: tuple[str, ...], publish: Callable[[bytes], None] | None,
                 batch: int = 50, keep: bool = False, spool_dir: Path | None = None, queue_batches: int = 64,
                 meta: dict | None = None):
        self.role = role
        self.columns = tuple(columns)
        self.publish = publish
        self.batch = min(max(1, int(batch)), max_rows_per_message(len(self.columns)))
        self.keep = keep
        self._rows: list[tuple] = []
        self._row0 = 0
        self._n = 0
        self.spool = RowSpool(self.columns, spool_dir, role, {"role": role, **(meta or {})}) if keep else None
        self.published = 0
        self.publish_failed = 0
        self.dropped_batches = 0
        self.dropped_rows = 0
        self.last_error: str | None = None
        self._q: queue.Queue = queue.Queue(maxsize=max(1, queue_batches))
        self._closed = False
        self._writer = threading.Thread(target=self._write_loop, name=f"{role}-telemetry", daemon=True)
        self._writer.start()

    # ------------------------------------------------------------------ loop side

    def add(self, row: tuple) -> None:
        rows = self._rows
        rows.append(row)
        if len(rows) >= self.batch:
            self.flush()

    def flush(self) -> None:
        rows = self._rows
        if not rows:
            return
        row0 = int(rows[0][0]) if self.columns[0] == "tick" else self._row0
        try:
            self._q.put_nowait((self._n, row0, rows))
        except queue.Full:
            self.dropped_batches += 1
            self.dropped_rows += len(rows)
        self._n += 1
        self._row0 += len(rows)
        self._rows = []

    # ------------------------------------------------------------------ writer thread

    def _write_loop(self) -> None:
        helper_thread_priority()  # it takes the GIL beside the loop (common/rtloop.py)
        get, done = self._q.get, self._q.task_done
        while True:
            item = get()
            try:
                if item is _STOP:
                    return
                self._write(*item)
            finally:
                done()

    def _write(self, n: int, row0: int, rows: list) -> None:
        import numpy as np

        from common.codec import encode_telemetry

        a = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(self.columns))
        if self.publish is not None:
            try:
                self.publish(encode_telemetry(self.role, n, row0, {c: a[:, i] for i, c in enumerate(self.columns)}))
                self.published += 1
            except Exception as e:  # counted, never raised into the loop
                self.publish_failed += 1
                self.last_error = repr(e)[:200]
        if self.spool is not None:
            try:
                self.spool.append(a)
            except OSError as e:
                self.last_error = repr(e)[:200]

    # ------------------------------------------------------------------ end of run

    def close(self) -> None:
        """Flush what is left, let the writer finish, stop it (idempotent)."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        self._q.put(_STOP)
        self._writer.join()

    def series(self) -> dict:
        """Every row kept so far, as columns: flushes, waits until the writer has spooled everything, reads the
        spool back (the batcher stays usable: later rows are appended after these)."""
        import numpy as np

        if not self._closed:
            self.flush()
            self._q.join()
        data = self.spool.read() if self.spool is not None else np.zeros((0, len(self.columns)))
        return {name: data[:, i].copy() for i, name in enumerate(self.columns)}

    def counts(self) -> dict:
        """Batches handed over, published, failed puts, dropped (queue full), spooled rows: waits for the writer
        to finish what it was given, so that the figures are final at the end of a run."""
        if not self._closed:
            self._q.join()
        return {"batches": self._n, "published": self.published, "publish_failed": self.publish_failed,
                "dropped_batches": self.dropped_batches, "dropped_rows": self.dropped_rows,
                "spooled_rows": self.spool.rows if self.spool is not None else 0, "last_error": self.last_error}
