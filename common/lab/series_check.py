"""A recorded series checked and put in order before anything is measured on it (issue 23, item 4).

A file is not trusted to be what a run wrote: rows may be out of order (segments merged, a file edited),
repeated, missing, or hold non-finite values. :func:`check_series` returns the series sorted by tick and
what it found:

    order       rows sorted by the tick column (stable), else by time_s; rows whose tick (or time_s) is not
                finite are dropped and counted
    duplicates  rows that repeat a tick already present: the first of each tick is kept, the others dropped
                and counted
    missing     ticks absent between the first and the last tick present
    non-finite  per measured column (:data:`MEASURED`), the rows that hold NaN or inf where the slave ran
                (a ``slave_ran`` column of NaN, or 0, marks a tick the slave did not run, whose NaN are expected;
                a ground-truth column NaN on every row is a real drive's, which has none: not a finding)

Each finding is one warning text (:attr:`SeriesCheck.warnings`, with its kind in :attr:`SeriesCheck.findings`);
a series in order with none of them gives none. Missing ticks of a process's series are the ticks it skipped,
which the verdict also counts from its summary: common.lab.runs gives that warning the role's ``skipped_ticks``
cause. Ordering makes the metrics of a shuffled file the metrics of the ordered one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from common.params.ticks import seconds_to_ticks

#: the slave's measured columns: finite on every tick the slave ran, in every kind of run
MEASURED = ("time_s", "x_slave", "v_slave", "x_encoder", "x_virtual", "f_env", "current")
#: ... of which the simulated drive's ground truth: NaN on every row of a real drive's run, which is not a finding
GROUND_TRUTH = ("x_slave", "v_slave", "f_env")


@dataclass(frozen=True)
class SeriesCheck:
    rows: int  # rows in the file
    reordered: bool = False  # the rows were not in tick order
    bad_index_rows: int = 0  # rows dropped: tick (or time_s) not finite
    duplicate_ticks: int = 0  # rows dropped: a tick already present
    missing_ticks: int = 0  # gaps between the first and the last tick
    non_finite: dict[str, int] = field(default_factory=dict)  # column -> rows with NaN or inf where the slave ran

    @property
    def findings(self) -> list[tuple[str, str]]:
        """(warning, kind) per finding; kind one of order, bad_index, duplicate, missing, non_finite."""
        out = []
        if self.reordered:
            out.append(("the series' rows were not in tick order: sorted by tick before measuring", "order"))
        if self.bad_index_rows:
            out.append((f"{self.bad_index_rows} rows without a finite tick (or time_s) dropped", "bad_index"))
        if self.duplicate_ticks:
            out.append((f"{self.duplicate_ticks} rows repeat a tick already present: the first row of each tick kept",
                        "duplicate"))
        if self.missing_ticks:
            out.append((f"{self.missing_ticks} ticks missing between the first and the last row", "missing"))
        if self.non_finite:
            cols = ", ".join(f"{c} {n}" for c, n in sorted(self.non_finite.items()))
            out.append((f"non-finite values on ticks the slave ran, rows per column: {cols} (left out of the metrics)",
                        "non_finite"))
        return out

    @property
    def warnings(self) -> list[str]:
        return [text for text, _kind in self.findings]


def _index(series: Mapping[str, np.ndarray]) -> np.ndarray:
    if "tick" in series:
        return np.asarray(series["tick"], dtype=np.float64)
    return np.asarray(series["time_s"], dtype=np.float64)


def check_series(series: Mapping[str, np.ndarray], period_s: float | None = None) -> tuple[dict[str, np.ndarray], SeriesCheck]:
    """(the series sorted by tick, without repeated ticks; what was found). ``period_s`` turns time_s gaps into
    missing ticks for a series without a tick column."""
    cols = {k: np.asarray(v) for k, v in series.items()}
    n = int(np.asarray(cols.get("time_s", ())).size)
    if n == 0:
        return cols, SeriesCheck(rows=0)
    key = _index(cols)
    good = np.isfinite(key)
    bad = int(n - good.sum())
    order = np.flatnonzero(good)[np.argsort(key[good], kind="stable")]
    reordered = bool(np.any(np.diff(key[good]) < 0))
    k = key[order]
    first = np.ones(k.size, dtype=bool)
    first[1:] = k[1:] != k[:-1]
    dup = int(k.size - first.sum())
    keep = order[first]
    out = {c: v[keep] if v.shape[:1] == (n,) else v for c, v in cols.items()}
    ks = key[keep]
    if "tick" in cols:
        missing = int(ks[-1] - ks[0] + 1 - ks.size) if ks.size else 0
    elif period_s and np.isfinite(period_s) and period_s > 0 and ks.size:
        missing = seconds_to_ticks(ks[-1] - ks[0], period_s) + 1 - ks.size
    else:
        missing = 0
    ran = np.ones(keep.size, dtype=bool)
    if "slave_ran" in out:
        ran = np.asarray(out["slave_ran"], dtype=np.float64) > 0.0  # 1 on time, 0.5 late; NaN (or 0): not run
    nonfinite = {}
    for c in MEASURED:
        if c in out and out[c].dtype != object:
            finite = np.isfinite(np.asarray(out[c], dtype=np.float64))
            if c in GROUND_TRUTH and not finite.any():
                continue  # a real drive's run: no true position, speed or force on any row (metrics: x_encoder)
            bad_c = int(np.sum(~finite & ran))
            if bad_c:
                nonfinite[c] = bad_c
    return out, SeriesCheck(rows=n, reordered=reordered, bad_index_rows=bad, duplicate_ticks=dup,
                            missing_ticks=max(0, missing), non_finite=nonfinite)
