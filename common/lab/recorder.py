"""Crash-safe Parquet recording of every tick of every process, from the telemetry (``teleop record``).

Layout of a recording directory ``DIR``:

    DIR/segments/<role>-<NNNNN>.parquet   one complete Parquet file per role and ~1 s of rows
                                          (``--segment-s``), written to ``.tmp`` and renamed, so that
                                          every segment file present is whole and readable
    DIR/recording.json                    the run's metadata (written at start), plus stats at close
    DIR/series.parquet                    at a clean close (SIGINT/SIGTERM/--duration): the slave's rows
                                          with the master's columns at the command tick the slave played
                                          (common.lab.alignment.align_master), the input of ``teleop report DIR``
    DIR/<role>.parquet is not written: the processes' own ``--out`` files keep those names.

A recorder killed with SIGKILL loses the rows not yet in a segment (at most ``--segment-s`` plus one
0.1 s wake-up); :func:`read_recording` concatenates the segments that exist and :func:`merge_recording`
(``teleop record --merge DIR``) writes series.parquet from them afterwards.

Columns are the telemetry's (docs/protocol.md), float64, one row per tick (master, slave)
or per packet (netem). Every segment carries, like ``common.timeseries.write_series``, JSON under
the schema metadata key ``b"teleop"``: ``{"scenario": Scenario.to_dict() (from --scenario/--set;
the telemetry does not carry it) or None, "experiment", "role", "segment", "hosts": {"recorder":
hostname}, "start_time_unix_s", "start_time_iso", "versions": {teleop-mfc, eclipse-zenoh,
rerun-sdk, numpy, pyarrow}}``.

Live profile switches: the caller (``teleop record``) asks the relay's ``netem/status`` now and then and
gives each reply to :meth:`Recorder.note_relay_status`; each new profile number is a switch, its instant
(the relay's clock) placed on the slave's run time with :class:`common.lab.viz.ClockMap` (from the
telemetry's own arrival times, right to within the telemetry latency). ``recording.json`` and the
metadata of series.parquet carry ``relay_profiles`` (each direction's first profile) and
``profile_switches`` ([{"direction", "profile", "spec", "t_s"}]).

Rotation (``keep_s``): segments whose rows are all older than ``keep_s`` seconds are deleted as new
ones are written, so a recording that runs for ever stays bounded (series.parquet then holds the last
``keep_s`` seconds).
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from common.lab.alignment import align_master
from common.params.ticks import seconds_to_ticks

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


def _warm_parquet_writer() -> None:
    """Import what the first segment's write needs before the run, not in it: ``pa.table`` of a dict looks
    for pandas and imports it (with pyarrow.compute) on first use, which took the tap's thread several seconds
    against the subscribers' callbacks for the GIL, so no segment was written in the run's first seconds and a
    SIGKILL then lost all of them (tests/realtime/test_recorder.py)."""
    import pyarrow as pa
    import pyarrow.parquet  # noqa: F401

    pa.table({"warm": pa.array(np.zeros(1))})


class Recorder:
    """Consumer of :class:`common.lab.telemetry_tap.TelemetryTap`: buffers rows per role, writes one segment file per
    role every ``segment_s`` seconds (wall clock), and at ``close()`` the last segments and series.parquet."""

    def __init__(self, out: Path, metadata: dict, segment_s: float = 1.0, merge_at_close: bool = True,
                 keep_s: float | None = None):
        from common.lab.viz import ClockMap

        self.out = Path(out)
        self.keep_s = keep_s
        self.deleted_segments = 0
        self._written: list[tuple[float, Path]] = []  # (wall instant written, path), for the rotation
        self.clock = ClockMap()
        self.t0_recv: dict[str, float] = {}  # per role: the recorder's clock at its tick 0, from the batches' arrivals
        self.relay_profiles: dict[str, str] = {}
        self._switches: list[dict] = []  # {"direction", "profile", "spec", "applied_relay_s"}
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
        from common.transport.outputs import write_json

        write_json(self.out / "recording.json", {"metadata": self.metadata})
        _warm_parquet_writer()

    def consume(self, items) -> None:
        for t, b in items:
            if b.rows:
                self._buf.setdefault(b.role, []).append(b.columns)
                if b.role in ("master", "slave") and "time_s" in b.columns:
                    ts = np.asarray(b.columns["time_s"], dtype=np.float64)
                    if ts.size:
                        step = float(ts[1] - ts[0]) if ts.size > 1 else 0.0
                        t0 = t - (float(ts[-1]) + step)  # the recorder's instant of the role's tick 0 (upper bound)
                        self.t0_recv[b.role] = min(self.t0_recv.get(b.role, t0), t0)
                if b.role == "slave" and "time_s" in b.columns:
                    self.clock.see_ticks(t, np.asarray(b.columns["time_s"]))
                elif b.role == "netem" and "held_delay_s" in b.columns and "arrival_s" in b.columns:
                    self.clock.see_relay(t, b.columns)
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
            path = self.seg_dir / f"{role}-{i:05d}.parquet"
            _write_parquet_atomic(path, cols, {**self.metadata, "role": role, "segment": i})
            self._written.append((time.time(), path))
            self.rows_written[role] = self.rows_written.get(role, 0) + (len(cols[names[0]]) if names else 0)
            self.segments += 1
            self._buf[role] = []
        self._rotate()

    def _rotate(self) -> None:
        if self.keep_s is None:
            return
        cutoff = time.time() - self.keep_s - self.segment_s
        while self._written and self._written[0][0] < cutoff:
            _t, path = self._written.pop(0)
            path.unlink(missing_ok=True)
            self.deleted_segments += 1

    def note_relay_status(self, reply: dict) -> bool:
        """A ``netem/status`` reply; True if it showed a profile not seen before."""
        new = False
        for d in ("forward", "backward"):
            st = reply.get(d) or {}
            if "profile" not in st:
                continue
            prof, spec = int(st["profile"]), str(st.get("spec", ""))
            if prof == 0:
                if d not in self.relay_profiles:
                    self.relay_profiles[d] = spec
                    new = True
                continue
            if any(w["direction"] == d and w["profile"] == prof for w in self._switches):
                continue
            applied = float(reply["clock_s"]) - float(st.get("since_s", 0.0)) if "clock_s" in reply else None
            self._switches.append({"direction": d, "profile": prof, "spec": spec, "applied_relay_s": applied,
                                   "first_index": st.get("first_index")})
            new = True
        if new:
            self._write_info()
        return new

    def profile_switches(self) -> list[dict]:
        out = []
        for w in self._switches:
            t = None
            if self.clock.ready and w["applied_relay_s"] is not None:
                t = float(self.clock.run_time(np.array([w["applied_relay_s"]]))[0])
            out.append({"direction": w["direction"], "profile": w["profile"], "spec": w["spec"], "t_s": t,
                        "first_index": w["first_index"]})
        return sorted(out, key=lambda w: (w["t_s"] is None, w["t_s"] or 0.0))

    def _info(self) -> dict:
        return {"metadata": self.metadata, "relay_profiles": dict(self.relay_profiles),
                "profile_switches": self.profile_switches(), "t0_recv_s": dict(self.t0_recv), "rows_written": self.rows_written,
                "segments": self.segments, "deleted_segments": self.deleted_segments, "keep_s": self.keep_s}

    def _write_info(self, **extra) -> None:
        from common.transport.outputs import write_json

        write_json(self.out / "recording.json", {**self._info(), **extra})

    def close(self, stats: dict | None = None) -> None:
        self.write_segments()
        self._write_info()  # the switches, for the merge
        merged = None
        if self.merge_at_close:
            merged = merge_recording(self.out)
        self.closed_cleanly = True
        self._write_info(series=str(merged) if merged else None, closed_cleanly=True,
                         **({"stats": stats} if stats else {}))


def read_recording(path: Path,
                   roles: tuple[str, ...] = ROLES) -> dict[str, tuple[dict[str, np.ndarray], dict[str, Any]]]:
    """{role: (columns, metadata)} from DIR/segments (or DIR itself holding the segment files), for ``roles``: the
    segments of each role concatenated in order, rows sorted by tick (master, slave) and duplicates dropped.
    Files still named ``*.tmp`` (a segment being written when the recorder was killed) are ignored."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = Path(path)
    if (d / "segments").is_dir():
        d = d / "segments"
    out = {}
    for role in roles:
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


