"""Crash-safe Parquet recording of every tick of every process, from the telemetry (``teleop record``).

Layout of a recording directory ``DIR``:

    DIR/segments/<role>-<NNNNN>.parquet   one complete Parquet file per role and ~1 s of rows
                                          (``--segment-s``), written to ``.tmp`` and renamed, so that
                                          every segment file present is whole and readable
    DIR/recording.json                    the run's metadata (written at start), plus stats at close
    DIR/series.parquet                    at a clean close (SIGINT/SIGTERM/--duration): the slave's rows
                                          joined on tick with the master's, the input of ``teleop report DIR``
    DIR/<role>.parquet is not written: the processes' own ``--out`` files keep those names.

A recorder killed with SIGKILL loses the rows not yet in a segment (at most ``--segment-s`` plus one
0.1 s wake-up); :func:`read_recording` concatenates the segments that exist and :func:`merge_recording`
(``teleop record --merge DIR``) writes series.parquet from them afterwards.

Columns are the telemetry's (README "Message schema"), float64, one row per tick (master, slave)
or per packet (netem). Every segment carries, like ``common.timeseries.write_series``, JSON under
the schema metadata key ``b"teleop"``: ``{"scenario": Scenario.to_dict() (from --scenario/--set;
the telemetry does not carry it) or None, "experiment", "role", "segment", "hosts": {"recorder":
hostname}, "start_time_unix_s", "start_time_iso", "versions": {teleop-mfc, eclipse-zenoh,
rerun-sdk, numpy, pyarrow}}``.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

ROLES = ("master", "slave", "netem")
VERSION_PACKAGES = ("teleop-mfc", "eclipse-zenoh", "rerun-sdk", "numpy", "pyarrow")
META_KEY = b"teleop"


def package_versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in VERSION_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def run_metadata(experiment: str, scenario: dict | None = None) -> dict[str, Any]:
    now = time.time()
    return {"scenario": scenario, "experiment": experiment, "hosts": {"recorder": platform.node()},
            "start_time_unix_s": now, "start_time_iso": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(now)),
            "versions": package_versions()}


def _write_parquet_atomic(path: Path, columns: dict[str, np.ndarray], metadata: dict) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({k: pa.array(v) for k, v in columns.items()})
    table = table.replace_schema_metadata({META_KEY: json.dumps(metadata, default=float).encode()})
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class Recorder:
    """Consumer of :class:`common.viz.TelemetryTap`: buffers rows per role, writes one segment file per
    role every ``segment_s`` seconds (wall clock), and at ``close()`` the last segments and series.parquet."""

    def __init__(self, out: Path, metadata: dict, segment_s: float = 1.0, merge_at_close: bool = True):
        self.out = Path(out)
        self.seg_dir = self.out / "segments"
        self.seg_dir.mkdir(parents=True, exist_ok=True)
        self.metadata = dict(metadata)
        self.segment_s = segment_s
        self.merge_at_close = merge_at_close
        self._buf: dict[str, list] = {r: [] for r in ROLES}
        self._seg_no: dict[str, int] = {}
        self._last_write = time.perf_counter()
        self.rows_written = {r: 0 for r in ROLES}
        self.segments = 0
        self.closed_cleanly = False
        from common.transport import write_json

        write_json(self.out / "recording.json", {"metadata": self.metadata})

    def consume(self, items) -> None:
        for _t, b in items:
            if b.rows:
                self._buf.setdefault(b.role, []).append(b.columns)
        if time.perf_counter() - self._last_write >= self.segment_s:
            self.write_segments()

    def write_segments(self) -> None:
        self._last_write = time.perf_counter()
        for role, bufs in self._buf.items():
            if not bufs:
                continue
            names = list(bufs[0])
            for c in bufs[1:]:
                names = [n for n in names if n in c]
            cols = {n: np.concatenate([c[n] for c in bufs]) for n in names}
            i = self._seg_no.get(role, 0)
            self._seg_no[role] = i + 1
            _write_parquet_atomic(self.seg_dir / f"{role}-{i:05d}.parquet", cols,
                                  {**self.metadata, "role": role, "segment": i})
            self.rows_written[role] = self.rows_written.get(role, 0) + (len(cols[names[0]]) if names else 0)
            self.segments += 1
            self._buf[role] = []

    def close(self, stats: dict | None = None) -> None:
        from common.transport import write_json

        self.write_segments()
        merged = None
        if self.merge_at_close:
            merged = merge_recording(self.out)
        self.closed_cleanly = True
        write_json(self.out / "recording.json", {"metadata": self.metadata, "rows_written": self.rows_written,
                                                 "segments": self.segments, "series": str(merged) if merged else None,
                                                 "closed_cleanly": True, **({"stats": stats} if stats else {})})


def read_recording(path: Path) -> dict[str, tuple[dict[str, np.ndarray], dict[str, Any]]]:
    """{role: (columns, metadata)} from DIR/segments (or DIR itself holding the segment files): the
    segments of each role concatenated in order, rows sorted by tick (master, slave) and duplicates dropped.
    Files still named ``*.tmp`` (a segment being written when the recorder was killed) are ignored."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = Path(path)
    if (d / "segments").is_dir():
        d = d / "segments"
    out = {}
    for role in ROLES:
        files = sorted(d.glob(f"{role}-*.parquet"))
        if not files:
            continue
        tables, md = [], {}
        for f in files:
            t = pq.read_table(f)
            meta = t.schema.metadata or {}
            if META_KEY in meta and not md:
                md = json.loads(meta[META_KEY])
            tables.append(t.replace_schema_metadata(None))
        table = pa.concat_tables(tables, promote_options="default")
        cols = {n: table.column(n).to_numpy() for n in table.column_names}
        if "tick" in cols and cols["tick"].size:
            _, idx = np.unique(cols["tick"], return_index=True)  # sorted by tick, first occurrence
            cols = {n: v[idx] for n, v in cols.items()}
        md = {k: v for k, v in md.items() if k != "segment"}
        md["segments"] = len(files)
        out[role] = (cols, md)
    return out


def recording_series(rec: dict) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The slave's rows (one per slave tick) plus the master's columns at the same tick (left join on
    tick; the master's columns also in the slave's get the prefix ``master_``), with the metadata."""
    if "slave" not in rec:
        raise ValueError("recording has no slave rows")
    s, md = rec["slave"]
    series = dict(s)
    if "master" in rec:
        m, _ = rec["master"]
        ticks = s["tick"]
        pos = np.searchsorted(m["tick"], ticks)
        pos_c = np.clip(pos, 0, max(m["tick"].size - 1, 0))
        hit = (m["tick"].size > 0) & (pos < m["tick"].size)
        hit = hit & (m["tick"][pos_c] == ticks) if m["tick"].size else np.zeros(ticks.size, bool)
        for n, v in m.items():
            if n in ("tick", "time_s"):
                continue
            col = np.full(ticks.size, np.nan)
            if v.size:
                col[hit] = v[pos_c[hit]]
            series[n if n not in s else f"master_{n}"] = col
    md = {**md, "role": "slave+master"}
    return series, md


def merge_recording(path: Path) -> Path | None:
    """Write DIR/series.parquet from the segments (slave joined with master); None if no slave rows."""
    from common.timeseries import write_series

    rec = read_recording(path)
    if "slave" not in rec:
        return None
    series, md = recording_series(rec)
    return write_series(Path(path) / "series.parquet", series, md)
