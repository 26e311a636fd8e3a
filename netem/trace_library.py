"""The traces a running relay may be told to replay: by name only, from the shipped traces and --trace-dir.

``teleop netem set ... trace trace=NAME`` comes from the network: it must not read a file the operator did
not put there, tell whether a file exists, or block. So at start-up the relay loads its library once:

    netem/traces/*.csv          the shipped traces
    --trace-dir DIR (repeatable)  the operator's: every DIR/*.csv that is a regular file (not a symlink, FIFO
                                or device: opened O_NOFOLLOW | O_NONBLOCK), at most MAX_TRACE_BYTES (1 MiB),
                                at most MAX_TRACES (32) in all, each delay within netem.limits.MAX_DELAY_S

A NAME is ``[A-Za-z0-9][A-Za-z0-9._-]*`` (no path), looked up in that table; a name the table lacks, for
whatever reason, gets the same reply. Files that could not be loaded are reported once, on the relay's
stderr, never in a reply. A control request therefore touches no file at all.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from common.trace_file import TRACES_DIR, Trace, parse_trace, read_trace_file, register_trace

MAX_TRACES = 32
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


class TraceLibrary:
    def __init__(self, trace_dirs=(), shipped: Path | None = TRACES_DIR, log=None):
        from netem.limits import MAX_DELAY_S

        self.traces: dict[str, Trace] = {}
        self.refused: dict[str, str] = {}
        self._log = log if log is not None else (lambda m: print(m, file=sys.stderr, flush=True))
        dirs = ([shipped] if shipped is not None else []) + [Path(d) for d in trace_dirs]
        for d in dirs:
            try:
                entries = sorted(p for p in d.iterdir() if p.name.endswith(".csv"))
            except OSError as e:
                self._log(f"teleop netem: --trace-dir {d}: {e.strerror}")
                continue
            for p in entries:
                name = p.name
                if not NAME.match(name):
                    self._refuse(name, p, "its name is not [A-Za-z0-9._-]")
                    continue
                if name in self.traces:
                    self._refuse(name, p, "a trace of that name is already loaded")
                    continue
                if len(self.traces) >= MAX_TRACES:
                    self._refuse(name, p, f"more than {MAX_TRACES} traces")
                    continue
                try:
                    text = read_trace_file(p, follow_symlinks=False).decode("utf-8")
                    tr = parse_trace(text, str(p))
                except (ValueError, UnicodeDecodeError) as e:
                    self._refuse(name, p, str(e) if isinstance(e, ValueError) else "not UTF-8 text")
                    continue
                worst = max(tr.delays_s)
                if worst > MAX_DELAY_S:
                    self._refuse(name, p, f"a delay of {worst:g} s, more than {MAX_DELAY_S:g} s")
                    continue
                self.traces[name] = tr
                register_trace(name, tr)

    def _refuse(self, name: str, path: Path, why: str) -> None:
        self.refused[name] = why
        self._log(f"teleop netem: trace {path} not loaded: {why}")

    def get(self, name) -> Trace | None:
        """The trace of that name, or None (not a name, not in the library: the same answer)."""
        if not isinstance(name, str) or not NAME.match(name):
            return None
        return self.traces.get(name)

    def names(self) -> list[str]:
        return sorted(self.traces)
