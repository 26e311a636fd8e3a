"""What a real-time process leaves in ``--out``: at exit its series and summary, after a crash its row spool.

At a clean exit (:func:`write_run_outputs`): ``<out>/<role>.parquet`` (every row, with the summary in the
schema metadata) and ``<out>/<role>.json``; the row spool ``<out>/<role>.rows`` (common.transport.spool) is
then removed. After a kill the spool is still there: :func:`recover_outputs` (``teleop recover DIR``) turns
every spool without its parquet into ``<role>.parquet`` and ``<role>.json`` with ``"recovered": true``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Callable, Mapping

from common.transport.spool import SUFFIX, read_rows, spool_path


def write_json(path: Path, obj) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=float) + "\n")
    tmp.replace(path)


def write_series_atomic(path: Path, series: dict, metadata: dict) -> Path:
    """Written under a temporary name, then renamed into place (a reader sees all of it or nothing). Without
    pyarrow a ``.parquet`` path becomes ``.csv`` with its metadata sidecar (common.timeseries.write_series):
    both renamed. Returns the path written."""
    from common.timeseries import sidecar, write_series

    path = Path(path)
    tmp = path.with_name(f"{path.stem}.tmp{path.suffix}")
    written = write_series(tmp, series, metadata)
    final = path if written == tmp else path.with_suffix(written.suffix)
    if written.suffix == ".csv" and sidecar(written).exists():
        os.replace(sidecar(written), sidecar(final))
    os.replace(written, final)
    return final


def write_run_outputs(args, role: str, series: dict, summary: dict) -> None:
    """At exit of a real-time process: ``<out>/<role>.parquet`` and ``<role>.json`` with ``--out`` (then the
    row spool is removed), and the timing and link summary on stderr unless ``--quiet``."""
    from common.build_info import provenance

    summary.setdefault("provenance", provenance())
    if args.out:
        write_series_atomic(args.out / f"{role}.parquet", series, {"summary": summary})
        write_json(args.out / f"{role}.json", summary)
        try:
            spool_path(args.out, role).unlink()
        except FileNotFoundError:
            pass
    if not args.quiet:
        print(json.dumps({role: summary["timing"], "link": summary["link"]}), file=sys.stderr)


def recover_outputs(out: Path, writers: Mapping[str, Callable[[Path, dict, dict], None]]) -> dict[str, Path]:
    """Turn every ``<role>.rows`` spool in ``out`` that has no ``<role>.parquet`` into one (and a summary JSON
    saying it was recovered). ``writers``: the roles whose outputs are not one series, each with what writes
    them from the spool's columns and the summary (the relay's: netem.spool.write_recovered). Returns {role:
    parquet path} of what was written."""
    out = Path(out)
    done = {}
    for spool in sorted(out.glob(f"*{SUFFIX}")):
        role = spool.name[: -len(SUFFIX)]
        target = out / f"{role}.parquet"
        if target.exists():
            continue
        cols, meta = read_rows(spool)
        n = len(next(iter(cols.values()))) if cols else 0
        summary = {"role": role, "recovered": True, "rows": n, "spool": spool.name, **meta}
        writer = writers.get(role)
        if writer is not None:
            writer(out, cols, summary)
        else:
            write_series_atomic(target, cols, {"summary": summary})
            write_json(out / f"{role}.json", summary)
        done[role] = target
    return done
