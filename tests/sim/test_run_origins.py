"""Processes started apart, each on its own tick 0 (a slave up 7.455 s before its master, as docs/deployment.md
starts them): a delay column is a tick number minus the other role's (delay_forward: the slave's tick minus the
command's master tick), so the report read 7555 ms forward and -7355 ms backward. The run's tick origins (the
summaries' tick-0 instants: CLOCK_MONOTONIC on one host, the wall clock across hosts) put them right."""

from __future__ import annotations

import json

import numpy as np

from common.lab.report_delay import regulator_markdown
from common.lab.runs import load_run, tick_origins_s
from common.timeseries import write_series

APART_S = 7.455


def _run_dir(d, slave_t0: dict, master_t0: dict):
    n = 3000
    k = np.arange(n, dtype=float) + 7455  # the slave's ticks while the master runs its 0 .. n
    write_series(d / "slave.parquet", {
        "tick": k, "time_s": k * 1e-3, "x_master_delayed": np.zeros(n), "x_slave": np.zeros(n),
        "x_virtual": np.zeros(n), "f_env": np.zeros(n), "delay_forward": np.full(n, APART_S + 0.100),
        "command_seq": np.arange(n, dtype=float) - 100, "resting": np.zeros(n)}, {"role": "slave"})
    mk = np.arange(n, dtype=float)
    write_series(d / "master.parquet", {"tick": mk, "time_s": mk * 1e-3, "x_master": np.zeros(n),
                                        "delay_backward": np.full(n, 0.100 - APART_S)}, {"role": "master"})
    (d / "slave.json").write_text(json.dumps(slave_t0))
    (d / "master.json").write_text(json.dumps(master_t0))
    return load_run(d)


def test_the_played_delays_of_processes_started_apart_are_delays(tmp_path):
    r = _run_dir(tmp_path, {"t0_monotonic_s": 50.0, "t0_unix_s": 1000.0},
                 {"t0_monotonic_s": 50.0 + APART_S, "t0_unix_s": 1000.0 + APART_S})
    assert r.origin_offset_ticks == -7455
    shown = r.shown_delays()
    assert np.allclose(shown["delay_forward"], 0.100) and np.allclose(np.nanmedian(shown["delay_backward"]), 0.100)
    md = regulator_markdown(shown, None, {}, (0.0, 10.0), None)
    assert "p50 100.0 ms" in md and "7555" not in md, md
    assert np.allclose(r.series["delay_forward"], APART_S + 0.100)  # the metrics' series keeps its tick numbers


def test_tick_origins_on_one_host_are_monotonic_and_across_hosts_the_wall_clocks():
    one = tick_origins_s({"t0_monotonic_s": 10.0005, "t0_unix_s": 1000.0005003}, {"t0_monotonic_s": 10.0, "t0_unix_s": 1000.0})
    assert one == 10.0005 - 10.0  # exact, not the wall clock's sampled difference
    two = tick_origins_s({"t0_monotonic_s": 900.0, "t0_unix_s": 1007.5}, {"t0_monotonic_s": 12.0, "t0_unix_s": 1000.0})
    assert two == 7.5  # the monotonic clocks of two hosts (booted apart) say nothing
    assert tick_origins_s({"t0_monotonic_s": 3.0}, {"t0_monotonic_s": 1.0}) == 2.0  # a run before the wall clock's
    assert tick_origins_s({}, {"t0_monotonic_s": 1.0}) is None
