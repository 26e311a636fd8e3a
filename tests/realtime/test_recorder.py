"""teleop record: segment files (offline), read back with pyarrow and pandas, and a real run
recorded to the end (SIGTERM) and by a second recorder killed with SIGKILL mid-run."""

import json
import signal
import subprocess
import time

import numpy as np
import pytest

from common.codec import decode_telemetry, encode_telemetry
from common.lab.recorder import (VERSION_PACKAGES, Recorder, merge_recording, read_recording, recording_series,
                             run_metadata)


def _batch(role, n, row0, cols, rows=50):
    t = np.arange(row0, row0 + rows, dtype=float)
    special = {"tick": t, "time_s": t * 1e-3, "x_master": t, "delay_forward": np.full(rows, 0.05)}
    return decode_telemetry(encode_telemetry(role, n, row0, {c: special.get(c, np.full(rows, 1.0)) for c in cols}))


SLAVE = ("tick", "time_s", "x_master_delayed", "x_slave", "x_virtual", "f_env", "i_command", "lateness_s",
         "delay_forward")
MASTER = ("tick", "time_s", "x_master", "i_command", "delay_backward", "lateness_s")


def test_segments_metadata_merge_and_pandas(tmp_path):
    import pandas as pd
    import pyarrow.parquet as pq

    md = run_metadata("exp-r", {"name": "paper-contact-sine", "run": {"rate_hz": 1000}})
    rec = Recorder(tmp_path, md, segment_s=0.0)  # a segment per consume call
    for k in range(6):
        items = [(0.0, _batch("slave", k, 50 * k, SLAVE))]
        if k != 3:  # a master batch lost: its ticks are NaN in series.parquet
            items.append((0.0, _batch("master", k, 50 * k, MASTER)))
        rec.consume(items)
    (tmp_path / "segments" / "slave-00099.parquet.tmp").write_bytes(b"PAR1 half a file")  # killed mid-write
    rec.close()
    segs = sorted(p.name for p in (tmp_path / "segments").glob("*.parquet"))
    assert segs[:2] == ["master-00000.parquet", "master-00001.parquet"] and len(segs) == 11
    r = read_recording(tmp_path)
    assert r["slave"][0]["tick"].tolist() == list(range(300)) and r["master"][0]["tick"].size == 250
    meta = r["slave"][1]
    assert meta["experiment"] == "exp-r" and meta["scenario"]["name"] == "paper-contact-sine"
    assert set(meta["versions"]) == set(VERSION_PACKAGES) and meta["versions"]["pyarrow"]
    assert meta["hosts"]["recorder"] and meta["start_time_unix_s"] > 0
    s, md = recording_series(r)
    # the master's columns at the command tick the slave played (tick - delay_forward / T = tick - 50), not at the
    # slave's own tick; NaN where that master tick is not in the recording (before tick 0, the lost batch 150-199)
    assert md["alignment"] == "cseq"
    x = s["x_master"]
    assert np.isnan(x[:50]).all() and np.isnan(x[200:250]).all()
    assert x[50:200].tolist() == list(range(0, 150)) and x[250:].tolist() == list(range(200, 250))
    assert "master_i_command" in s and "master_lateness_s" in s
    df = pd.read_parquet(tmp_path / "series.parquet")
    assert len(df) == 300 and df["tick"].is_monotonic_increasing
    one = pq.read_table(tmp_path / "segments" / "slave-00000.parquet")
    assert json.loads(one.schema.metadata[b"teleop"])["role"] == "slave"
    assert json.loads((tmp_path / "recording.json").read_text())["closed_cleanly"] is True
    # teleop report reads the merged recording
    from common.lab.report import load_run

    series, metadata, _ = load_run(tmp_path)
    assert series["time_s"].size == 300 and metadata["scenario"]["name"] == "paper-contact-sine"


