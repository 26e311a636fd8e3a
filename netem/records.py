"""The relay's per-packet record of a run (``teleop netem --out DIR``): written, and read back.

One row per packet copy, in the scheduler's row layout (netem.scheduler.ROW_FIELDS, read by Column):
``netem-packets.csv`` holds every row, in (direction, index) order, copies last; ``netem.parquet`` the departed and
dropped ones with the telemetry's columns besides (intended_delay_s, held_delay_s, error_s). Written by the relay
at the end of a run and by ``teleop recover`` from a killed relay's spool (netem.spool); read by the link replay
(netem.replay) and the relay benchmarks.
"""

from __future__ import annotations

from netem.scheduler import DIRECTIONS, FATES, Column, Fate


def write_records(out, finished, held_rows, summary) -> None:
    """netem.parquet (departed and dropped rows, record and telemetry columns) and netem-packets.csv (every row)."""
    import numpy as np

    from common.timeseries import write_series

    held = np.asarray(held_rows, dtype=np.float64).reshape(-1, len(Column))
    rows = np.concatenate([finished.reshape(-1, len(Column)), held])
    # (direction, index, copy last)
    order = np.lexsort((rows[:, Column.FATE] == Fate.DUPLICATED, rows[:, Column.INDEX], rows[:, Column.DIRECTION]))
    rows = rows[order]
    departed_or_dropped = ~np.isnan(rows[:, Column.ACTUAL]) | (rows[:, Column.FATE] == Fate.DROPPED)
    a = rows[departed_or_dropped]
    fate = np.array(FATES, dtype=object)[a[:, Column.FATE].astype(int)]
    arr, intd, act = a[:, Column.ARRIVAL], a[:, Column.INTENDED], a[:, Column.ACTUAL]
    series = {"direction": a[:, Column.DIRECTION], "arrival_s": arr, "intended_delay_s": intd - arr,
              "held_delay_s": act - arr, "error_s": act - intd,
              "index": a[:, Column.INDEX].astype(np.int64), "profile": a[:, Column.PROFILE].astype(np.int64),
              "delay_s": a[:, Column.DELAY], "intended_departure_s": intd, "actual_departure_s": act, "fate": fate}
    write_series(out / "netem.parquet", series, {"summary": summary})
    # Arrow's CSV writer: shortest round-trip decimal for each float (exact on reading back), empty for NaN; about
    # 0.6 s for the 1.2 M rows of a 10-minute run, where the csv module took 7 s (past the demo's stop timeout).
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = ("index", "direction", "profile", "arrival_s", "delay_s", "intended_departure_s", "actual_departure_s",
             "fate")
    f = lambda c: pa.array(rows[:, c], type=pa.float64(), from_pandas=True)  # noqa: E731  (NaN -> empty)
    table = pa.table([pa.array(rows[:, Column.INDEX].astype(np.int64)),
                      pa.array(np.array(DIRECTIONS, dtype=object)[rows[:, Column.DIRECTION].astype(int)]),
                      pa.array(rows[:, Column.PROFILE].astype(np.int64)),
                      f(Column.ARRIVAL), f(Column.DELAY), f(Column.INTENDED), f(Column.ACTUAL),
                      pa.array(np.array(FATES, dtype=object)[rows[:, Column.FATE].astype(int)])], names=list(names))
    with open(out / "netem-packets.csv", "wb") as fh:
        fh.write((",".join(names) + "\n").encode())
        pacsv.write_csv(table, fh, pacsv.WriteOptions(include_header=False, quoting_style="none"))


def read_records(out) -> dict:
    """The per-packet record of a relay run (``--out DIR``), from netem-packets.csv: columns as numpy arrays
    (direction 0/1, fate as strings; NaN where a time is empty)."""
    import csv
    from pathlib import Path

    import numpy as np

    with open(Path(out) / "netem-packets.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    cols = {h: [r[i] for r in body] for i, h in enumerate(head)}
    f = lambda xs: np.array([float(x) if x else np.nan for x in xs], dtype=np.float64)  # noqa: E731
    return {"index": np.array(cols["index"], dtype=np.int64),
            "direction": np.array([DIRECTIONS.index(x) for x in cols["direction"]], dtype=np.int64),
            "profile": np.array(cols["profile"], dtype=np.int64),
            "arrival_s": f(cols["arrival_s"]), "delay_s": f(cols["delay_s"]),
            "intended_departure_s": f(cols["intended_departure_s"]), "actual_departure_s": f(cols["actual_departure_s"]),
            "fate": np.array(cols["fate"], dtype=object)}
