"""CPU time of a process and of each of its threads, from Linux's /proc/<pid>/stat and /proc/<pid>/task/*/stat.

A snapshot holds, for a process and each live thread, utime + stime in clock ticks (``SC_CLK_TCK``, 100 a
second on Linux: a 10 ms resolution, so a share is good to about 1 / duration of a core) and the instant it was
taken; the usage between two snapshots is that time over the wall time between them, in % of one core.
Threads are named by their ``comm`` (the name a thread set, e.g. zenoh's runtime workers); threads of one name
are summed and counted; the main thread (tid = pid) is named "<comm> (main)". A thread that ended between the
snapshots counts in the process's figure only.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

CLK_TCK = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class Snapshot:
    pid: int
    at_s: float  # time.monotonic() when taken
    process_ticks: int  # utime + stime of the whole process (all its threads, ended ones too)
    threads: dict[int, tuple[str, int]] = field(default_factory=dict)  # tid: (comm, utime + stime)


def _stat(path: str) -> tuple[str, int]:
    """(comm, utime + stime) of one /proc stat file. comm may hold spaces and parentheses: it ends at the last ')'."""
    with open(path, "rb") as f:
        raw = f.read().decode(errors="replace")
    head, _, rest = raw.rpartition(")")
    comm = head.split("(", 1)[1] if "(" in head else "?"
    fields = rest.split()  # fields[0] is the state (field 3); utime and stime are fields 14 and 15
    return comm, int(fields[11]) + int(fields[12])


def snapshot(pid: int) -> Snapshot:
    """Raises OSError if the process is gone."""
    at = time.monotonic()
    _comm, total = _stat(f"/proc/{pid}/stat")
    threads: dict[int, tuple[str, int]] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        tids = []
    for tid in tids:
        try:
            threads[int(tid)] = _stat(f"/proc/{pid}/task/{tid}/stat")
        except (OSError, ValueError, IndexError):
            continue  # the thread ended meanwhile
    return Snapshot(pid, at, total, threads)


def usage(a: Snapshot, b: Snapshot) -> dict:
    """``process_percent`` and ``threads`` ({name: percent, or "name xN" for N threads of one name}) between
    two snapshots of one process, busiest first, in % of one core."""
    if a.pid != b.pid or b.at_s <= a.at_s:
        raise ValueError("usage: two snapshots of one process, the second later")
    wall = b.at_s - a.at_s
    pct = 100.0 / (CLK_TCK * wall)
    named: dict[str, list[float]] = {}
    for tid, (comm, ticks) in b.threads.items():
        if tid == b.pid:
            comm = f"{comm} (main)"  # the main thread: the loop's, in the project's processes
        before = a.threads.get(tid, (comm, 0))[1]  # a thread started after ``a`` began at 0
        named.setdefault(comm, []).append((ticks - before) * pct)
    threads = {(name if len(v) == 1 else f"{name} x{len(v)}"): sum(v) for name, v in named.items()}
    return {"process_percent": (b.process_ticks - a.process_ticks) * pct, "wall_s": wall,
            "threads": dict(sorted(threads.items(), key=lambda kv: -kv[1]))}
