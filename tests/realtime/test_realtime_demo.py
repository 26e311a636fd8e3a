"""Real processes over loopback: a short paper-contact-sine run through the relay.

The simulator's bounds (model-following 50 um, tracking 200 um) are performance targets, reported by
``teleop bench realtime_fidelity``. On a loaded machine a process is now and then held off for
several ms, its motor running on under the held current meanwhile, so this test checks bounds that
hold with a wide margin: 1 mm model-following and 1.5 mm tracking, still well below the 3.7 mm the
slave drifts without the SMC, so it fails if the model-following control does not work over the real
link. Up to ATTEMPTS runs, by the shared rule (tests/retry.py): the test passes at the first run within the
bounds, clean or doubtful (a run the verdict calls doubtful, for skipped ticks or a late relay, still shows the
control working when its errors stay within them: since the slave's SMC takes a gap's increment whole, missed
ticks cost little, docs/safety.md "Stalls are physical"); a run out of the bounds fails the test at once if its
verdict is clean (no process stalled more than 20 ms at once, at most 1 % of ticks skipped, the relay on time),
and is run again if it is doubtful (its maxima may be a stall's); every run doubtful fails, each one's warnings
listed.
"""

import json
from pathlib import Path

import pytest

from common.lab.commands.replay import replay
from common.lab.harness.demo_run import run_demo
from common.rtloop import relay_rt_priority, rt_priority_from_env
from common.timeseries import read_series
from retry import judge, retry_if_doubtful

pytestmark = pytest.mark.realtime

ATTEMPTS = 3


def _one_run(out):
    s = run_demo("paper-contact-sine", duration=5.0, out=out)
    assert "error" not in s, s
    said = (f"model-following max {s['model_following_error_max_m'] * 1e6:.0f} um, "
            f"tracking max {s['tracking_error_max_m'] * 1e6:.0f} um, slave ticks run {s['processes']['slave']['ticks']}, "
            f"relay forward received {s['relay']['forward']['received']}, done {s['exit_after_run_end_s']:.1f} s "
            f"after the run's end, warnings {s['warnings']}")
    print(said)
    # The machine's share, judged with the errors: a slave that ran most of its ticks (a late start or skipped
    # ticks, which the verdict names, leave fewer), and the demo done within 6 s of the run's end (it must
    # show 3 s; its simulator comparison runs in that time, slower on a loaded machine)
    judge(s["model_following_error_max_m"] < 1.0e-3 and s["tracking_error_max_m"] < 1.5e-3
          and s["processes"]["slave"]["ticks"] > 4500 and s["relay"]["forward"]["received"] > 4000
          and s["exit_after_run_end_s"] < 6.0, s["warnings"], said)
    return s


def test_demo_through_relay_works(tmp_path):
    s = retry_if_doubtful("demo through the relay", ATTEMPTS, lambda attempt: _one_run(tmp_path / str(attempt)))
    # the default: authenticated, every process a client of the demo's router (its ACL)
    assert s["authenticated"] and s["topology"] == "router"
    assert s["exit_codes"] == {"router": 0, "netem": 0, "slave": 0, "master": 0}
    # The master computes the ticks it missed (its models are functions of time); the slave does not (its
    # motor ran on under the held current meanwhile): its series has a row per tick it ran, the gaps counted.
    # The loop always runs the last tick, but a first wake-up more than a period late skips tick 0 and on
    # (common/rtloop.py): the metrics' span starts at the first tick run, the ticks before it are skipped too.
    for role in ("master", "slave"):
        assert s["processes"][role]["decode_dropped"] == 0
        assert s["processes"][role]["ticks"] + s["processes"][role]["skipped"] == 5000
    ticks, _md = read_series(Path(s["out"]) / "slave.parquet")
    first, last = int(ticks["tick"][0]), int(ticks["tick"][-1])
    assert last == 4999 and first + s["ticks"] + s["missing_ticks"] == 5000
    assert first + s["missing_ticks"] == s["processes"]["slave"]["skipped"]
    assert s["duration_s"] == pytest.approx((5000 - first) * 1e-3)
    assert s["ticks"] == s["processes"]["slave"]["ticks"] > 4500  # (judged in _one_run)
    assert s["relay"]["forward"]["received"] > 4000 and s["relay"]["forward"]["dropped"] == 0
    assert s["leftover_processes"] == 0
    # the relay's scheduler below the loops (common.rtloop.relay_rt_priority), where SCHED_FIFO was allowed
    relay = s["processes"]["netem"]
    if relay["sched_fifo"]:
        assert s["processes"]["master"]["sched_fifo"] and s["processes"]["slave"]["sched_fifo"]
        assert relay["rt_priority"] == relay_rt_priority(rt_priority_from_env()) == rt_priority_from_env() - 1
        assert s["processes"]["master"]["rt_priority"] == s["processes"]["slave"]["rt_priority"] == \
            rt_priority_from_env()
    assert s["exit_after_run_end_s"] < 6.0  # must-show is 3 s; wide margin against a loaded machine (judged too)
    assert s["model_following_error_max_m"] < 1.0e-3, s["model_following_error_max_m"]
    assert s["tracking_error_max_m"] < 1.5e-3, s["tracking_error_max_m"]
    assert s["contact_force_max_n"] > 10.0  # it really pushed into the wall
    # the summary kept in OUT/demo.json, the simulator's comparison with it
    kept = json.loads(Path(s["summary_file"]).read_text())
    assert kept["tracking_error_max_m"] == s["tracking_error_max_m"] and kept["out"] == s["out"]
    assert kept["vs_sim"]["tracking_error_max_m"] == pytest.approx(s["tracking_error_max_m"] / s["sim"]["tracking_error_max_m"])
    # teleop replay OUT: the simulator on the run again from the directory alone (its resolved scenario, its length,
    # its link, its stalls) gives the demo's own comparison to the bit (the simulator is deterministic)
    again, _scenario, _result = replay(Path(s["out"]))
    assert again["sim"] == s["sim"] and again["vs_sim"] == s["vs_sim"], (again["sim"], s["sim"])
    assert again["sim_link"] == s["sim_link"] and again["duration_s"] == 5.0
    assert again["run"]["tracking_error_max_m"] == s["tracking_error_max_m"]
    assert again["windows_s"]["run"] == [s["window_start_s"], s["window_end_s"]]
    assert set(again["run_warnings"]) <= set(s["warnings"]), (again["run_warnings"], s["warnings"])
    # and its --out keeps the scenario the simulator ran: the link as received, the run's stalls as faults
    from common.lab import cli

    assert cli.main(["replay", s["out"], "--out", str(tmp_path / "sim")]) == 0
    _series, md = read_series(tmp_path / "sim" / "series.parquet")
    stalls = [e for e in md["scenario"]["faults"]["events"] if e["kind"] in ("slave_stall", "master_stall")]
    assert len(stalls) == again["sim_stalls"]["events"], (stalls, again["sim_stalls"])
    assert md["scenario"] == _result.scenario.to_dict()
    assert md["scenario"]["delay"]["forward"]["segments"], md["scenario"]["delay"]["forward"]  # the received link
