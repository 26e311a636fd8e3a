"""The results table of a sweep: one Parquet row per run, written as each run completes.

Columns, in this order (the schema is fixed before the first run, so every file agrees):

    run_index            int64   position of the point in the sweep's order (common.lab.sweep.expand)
    run_id               string  SHA-256 of the resolved scenario's canonical form (16 hex digits)
    <swept key> ...      typed as the scenario key (float64, int64, bool, string, list<double>),
                         named as in the sweep file, e.g. "environment.stiffness_n_per_m"
    repeat               int64   repeat number (only with [sweep.repeat])
    scenario             string  the base scenario's name
    smc                  bool    smc.enabled of the run (as ``teleop sim --json`` prints it)
    status               string  "ok", "void" (a run without a metrics window: its metrics are NaN) or "error"
    error                string  the error message (null unless status is "error")
    void                 bool    the verdict's void (common.lab.verdict; null on error)
    warnings             string  the verdict's warnings, one a line (a trip: its time, value, limit and
                                 the parameter to change); "" for none, null on error
    trips                int64   trips and torque offs of the slave's supervision (null on error)
    <metric> ...         every key of ``teleop sim --json``'s metrics, the slave's rests (slave_rests, slave_rest_causes,
                         limits_to_raise: the [safety] keys of those trips), contact_time_s, contact_longest_s,
                         and a bilateral run's figures as bilateral.<key> (common.lab.sweep.worker.run_metrics; null on error)
    link_stats.<key> ... its "link" counters (null on error)
    wall_time_s          float64 simulate()'s wall time (time to the error on error)
    worker               string  host:pid that ran it
    series               string  path of its series file relative to the sweep directory, if kept

On disk, in the sweep directory: ``results.parquet`` (the compacted table) and ``parts/`` (one small
file per run completed since the last compaction, each written to a temporary name and renamed, so
a file that exists is whole). A kill therefore loses at most the runs in flight. Compaction merges
results and parts into a new results.parquet (renamed into place), then deletes the merged parts;
a row found twice (a kill between the two steps) is read once. Reading sorts by run_index.
"""

from __future__ import annotations

import json
import os
import typing
from pathlib import Path
from typing import Any, Literal

import pyarrow as pa
import pyarrow.parquet as pq

from common.lab.sweep.spec import SweepError, key_type

RESULTS = "results.parquet"
PARTS = "parts"
META_KEY = b"teleop_sweep"


def arrow_type(key: str) -> pa.DataType:
    tp = key_type(key)
    if tp is float:
        return pa.float64()
    if tp is int:
        return pa.int64()
    if tp is bool:
        return pa.bool_()
    if tp is str or typing.get_origin(tp) is Literal:
        return pa.string()
    if typing.get_origin(tp) is tuple and typing.get_args(tp)[0] is float:
        return pa.list_(pa.float64())
    raise SweepError(f"{key}: cannot store a value of type {tp} in the table")


def build_schema(param_keys: list[str], repeat: bool, metric_types: dict[str, type], link_keys: list[str],
                 metadata: dict[str, Any]) -> pa.Schema:
    fields = [pa.field("run_index", pa.int64(), nullable=False), pa.field("run_id", pa.string(), nullable=False)]
    fields += [pa.field(k, arrow_type(k)) for k in param_keys]
    if repeat:
        fields.append(pa.field("repeat", pa.int64()))
    fields += [pa.field("scenario", pa.string()), pa.field("smc", pa.bool_()), pa.field("status", pa.string()),
               pa.field("error", pa.string()), pa.field("void", pa.bool_()), pa.field("warnings", pa.string()),
               pa.field("trips", pa.int64())]
    for k, tp in metric_types.items():
        fields.append(pa.field(k, {int: pa.int64(), bool: pa.bool_(), str: pa.string()}.get(tp, pa.float64())))
    fields += [pa.field(f"link_stats.{k}", pa.int64()) for k in link_keys]
    fields += [pa.field("wall_time_s", pa.float64()), pa.field("worker", pa.string()), pa.field("series", pa.string())]
    return pa.schema(fields, metadata={META_KEY: json.dumps(metadata).encode()})


def _files(out_dir: Path) -> list[Path]:
    files = [out_dir / RESULTS] if (out_dir / RESULTS).is_file() else []
    parts = out_dir / PARTS
    if parts.is_dir():
        files += sorted(p for p in parts.iterdir() if p.suffix == ".parquet")
    return files


def read_table(out_dir: str | Path) -> pa.Table | None:
    """Every row written so far (results and parts), each run once, sorted by run_index; None if none."""
    out_dir = Path(out_dir)
    files = _files(out_dir)
    if not files:
        return None
    tables = [pq.read_table(f) for f in files]
    schema = tables[0].schema
    for f, t in zip(files, tables):
        if not t.schema.equals(schema, check_metadata=False):
            raise SweepError(f"{f}: its columns differ from {files[0].name}'s (written by another version?)")
    table = pa.concat_tables([t.replace_schema_metadata(schema.metadata) for t in tables])
    seen: set[str] = set()
    keep = []
    for i, rid in enumerate(table.column("run_id").to_pylist()):
        if rid not in seen:
            seen.add(rid)
            keep.append(i)
    if len(keep) < table.num_rows:
        table = table.take(keep)
    return table.sort_by("run_index")


def table_metadata(table: pa.Table) -> dict[str, Any]:
    md = table.schema.metadata or {}
    return json.loads(md[META_KEY]) if META_KEY in md else {}


def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class TableWriter:
    """Appends rows as part files and compacts them into results.parquet (see the module docstring)."""

    def __init__(self, out_dir: Path, schema: pa.Schema, compact_every: int = 500):
        self.out_dir = Path(out_dir)
        self.schema = schema
        self.compact_every = compact_every
        self.parts = self.out_dir / PARTS
        self.parts.mkdir(parents=True, exist_ok=True)
        for stale in self.parts.glob("*.tmp"):  # a write cut short by a kill
            stale.unlink()
        existing = [int(p.stem) for p in self.parts.glob("*.parquet") if p.stem.isdigit()]
        self._seq = max(existing, default=-1) + 1
        self._since_compaction = len(existing)

    def check_existing(self, table: pa.Table | None) -> None:
        if table is not None and not table.schema.equals(self.schema, check_metadata=False):
            have = set(table.schema.names) ^ set(self.schema.names)
            raise SweepError(f"{self.out_dir}: the table there has other columns ({', '.join(sorted(have)) or 'types'}"
                             " differ); it was written by another version or another sweep: use another --out")

    def append(self, row: dict[str, Any]) -> None:
        _write_atomic(pa.Table.from_pylist([row], schema=self.schema), self.parts / f"{self._seq:08d}.parquet")
        self._seq += 1
        self._since_compaction += 1
        if self._since_compaction >= self.compact_every:
            self.compact()

    def compact(self) -> Path:
        merged = _files(self.out_dir)
        table = read_table(self.out_dir)
        if table is None:
            table = self.schema.empty_table()
        _write_atomic(table.replace_schema_metadata(self.schema.metadata), self.out_dir / RESULTS)
        for f in merged:
            if f.parent == self.parts:
                f.unlink()
        self._since_compaction = 0
        return self.out_dir / RESULTS