def test_unclosed_recorder_keeps_its_segments(tmp_path):
    rec = Recorder(tmp_path, run_metadata("exp-k"), segment_s=0.0)
    for k in range(4):
        rec.consume([(0.0, _batch("slave", k, 50 * k, SLAVE))])
    del rec  # "killed": never closed
    assert not (tmp_path / "series.parquet").exists()
    assert read_recording(tmp_path)["slave"][0]["tick"].size == 200
    assert merge_recording(tmp_path) == tmp_path / "series.parquet"


@pytest.mark.realtime
def test_recorder_sigterm_keeps_all_and_sigkill_all_but_last_second(tmp_path):
    import pandas as pd

    from common.lab.harness.processes import launch, stop_all, teleop_cmd

    dur = 4.0
    recs: dict[str, subprocess.Popen] = {}

    def start_recorders(experiment: str, hub: str) -> None:
        """The recorders must be subscribed before tick 0 (the router keeps no history): each says so on stderr
        once its subscribers are declared, waited for here, before launch fixes tick 0 (readiness, not a guess:
        on a loaded machine their start took more than 5 s)."""
        net = ["--experiment", experiment, "--mode", "client", "--connect", hub]
        for name in ("term", "kill"):
            recs[name] = subprocess.Popen(teleop_cmd("record", *net, "--scenario", "paper-contact-sine",
                                                     "--out", str(tmp_path / name), "--quiet"),
                                          stdout=subprocess.DEVNULL, stderr=open(tmp_path / f"{name}.log", "wb"))
        t_give_up = time.monotonic() + 120.0
        while late() and time.monotonic() < t_give_up:
            dead = [name for name, p in recs.items() if p.poll() is not None]
            assert not dead, f"recorders {dead} exited before they were ready: " + \
                "; ".join((tmp_path / f"{n}.log").read_text()[-500:] for n in dead)
            time.sleep(0.05)
        assert not late(), f"recorders {late()} not subscribed after 120 s"

    def late() -> list[str]:
        return [name for name in recs if "teleop record: experiment" not in (tmp_path / f"{name}.log").read_text()]

    try:
        run = launch("paper-contact-sine", [], tmp_path / "run", duration=dur, router=True,
                     viz=["--save", str(tmp_path / "run" / "demo.rrd")],  # viz up = router up
                     before_start=start_recorders)
    except BaseException:
        for p in recs.values():
            p.kill()
        raise
    t_kill = run["start_at"] + 2.5
    try:
        assert not late() and run["start_at"] > time.time(), "tick 0 fixed before the recorders were ready"
        time.sleep(max(0.0, t_kill - time.time()))
        recs["kill"].send_signal(signal.SIGKILL)
        ticks_at_kill = int((time.time() - run["start_at"]) * 1000)
        for role in ("slave", "master"):
            run["procs"][role].wait(dur + 20)
        time.sleep(0.3)
        recs["term"].send_signal(signal.SIGTERM)
        assert recs["term"].wait(10) == 0
        assert recs["kill"].wait(5) == -signal.SIGKILL
    finally:
        for p in recs.values():
            if p.poll() is None:
                p.kill()
        stop_all(run)
    from common.timeseries import read_series

    n = int(dur * 1000)
    full = read_recording(tmp_path / "term")
    # Every row published is recorded: the master computes every tick, the slave the ticks it ran (a stalled
    # slave does not compute the ticks it missed), exactly those of its own --out series.
    own = read_series(tmp_path / "run" / "slave.parquet")[0]["tick"]
    assert full["master"][0]["tick"].tolist() == list(range(n))
    assert full["slave"][0]["tick"].tolist() == own.tolist() and own.size > 0.9 * n

    relay_rows = read_series(tmp_path / "run" / "netem.parquet")[0]["arrival_s"].size  # the relay's own record
    assert relay_rows - 200 <= full["netem"][0]["arrival_s"].size <= relay_rows  # its last partial batch stays home
    df = pd.read_parquet(tmp_path / "term" / "series.parquet")
    assert len(df) == own.size and {"x_master", "x_slave", "delay_backward"} <= set(df.columns)
    md = full["slave"][1]
    assert md["scenario"]["name"] == "paper-contact-sine" and md["experiment"] == run["experiment"]
    killed = read_recording(tmp_path / "kill")
    for role in ("slave", "master"):
        t = killed[role][0]["tick"]
        assert t[0] == 0 and np.all(np.diff(t) >= 1), role
        if role == "master":
            assert np.all(np.diff(t) == 1)
        else:
            assert t.tolist() == own[:t.size].tolist()
        assert t[-1] >= ticks_at_kill - 1300, (role, t.size, ticks_at_kill)  # all but about the last second
    assert not (tmp_path / "kill" / "series.parquet").exists()
    out = subprocess.run(teleop_cmd("record", "--merge", str(tmp_path / "kill")), capture_output=True, text=True)
    assert out.returncode == 0 and len(pd.read_parquet(tmp_path / "kill" / "series.parquet")) == killed["slave"][0]["tick"].size


