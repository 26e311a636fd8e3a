"""kill -9 of the relay, the slave and the master mid-run each leave a readable ``--out`` recording.

Every real-time process spools its rows to ``--out/<role>.rows`` as they come (common.transport.spool):
one ``os.write`` per telemetry batch (50 ms) for master and slave, per record flush (<= 0.5 s) for the
relay, so the kernel has them whatever happens to the process. ``teleop recover DIR`` turns the spools
into the usual ``<role>.parquet`` / ``netem-packets.csv``. Checked against real processes (teleop demo's
launcher): the recovered rows run up to within about a second of the kill, and are the rows the
processes had computed (ticks from 0, each a row or counted as skipped; the relay's records replay its
profile).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from common.lab.harness.processes import launch, stop_all, teleop_cmd
from common.timeseries import read_series
from common.transport.spool import read_rows, spool_path

pytestmark = pytest.mark.realtime

RUN_S = 3.0  # of slave ticks before the kill
LAST_S = 1.0  # "up to its last second or so"


def _spooled_rows(path) -> int:
    try:
        cols, _ = read_rows(path)
    except (OSError, ValueError):
        return 0
    return len(next(iter(cols.values()))) if cols else 0


def test_kill_9_leaves_readable_recordings(tmp_path):
    run = launch("paper-contact-sine", [], tmp_path, duration=60.0)
    procs = run["procs"]
    try:
        t_end = time.monotonic() + 40.0
        while _spooled_rows(spool_path(tmp_path, "slave")) < RUN_S * 1000:  # wait for readiness, not a fixed time
            assert time.monotonic() < t_end, "the slave spooled too few rows within 40 s"
            assert all(p.poll() is None for p in procs.values()), {r: p.poll() for r, p in procs.items()}
            time.sleep(0.05)
        t_kill_unix, t_kill_mono = time.time(), time.perf_counter()
        for role in ("netem", "slave", "master"):
            os.kill(procs[role].pid, signal.SIGKILL)
        for role in ("netem", "slave", "master"):
            procs[role].wait(10)
            assert procs[role].returncode == -signal.SIGKILL
    finally:
        stop_all(run)
    for role in ("master", "slave", "netem"):
        assert spool_path(tmp_path, role).exists() and not (tmp_path / f"{role}.parquet").exists(), role
    r = subprocess.run(teleop_cmd("recover", str(tmp_path)), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert set(json.loads(r.stdout)) == {"master", "slave", "netem"}
    for role in ("master", "slave"):
        series, meta = read_series(tmp_path / f"{role}.parquet")
        summary = json.loads((tmp_path / f"{role}.json").read_text())
        assert meta["summary"]["recovered"] is True and summary["recovered"] is True and summary["role"] == role
        ticks = series["tick"]
        # from 0, every tick a row or counted as not run in the next row's ``skipped`` (a stalled slave
        # does not compute the ticks it missed: docs/safety.md)
        gaps = np.diff(ticks)
        assert ticks.size > 1000 and ticks[0] == 0 and np.all(gaps >= 1), role
        gap = gaps > 1
        assert np.array_equal(series["skipped"][1:][gap], gaps[gap] - 1), (role, gaps[gap])
        # tick k is due at start_at + k T (the slave 0.5 ms later): the last one recorded is within LAST_S of the kill
        behind_s = (t_kill_unix - run["start_at"]) - float(series["time_s"][-1])
        print(f"\n{role}: {ticks.size} rows recovered, the last {behind_s:.3f} s before the kill")
        assert behind_s < LAST_S, (role, behind_s)
    from netem.records import read_records

    rec = read_records(tmp_path)
    assert rec["index"].size > 2000
    sent = ~np.isnan(rec["actual_departure_s"])
    last = float(np.nanmax(rec["actual_departure_s"]))
    print(f"netem: {rec['index'].size} records, the last departure {t_kill_mono - last:.3f} s before the kill")
    assert t_kill_mono - last < LAST_S
    assert np.all(rec["actual_departure_s"][sent] >= rec["intended_departure_s"][sent] - 1e-6)
    netem, _ = read_series(tmp_path / "netem.parquet")
    assert netem["arrival_s"].size == int(np.count_nonzero(sent | (rec["fate"] == "dropped")))
    assert json.loads((tmp_path / "netem.json").read_text())["recovered"] is True
