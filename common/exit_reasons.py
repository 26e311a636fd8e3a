"""Why a child process of ``teleop demo`` (or a test's launch) ended with a non-zero status, in one line.

    code 0      nothing to say
    code None   it had not exited when it was stopped (still running at the run's end plus the grace time)
    code < 0    killed by that signal (SIGKILL, SIGTERM, ...: nothing of its own could be said)
    code > 0    its last words: the last non-empty line of its log (stdout and stderr), which for a Python
                failure is the exception (the traceback's last line) and for a refusal the message naming
                the key or file; "(its log says nothing)" if the log is empty or unreadable

Each process already prints its own reason on stderr (common/lab/cli.py: a refusal or an error's message, an
uncaught exception's traceback); this is for the demo, whose children write to OUT/<role>.log, so that the
reason also reaches the demo's stderr and summary. Only the log's tail is read (``TAIL_BYTES``).
"""

from __future__ import annotations

import signal
from pathlib import Path

TAIL_BYTES = 8192


def last_line(log: Path | None) -> str:
    """The last non-empty line of ``log`` (its last TAIL_BYTES), '' if none."""
    if log is None:
        return ""
    try:
        with open(log, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - TAIL_BYTES))
            tail = f.read().decode("utf-8", "replace")
    except OSError:
        return ""
    for line in reversed(tail.splitlines()):
        if line.strip():
            return line.strip()[:300]
    return ""


def exit_reason(role: str, code: int | None, log: Path | None = None) -> str | None:
    """One line saying why ``role`` ended with ``code`` (None for a clean exit)."""
    if code == 0:
        return None
    if code is None:
        return f"the {role} had not exited by the end of the run and its grace time: it was stopped"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"the {role} was killed by {name}"
    said = last_line(log)
    where = f" (log {log})" if log is not None else ""
    return f"the {role} exited with code {code}: {said or '(its log says nothing)'}{where}"
