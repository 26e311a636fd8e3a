"""Writing and reading per-tick time series (one row per tick, SI units) as Parquet or CSV."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np


def write_series(path: Path, series: Mapping[str, np.ndarray], metadata: Mapping[str, Any] | None = None) -> Path:
    """Parquet (``.parquet``, with ``metadata`` as JSON in the schema) or CSV (``.csv``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({k: pa.array(v) for k, v in series.items()})
        if metadata:
            table = table.replace_schema_metadata({b"teleop": json.dumps(metadata).encode()})
        pq.write_table(table, path)
    elif path.suffix == ".csv":
        names = list(series)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for row in zip(*(series[n] for n in names)):
                w.writerow([repr(float(x)) for x in row])
    else:
        raise ValueError(f"{path}: unknown series format (use .parquet or .csv)")
    return path


def read_series(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        meta = table.schema.metadata or {}
        md = json.loads(meta[b"teleop"]) if b"teleop" in meta else {}
        return {n: table.column(n).to_numpy() for n in table.column_names}, md
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    names, data = rows[0], np.array(rows[1:], dtype=np.float64).reshape(-1, len(rows[0]))
    return {n: data[:, i] for i, n in enumerate(names)}, {}
