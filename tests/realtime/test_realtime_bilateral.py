"""Issue 12 in real time: ``teleop demo bilateral-contact-sine`` (master hosting the device and the operator,
slave hosting the force observer and the estimator, the relay between them) against the simulator.

The must-show: the bilateral metrics of the run (common/lab/bilateral_metrics.py, on the master's and the
slave's recordings put on one tick grid) within 25 % of the simulator's on the same scenario and
duration, the simulator given the ticks the run's processes did not run (``teleop demo`` injects them as
slave_stall / master_stall faults: one missed slave tick moves the force-feedback error RMS from 0.112
to 0.139 N in the simulator) and the link as the receivers had it (netem.replay.received_link: each
packet at the tick it arrived, the relay's late departures and the way from the relay to the receiver
included; the relay's record alone misses the second, where a loaded machine holds packets for
milliseconds, a step of the regulated delay in contact that the simulator did not have). The position
errors' maxima are reported, not bound here: a hypervisor stall of a few ms moves a maximum
(tests/realtime/test_realtime_demo.py has their wide bounds).
"""

import json

import numpy as np
import pytest

from common.lab import cli
from common.lab.harness.demo_run import run_demo
from common.scenarios import load_scenario
from common.timeseries import read_series
from common.lab.verdict import RELAY_LATE, SKIPPED_TICKS, STALL, WINDOW_TRANSIENT
from retry import Doubtful, judge, retry_if_doubtful

pytestmark = pytest.mark.realtime

WITHIN = ("force_feedback_error_rms_n", "force_feedback_error_max_n", "environment_force_max_n",
          "stiffness_estimate_n_per_m", "damping_estimate_n_s_per_m", "wall_position_estimate_m",
          "master_penetration_max_m")


# Up to 5 runs (about 15 s each) for one comparable run. The comparison itself is unchanged: a run comparable or
# none, and none in 5 fails.
ATTEMPTS = 5


def _not_comparable(s: dict, out) -> str:
    """Why a run is not comparable with the simulator, or "": what the simulator was not given.

    It is given the ticks the slave and the device master did not run (stall faults) and the link as received
    (netem.replay.received_link). So the verdict's warnings on those (skipped ticks, a stall over 20 ms, a late
    relay) do not refuse a run, nor does a whole-run peak the window leaves out (the scenario's start-up, the
    simulator's too): on a loaded machine a lone Python 1 kHz loop, nothing of ours running, can skip
    more of its ticks in a busy spell than the verdict's 1 % (teleop bench platform_floor measures it). Every
    other warning does (a rest, a late start, a relay that lost commands), and so does a pause longer than a
    drive's 50 ms setpoint watchdog (a VM's hypervisor can stop it for longer), which switched that drive off and made a controlled stop. A run with missed ticks that is off
    by more than 25 % is retried as well (the test below): the simulator cannot place a stall within its
    tick."""
    master, slave = (json.loads((out / f"{r}.json").read_text()) for r in ("master", "slave"))
    replayed = bool(s.get("sim_link_replayed"))
    stalled = {"slave", "master"} if load_scenario(s["scenario"]).master.kind == "device" else {"slave"}
    given = {f"{role}.{cause}" for role in stalled for cause in (SKIPPED_TICKS, STALL)}
    if replayed:
        given.add(RELAY_LATE)
    given.add(WINDOW_TRANSIENT)  # the scenario's start-up (its unaligned start), which the simulator has as well
    causes = s.get("warning_causes", {})
    why = [w for w in s["warnings"] if causes.get(w) not in given]
    if not replayed or not s["sim_link_replayed"].get("received"):
        why.append(f"the simulator's link was not the run's as received: {s.get('sim_link')}")
    if slave["drive"]["setpoint_timeouts"]:
        why.append(f"slave drive watchdog tripped {slave['drive']['setpoint_timeouts']}x")
    if master["bilateral"]["device_setpoint_timeouts"]:
        why.append(f"master device watchdog tripped {master['bilateral']['device_setpoint_timeouts']}x")
    return "; ".join(why)


def _off_by_more_than_25_percent(s: dict) -> list[str]:
    return [f"{k} {s[k]:.4g} vs {s['sim'][k]:.4g}" for k in WITHIN if s[k] != pytest.approx(s["sim"][k], rel=0.25)]


def _unstable_by_the_link(s: dict) -> str:
    """Why an unstable run may be the machine's: the simulator given the same link and stalls is unstable too,
    while on the scenario's own link it is stable (tests/test_bilateral.py): then the link as received (a
    packet held for tens of ms while the device moves fast: the regulated delay jumps, the slave lags the
    command by more than the 1 mm bound) made it so; or "" (the run is unstable where the simulator is not)."""
    if s["stable"] is False and s["sim"]["stable"] is False:
        return "the simulator given this run's link and stalls is unstable as well (on the scenario's own link it is not)"
    return ""


