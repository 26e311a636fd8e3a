"""The slave process's latch store: the safety latch (slave/latch.py) in a small JSON file that survives the process.

``save`` hands the state to a writer thread (the 1 kHz loop never waits for the disk), which writes
it to a temporary file in the same directory, fsyncs it and renames it over the latch file (atomic:
a reader sees the old or the new state, never half of one). ``stored`` is the state written last (the
latch reports a change to the other stations only then). ``load`` at start: no file is a fresh
slave (armed); a file that cannot be read or parsed is reported as unreadable, which the latch takes
as engaged (fail safe). ``close`` waits for the last write.

Default location: ``$XDG_STATE_HOME/teleop/<experiment>.slave-latch.json`` (``~/.local/state`` when
unset); ``teleop slave --latch-file PATH`` chooses another (a volume in a container).
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

from slave.latch import LatchState


def default_latch_path(experiment: str) -> Path:
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / "teleop" / f"{experiment}.slave-latch.json"


class FileLatchStore:
    def __init__(self, path: Path):
        self.path = Path(path)
        self._pending: LatchState | None = None
        self._cv = threading.Condition()
        self._closed = False
        self.writes = 0
        self.errors: list[str] = []
        self._stored: LatchState | None = None  # what the file holds for certain (None: unknown or failed)
        self._thread = threading.Thread(target=self._writer, name="latch-writer", daemon=True)
        self._thread.start()

    def load(self) -> LatchState | None:
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            self._stored = LatchState()  # no file: a fresh slave, armed
            return None
        d = json.loads(text)  # a ValueError or OSError here: the latch treats the store as unreadable
        if not (isinstance(d, dict) and type(d.get("estop")) is bool and type(d.get("armed")) is bool
                and isinstance(d.get("fault"), str) and isinstance(d.get("by"), str)):
            raise ValueError(f"{self.path}: not a latch state")
        state = LatchState(estop=d["estop"], armed=d["armed"], fault=d["fault"], by=d["by"])
        self._stored = state
        return state

    def stored(self) -> LatchState | None:
        """The state last written and fsynced (or read at start); None before any, or after a failed write."""
        return self._stored

    def save(self, state: LatchState) -> None:
        with self._cv:
            self._pending = state
            self._cv.notify()

    def _write(self, state: LatchState) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        data = json.dumps({"estop": state.estop, "armed": state.armed, "fault": state.fault, "by": state.by})
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0), 0o600)
        try:
            os.write(fd, data.encode() + b"\n")
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)
        self.writes += 1

    def _writer(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closed:
                    self._cv.wait()
                state, self._pending = self._pending, None
                if state is None and self._closed:
                    return
            try:
                self._write(state)
            except OSError as e:
                self._stored = None
                self.errors.append(f"{self.path}: {e}")
            else:
                self._stored = state

    def close(self, timeout_s: float = 5.0) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout_s)