def test_keep_s_rotates_old_segments_and_the_merge_keeps_the_rest(tmp_path):
    rec = Recorder(tmp_path, run_metadata("exp-rot"), segment_s=0.0, keep_s=0.2)
    for k in range(3):
        rec.consume([(0.0, _batch("slave", k, 50 * k, SLAVE))])
    time.sleep(0.5)  # those three are now older than keep_s + segment_s
    for k in range(3, 5):
        rec.consume([(0.0, _batch("slave", k, 50 * k, SLAVE))])
    rec.close()
    segs = sorted(p.name for p in (tmp_path / "segments").glob("slave-*.parquet"))
    assert segs == ["slave-00003.parquet", "slave-00004.parquet"] and rec.deleted_segments == 3
    assert read_recording(tmp_path)["slave"][0]["tick"].tolist() == list(range(150, 250))
    info = json.loads((tmp_path / "recording.json").read_text())
    assert info["deleted_segments"] == 3 and info["keep_s"] == 0.2 and info["closed_cleanly"] is True


def test_relay_profile_switches_are_placed_on_the_slave_time_axis(tmp_path):
    from common.codec import decode_telemetry, encode_telemetry

    rec = Recorder(tmp_path, run_metadata("exp-sw"), segment_s=60.0)
    rec.consume([(100.05, _batch("slave", 0, 0, SLAVE))])  # ticks 0-49 (t 0-0.049 s) arrive at 100.05: tick 0 at 100.0
    relay = decode_telemetry(encode_telemetry("netem", 0, 0, {"direction": np.zeros(1), "arrival_s": np.array([5000.0]),
                                                               "intended_delay_s": np.array([0.1]),
                                                               "held_delay_s": np.array([0.1]),
                                                               "error_s": np.zeros(1)}))
    rec.consume([(100.2, relay)])  # departed at relay clock 5000.1, seen at 100.2: relay clock + offset -4899.9
    status = {"clock_s": 5003.0, "forward": {"profile": 0, "spec": "constant base_s=0.1 seed=1"},
              "backward": {"profile": 0, "spec": "constant base_s=0.1 seed=2"}}
    assert rec.note_relay_status(status) and not rec.note_relay_status(status)
    status["forward"] = {"profile": 1, "spec": "constant base_s=0.15 seed=1", "since_s": 2.0, "first_index": 900}
    assert rec.note_relay_status(status)  # applied at relay clock 5001.0, i.e. 1.1 s into the slave's run
    (sw,) = rec.profile_switches()
    assert sw["direction"] == "forward" and sw["profile"] == 1 and sw["t_s"] == pytest.approx(1.1)
    rec.close()
    info = json.loads((tmp_path / "recording.json").read_text())
    assert info["relay_profiles"]["forward"] == "constant base_s=0.1 seed=1" and len(info["profile_switches"]) == 1
    from common.lab.runs import load_run

    run = load_run(tmp_path)
    assert run.kind == "recording" and run.switches[0]["t_s"] == pytest.approx(1.1)
    assert run.relay_profiles["backward"] == "constant base_s=0.1 seed=2"