def test_demo_bilateral_contact_sine_matches_the_simulator(tmp_path):
    """Retried (up to ATTEMPTS runs) for a run not comparable (above), for a run with missed ticks that is
    off by more than 25 % (the simulator is given the ticks the processes did not run, but not when within
    the tick: a real stall of a few ms at the device is not modelled), and for an unstable run whose
    simulator is unstable as well (above). A run without a missed tick must match, and be stable unless the
    simulator on its link is not."""
    def one_run(attempt):
        out = tmp_path / f"attempt{attempt}"
        s = run_demo("bilateral-contact-sine", duration=7.0, out=out)  # the window: 4.1-7 s, after the approach
        assert "error" not in s, s.get("error")
        why = _not_comparable(s, out)
        if not why and s["sim_stalls"]["events"] and _off_by_more_than_25_percent(s):
            why = (f"{s['sim_stalls']['ticks']} ticks not run, off by more than 25 %: "
                   + ", ".join(_off_by_more_than_25_percent(s)))
        said = (f"force-feedback RMS {s['force_feedback_error_rms_n']:.3f} N "
                f"(simulator with the same stalls and link {s['sim']['force_feedback_error_rms_n']:.3f} N), "
                f"stable {s['stable']} (simulator {s['sim']['stable']}), "
                f"model-following max {s['model_following_error_max_m'] * 1e6:.0f} um, late packets at the relay "
                f"{(s.get('sim_link_replayed') or {}).get('late_packets')}")
        if why:
            raise Doubtful(f"{said}; not compared: {why}")
        judge(s["stable"] is True and s["sim"]["stable"] is True, _unstable_by_the_link(s), said)
        print(f"attempt {attempt}: {said}; compared", s["sim_stalls"], s["sim_link"])
        return s, out

    s, out = retry_if_doubtful("bilateral demo against the simulator", ATTEMPTS, one_run)
    assert s["exit_codes"] == {"router": 0, "netem": 0, "slave": 0, "master": 0}  # authenticated: via a router
    assert s["leftover_processes"] == 0
    assert s["feedback_mode"] == "model" and s["processes"]["master"]["decode_dropped"] == 0
    sim = s["sim"]
    print({k: (s[k], sim[k]) for k in (*WITHIN, "estimate_converged_s", "model_following_error_max_m",
                                        "tracking_error_max_m", "stable")})
    assert not _off_by_more_than_25_percent(s), _off_by_more_than_25_percent(s)
    # converged during the warm-up (about 0.08 s after the first contact in both). The estimate changes only
    # every estimator.model_period_s (20 ms) on a grid whose phase to the first contact is arbitrary in real
    # time, and the 5 % crossing between two updates moves with the estimate's data: the settling instant is
    # known to about two updates. Stall-free real-time runs gave 0.052-0.093 s, the simulator 0.078 s.
    sc = load_scenario("bilateral-contact-sine")
    two_updates_s = 2 * sc.estimator.model_period_s
    assert s["estimate_converged_s"] == pytest.approx(sim["estimate_converged_s"], abs=two_updates_s)
    assert s["stable"] is True and sim["stable"] is True  # (judged in one_run)
    # the device master's ticks not run are counted by its next row (so the simulator is given them as stalls)
    mk = np.asarray(read_series(out / "master.parquet")[0]["tick"])
    msk = np.asarray(read_series(out / "master.parquet")[0]["skipped"])
    gaps = np.flatnonzero(np.diff(mk) > 1)
    assert np.array_equal(msk[gaps + 1], np.diff(mk)[gaps] - 1), "a device master's gap its next row does not count"
    assert s["sim_stalls"]["events"] >= gaps.size
    assert s["port_energy_min_j"] >= -1e-4
    # the supervision did not intervene (no rest, no trip) and the model went through the relay
    assert s["safety"]["rests"] == {} and s["safety"]["trips"] == {}
    master, slave = (json.loads((out / f"{r}.json").read_text()) for r in ("master", "slave"))
    sent = slave["bilateral"]["models_sent"]
    assert sent > 100 and master["bilateral"]["models"] >= 0.95 * sent
    assert master["supervisor"]["counters"]["models_refused"] == 0
    # teleop report on the recording gives the demo's force error (one function, one aligned series; issue 26)
    assert cli.main(["report", str(out), "--out", str(tmp_path / "report")]) == 0
    rep = json.loads((tmp_path / "report" / "report.json").read_text())["bilateral"]
    for key in ("force_feedback_error_rms_n", "force_feedback_error_max_n", "environment_force_max_n"):
        assert rep[key] == pytest.approx(s[key], rel=0.05), (key, rep[key], s[key])
