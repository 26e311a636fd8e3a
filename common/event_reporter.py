"""Prints a supervisor's event log (common/event_log.py) on stderr as it grows, from a thread of its own.

The loop only appends to the log's list; this thread reads what was added every 0.1 s and prints each
event but the quiet kinds (stalls, and their ``repeated`` summaries: counted in the summary, too frequent
to print one by one) as ``teleop ROLE: t = 1.234 s  KIND DETAIL``. What it prints is what the log kept, so
stderr is bounded as the log is: every safety event, and per second at most a few lines per repeated
(kind, detail) and one summary line each.
"""

from __future__ import annotations

import sys
import threading
from common.rtloop import helper_thread_priority  # at module level: no import in a running thread

QUIET = frozenset(("stall",))


class EventReporter:
    def __init__(self, role: str, log, period_s: float, stream=None):
        """``log``: an EventLog (its ``events`` list; :meth:`stop` summarises its open window)."""
        self.role, self.log, self.events, self.period_s = role, log, log.events, period_s
        self.stream = stream
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{role}-events", daemon=True)
        self._seen = 0
        self.printed = 0

    def start(self) -> None:
        self._thread.start()

    @staticmethod
    def quiet(kind: str, detail: str) -> bool:
        if kind in QUIET:
            return True
        return kind == "repeated" and detail.split(":", 1)[0] in QUIET

    def _flush(self) -> None:
        out = self.stream if self.stream is not None else sys.stderr
        n = len(self.events)
        for e in self.events[self._seen:n]:
            if not self.quiet(e.kind, e.detail):
                print(f"teleop {self.role}: t = {e.tick * self.period_s:.3f} s  {e.kind} {e.detail}".rstrip(),
                      file=out, flush=True)
                self.printed += 1
        self._seen = n

    def _run(self) -> None:
        helper_thread_priority()  # it takes the GIL beside the loop (common/rtloop.py)
        while not self._stop.wait(0.1):
            self._flush()

    def stop(self) -> None:
        """After the loop has ended: the open window's summaries are printed too."""
        self._stop.set()
        self._thread.join(1.0)
        self.log.finish()
        self._flush()
