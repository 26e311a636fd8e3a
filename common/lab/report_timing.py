"""The timing health of a real-time run, as a table in every report of one (issue 26, item 5).

From a :class:`common.lab.runs.Run` of kind "processes" or "recording" (a simulator run has no timing: the
table is not written). Per process (master, slave) and for the relay:

    skipped ticks         the process's ``timing.skipped`` of ``ticks + skipped`` (common.lab.verdict.skipped_fraction)
    longest stall         the longest run of consecutive ticks it did not run, times T (verdict.longest_gap_ticks)
    late start            the ticks it had missed when it reached its loop, times T (verdict.leading_late_ticks)
    lateness p99          its ``timing.lateness_p99_s``: how late a tick began after its instant
    departure error p99   the relay's ``delay_error_p99_s``: how late it departed a packet after its delay
    late packets          packets the relay departed more than netem.replay.ON_TIME_S after their delay, per
                          direction (its record, netem.parquet, where the run directory has it)

Each row states the verdict's limit (common/lab/verdict.py); a value beyond it also gives a warning there.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from common.lab import verdict

ROLES = ("master", "slave")


def _ms(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(float(x)) else f"{1e3 * float(x):.2f} ms"


def late_packets(run_dir: Path, on_time_s: float) -> dict[str, int] | None:
    """Packets per direction the relay departed more than ``on_time_s`` after their delay (None: no record)."""
    path = run_dir / "netem.parquet"
    if not path.is_file():
        return None
    from common.timeseries import read_series

    rec, _ = read_series(path)
    err = np.asarray(rec["held_delay_s"], dtype=np.float64) - np.asarray(rec["intended_delay_s"], dtype=np.float64)
    late = np.isfinite(err) & (err > on_time_s)
    d = np.asarray(rec["direction"])
    return {name: int(np.count_nonzero(late & (d == i))) for i, name in enumerate(("forward", "backward"))}


def timing_rows(processes: Mapping[str, Mapping[str, Any]], role_series: Mapping[str, Mapping[str, np.ndarray]],
                period_s: float, late: Mapping[str, int] | None) -> list[tuple[str, str, str, str, str]]:
    """(what, master, slave, relay, the verdict's limit) rows."""
    skipped, stall, start, lateness = [], [], [], []
    for role in ROLES:
        proc, series = processes.get(role) or {}, role_series.get(role)
        t = proc.get("timing") or {}
        f = verdict.skipped_fraction(proc, series)
        n = t.get("skipped")
        skipped.append("-" if f is None else (f"{int(n)} ({100 * f:.2f} %)" if n is not None else f"{100 * f:.2f} %"))
        stall.append(_ms(verdict.longest_gap_ticks(series) * period_s) if series else "-")
        start.append(_ms(verdict.leading_late_ticks(series) * period_s) if series else "-")
        lateness.append(_ms(t.get("lateness_p99_s")))
    relay = processes.get("netem") or {}
    from netem.replay import ON_TIME_S

    late_txt = "-" if late is None else f"{late['forward']} forward, {late['backward']} backward"
    return [
        ("skipped ticks", *skipped, "", f"doubtful above {100 * verdict.SKIPPED_LIMIT:g} % of the ticks"),
        ("longest stall", *stall, "", f"doubtful above {1e3 * verdict.STALL_LIMIT_S:g} ms"),
        ("late start (ticks missed before its loop)", *start, "", f"doubtful above {1e3 * verdict.LATE_START_LIMIT_S:g} ms"),
        ("tick lateness p99", *lateness, "", "reported"),
        ("relay departure error p99", "", "", _ms(relay.get("delay_error_p99_s")),
         f"doubtful above {1e3 * verdict.RELAY_ERROR_P99_LIMIT_S:g} ms"),
        (f"late packets (departed > {1e3 * ON_TIME_S:g} ms late)", "", "", late_txt,
         "reported (teleop demo replays them into the simulator)"),
    ]


def timing_markdown(run) -> str:
    """The "Timing health" section of a real-time run's report ('' for a simulator run)."""
    if run.kind not in ("processes", "recording"):
        return ""
    from netem.replay import ON_TIME_S

    late = late_packets(Path(run.path).parent, ON_TIME_S)
    lines = ["## Timing health", "", "| | master | slave | relay | verdict |", "|---|---:|---:|---:|---|"]
    for row in timing_rows(run.processes, run.role_series, run.period_s, late):
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"