def recording_series(rec: dict, info: dict | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The slave's rows (one per slave tick) plus the master's columns at the command tick the slave played
    (:func:`common.lab.alignment.align_master`: the master's columns also in the slave's get the prefix ``master_``),
    with the metadata (and, from ``info`` = recording.json, the relay's profiles and switches)."""
    from common.lab.metrics import series_period_s

    if "slave" not in rec:
        raise ValueError("recording has no slave rows")
    s, md = rec["slave"]
    sc = md.get("scenario") if isinstance(md.get("scenario"), dict) else None
    rate = ((sc or {}).get("run") or {}).get("rate_hz")
    T = 1.0 / float(rate) if rate else series_period_s(s)
    t0 = (info or {}).get("t0_recv_s") or {}
    offset = seconds_to_ticks(t0["slave"] - t0["master"], T) if "slave" in t0 and "master" in t0 and T > 0 else None
    series, alignment = align_master(s, rec["master"][0] if "master" in rec else None, T, offset)
    md = {**md, "role": "slave+master", "alignment": alignment}
    if info:
        md["relay_profiles"] = info.get("relay_profiles") or {}
        md["profile_switches"] = info.get("profile_switches") or []
    return series, md


def merge_recording(path: Path) -> Path | None:
    """Write DIR/series.parquet from the segments (slave joined with master); None if no slave rows."""
    from common.timeseries import write_series

    rec = read_recording(path)
    if "slave" not in rec:
        return None
    try:
        info = json.loads((Path(path) / "recording.json").read_text())
    except (OSError, ValueError):
        info = None
    series, md = recording_series(rec, info)
    return write_series(Path(path) / "series.parquet", series, md)
