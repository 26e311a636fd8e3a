"""Progress of a sweep: a bar with rate and ETA on a terminal, plain lines otherwise.

rate = runs finished in this session / seconds since its first run was submitted;
ETA = runs left / rate. On a TTY the bar is redrawn in place (at most every ``redraw_s``); when
the stream is not a TTY (a log file, CI) a plain line is printed every 10 % of the runs or every
``line_every_s``, whichever comes first, and always at the end.
"""

from __future__ import annotations

import time
from typing import TextIO


def fmt_duration(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


class Progress:
    def __init__(self, total: int, stream: TextIO, tty: bool | None = None, redraw_s: float = 0.1,
                 line_every_s: float = 10.0, clock=time.monotonic):
        self.total = total
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.redraw_s = redraw_s
        self.line_every_s = line_every_s
        self.clock = clock
        self.t0 = clock()
        self.done = self.errors = self.lost = self.void = 0
        self._last_draw = -1e9
        self._last_line_done = 0
        self._last_line_t = self.t0

    def advance(self, status: str) -> None:
        """One run finished with status "ok", "void", "error" or "lost"."""
        self.done += 1
        self.errors += status == "error"
        self.void += status == "void"
        self.lost += status == "lost"
        now = self.clock()
        if self.tty:
            if now - self._last_draw >= self.redraw_s or self.done == self.total:
                self._last_draw = now
                self.stream.write("\r" + self.text(now, bar=True) + "\033[K")
                self.stream.flush()
        elif (self.done - self._last_line_done >= max(1, self.total // 10)
              or now - self._last_line_t >= self.line_every_s or self.done == self.total):
            self._last_line_done, self._last_line_t = self.done, now
            self.stream.write("sweep: " + self.text(now) + "\n")
            self.stream.flush()

    def rate(self, now: float | None = None) -> float:
        elapsed = (self.clock() if now is None else now) - self.t0
        return self.done / elapsed if elapsed > 0 else 0.0

    def text(self, now: float, bar: bool = False) -> str:
        rate = self.rate(now)
        left = self.total - self.done
        eta = left / rate if rate > 0 else float("nan")
        frac = self.done / self.total if self.total else 1.0
        head = ""
        if bar:
            width = 30
            full = int(frac * width)
            head = "[" + "#" * full + "-" * (width - full) + "] "
        extra = "".join(f", {n} {what}" for n, what in ((self.void, "void"), (self.errors, "errors"), (self.lost, "lost")) if n)
        return (f"{head}{self.done}/{self.total} runs ({frac:.0%}), {rate:.2f} runs/s, "
                f"ETA {fmt_duration(eta) if left else '0 s'}{extra}")

    def close(self) -> None:
        if self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()
