"""Helpers of the sweep tests: a teleop subprocess, and tables compared bit for bit."""

import os
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pyarrow as pa

# Columns that say where and how fast a run went, not what it computed.
RUN_ENVIRONMENT = ("wall_time_s", "worker")


def teleop(*args, timeout=180, **kw):
    return subprocess.run([sys.executable, "-m", "common.lab.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, **kw)


def teleop_popen(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "common.lab.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def bits(v):
    """A value with floats as their IEEE bytes (so NaN == NaN and -0.0 != 0.0)."""
    if isinstance(v, float):
        return struct.pack("<d", v)
    if isinstance(v, list):
        return [bits(x) for x in v]
    return v


def comparable(table: pa.Table) -> dict:
    """column -> values as bits, rows sorted by run id, without the run-environment columns."""
    t = table.drop_columns([c for c in RUN_ENVIRONMENT if c in table.column_names]).sort_by("run_id")
    return {name: [bits(v) for v in t.column(name).to_pylist()] for name in t.column_names}


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False
