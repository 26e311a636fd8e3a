"""Delay traces: one row per packet (``delay_s``, ``lost``), read safely, and the names a process has loaded.

A trace file is CSV with the header ``delay_s,lost`` (in either order, other columns ignored, ``#`` lines are
comments); row n is packet n's delay and fate. :func:`read_trace_file` reads only a regular file of at most
MAX_TRACE_BYTES, opened non-blocking (a FIFO or a device is refused, never read) and, on request, without
following a symbolic link. :func:`load_trace` returns a trace registered by name (the relay's library,
netem.trace_library) without touching the file system, else reads the path (relative: the working
directory, then netem/traces/), cached by path, mtime and size. It is on the floor, beside the parameters,
because loading a scenario checks its trace files (common/params/) and the relay reads them (netem/); the
shipped traces themselves are package data of netem.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

TRACES_DIR = Path(__file__).resolve().parent.parent / "netem" / "traces"  # netem's package data


class Trace(NamedTuple):
    path: Path
    delays_s: tuple[float, ...]
    lost: tuple[bool, ...]


#: largest trace file read (bytes): ~90 000 rows of the shipped format
MAX_TRACE_BYTES = 1 << 20
#: traces a process has loaded by name (netem.trace_library: the relay's shipped traces and --trace-dir);
#: load_trace of a registered name returns it without touching the file system
_REGISTRY: dict[str, Trace] = {}


def register_trace(name: str, trace: Trace) -> None:
    _REGISTRY[name] = trace


def registered_trace(name: str) -> Trace | None:
    return _REGISTRY.get(name)


def resolve_trace_path(path: str | Path) -> Path:
    """``path`` as given if it exists (absolute, or relative to the working directory), else in netem/traces/."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    q = TRACES_DIR / p
    return q if q.exists() else p


def load_trace(path: str | Path) -> Trace:
    """Read a delay trace: CSV with columns delay_s (>= 0, finite) and lost (0 or 1), one row per packet.

    A name registered with :func:`register_trace` is returned as loaded. Otherwise the file must be a regular
    file of at most MAX_TRACE_BYTES (opened non-blocking: a FIFO or a device is refused, never read)."""
    got = _REGISTRY.get(str(path))
    if got is not None:
        return got
    p = resolve_trace_path(path)
    try:
        stat = p.stat()
    except OSError as e:
        raise ValueError(f"cannot read {p}: {e.strerror}") from None
    return _load_trace(str(p.resolve()), stat.st_mtime_ns, stat.st_size)


def read_trace_file(path: str | Path, follow_symlinks: bool = True) -> bytes:
    """The bytes of a trace file: a regular file of at most MAX_TRACE_BYTES (ValueError otherwise), opened with
    O_NONBLOCK (a FIFO never blocks) and, unless ``follow_symlinks``, O_NOFOLLOW."""
    import os
    import stat as st

    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0) | (0 if follow_symlinks else os.O_NOFOLLOW)
    try:
        fd = os.open(path, flags)
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror}") from None
    try:
        info = os.fstat(fd)
        if not st.S_ISREG(info.st_mode):
            raise ValueError(f"{path} is not a regular file")
        if info.st_size > MAX_TRACE_BYTES:
            raise ValueError(f"{path} is {info.st_size} bytes, more than the {MAX_TRACE_BYTES} a trace may have")
        chunks, total = [], 0
        while True:
            b = os.read(fd, 1 << 16)
            if not b:
                break
            total += len(b)
            if total > MAX_TRACE_BYTES:
                raise ValueError(f"{path} grew past the {MAX_TRACE_BYTES} bytes a trace may have")
            chunks.append(b)
        return b"".join(chunks)
    finally:
        os.close(fd)


def parse_trace(text: str, path: str) -> Trace:
    """The rows of a trace's text (header delay_s,lost in either order, ``#`` comment lines), validated."""
    lines = [ln for ln in text.splitlines() if not ln.startswith("#")]
    if not lines or not lines[0].strip():
        raise ValueError(f"{path} needs a header with columns delay_s, lost (got None)")
    names = [h.strip() for h in lines[0].split(",")]
    if not {"delay_s", "lost"} <= set(names):
        raise ValueError(f"{path} needs a header with columns delay_s, lost (got {names})")
    i_d, i_l, width = names.index("delay_s"), names.index("lost"), len(names)
    delays: list[float] = []
    lost: list[bool] = []
    for i, line in enumerate(lines[1:]):
        if not line.strip():
            continue
        row = line.split(",")
        n = i + 2
        if len(row) < width:
            row += [""] * (width - len(row))
        raw_d, raw_l = row[i_d].strip(), row[i_l].strip()
        try:
            flag = int(raw_l)
            d = float(raw_d) if raw_d else (0.0 if flag else math.nan)
        except ValueError:
            raise ValueError(f"{path} row {n}: delay_s must be a number and lost 0 or 1, "
                             f"got {row[i_d]!r}, {row[i_l]!r}") from None
        if flag not in (0, 1):
            raise ValueError(f"{path} row {n}: lost must be 0 or 1, got {row[i_l]!r}")
        if not math.isfinite(d) or d < 0:
            if flag:
                d = 0.0
            else:
                raise ValueError(f"{path} row {n}: delay_s must be finite and >= 0, got {row[i_d]!r}")
        delays.append(d)
        lost.append(bool(flag))
    if not delays:
        raise ValueError(f"{path} has no rows")
    return Trace(Path(path), tuple(delays), tuple(lost))


@lru_cache(maxsize=16)
def _load_trace(path: str, _mtime_ns: int, _size: int) -> Trace:
    data = read_trace_file(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not UTF-8 text") from None
    return parse_trace(text, path)
