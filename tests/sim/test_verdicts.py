"""Metrics of every kind of run (gaps, NaN, a late first command) and the verdicts on void or doubtful runs;
inputs that cannot be run are refused before anything is allocated."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

import numpy as np
import pytest

from common.lab import cli
from common.lab.lockstep import simulate
from common.lab.metrics import command_ticks, compute_metrics
from common.lab.verdict import (EXIT_VOID, WINDOW_TRANSIENT, assess, leading_late_ticks, longest_gap_ticks,
                                skipped_fraction, void_message)
from conftest import scenario

T = 1e-3


def _slave(n=5000, delay_ticks=100, start_tick=0, **cols):
    k = np.arange(start_tick, start_tick + n, dtype=float)
    t = k * T
    x = 0.004 * np.sin(2 * np.pi * 0.5 * t)
    df = np.where(k >= delay_ticks, delay_ticks * T, np.nan)
    s = {"tick": k, "time_s": t, "x_master_delayed": x, "x_slave": x + 1e-6, "x_virtual": x + 3e-6,
         "f_env": np.zeros(n), "delay_forward": df, "resting": np.zeros(n), "skipped": np.zeros(n)}
    s.update(cols)
    return s


def test_window_starts_one_second_after_the_first_command_and_ends_at_the_last():
    s = _slave(delay_ticks=400)
    s["resting"][4500:] = 1.0  # the master stopped: the slave rests, its errors are not the run's
    s["x_slave"][4600:] += 5e-3
    m = compute_metrics(s, 1.0, T)
    assert m.first_command_s == pytest.approx(0.4) and m.window_start_s == pytest.approx(1.4)
    assert m.window_end_s == pytest.approx(4.499)
    assert m.model_following_error_max_m == pytest.approx(2e-6) and m.tracking_error_max_m == pytest.approx(1e-6)
    assert m.ticks == 5000 and m.duration_s == pytest.approx(5.0) and m.missing_ticks == 0


def test_gaps_and_nan_are_safe_and_durations_come_from_the_tick_column():
    s = _slave()
    keep = np.ones(5000, bool)
    keep[2000:2100] = False  # a stalled slave did not compute these ticks
    s = {k: v[keep] for k, v in s.items()}
    s["x_slave"][100:110] = np.nan  # ticks the slave did not run (sim faults)
    s["x_slave"][3000] = 1.0  # not NaN: a real excursion counts
    m = compute_metrics(s, 1.0)  # T from the series, not from t[1] - t[0]
    assert m.ticks == 4900 and m.missing_ticks == 100 and m.duration_s == pytest.approx(5.0)
    assert m.tracking_error_max_m == pytest.approx(abs(1.0 - s["x_master_delayed"][3000]))
    assert np.isfinite(m.model_following_error_rms_m)


def test_command_ticks_from_cseq_or_delay_forward():
    s = _slave(delay_ticks=120)
    c = command_ticks(s, T)
    assert np.isnan(c[:120]).all() and (c[120:] == s["tick"][120:] - 120).all()
    s["cseq"] = np.where(s["tick"] >= 120, s["tick"] - 120, -1.0)
    s["cseq"][3000:3010] = s["cseq"][2999]  # a lost command bridged: cseq stands still
    np.testing.assert_array_equal(command_ticks(s, T)[3000:3010], np.full(10, s["cseq"][2999]))


def test_void_when_no_command_is_ever_played():
    s = _slave(delay_ticks=10**9)
    m = compute_metrics(s, 1.0, T)
    assert m.void and np.isnan(m.model_following_error_max_m) and np.isnan(m.contact_force_max_n)
    v = assess(m, None, {"master": {"commands_sent": 0}})
    assert v.void and "the master sent no command" in v.warnings[0]


def test_doubtful_rules():
    s = _slave(start_tick=0)
    s["skipped"][:300] = 1.0  # reached its loop 0.3 s after tick 0
    m = compute_metrics(s, 1.0, T)
    procs = {"slave": {"timing": {"ticks": 4700, "skipped": 300}},
             "master": {"timing": {"ticks": 5000, "skipped": 0}, "commands_sent": 5000},
             "netem": {"delay_error_p99_s": 2.5e-3, "forward": {"delivered": 2, "received": 5000}}}
    v = assess(m, None, procs, {"slave": s}, T)
    text = "\n".join(v.warnings)
    assert not v.void
    assert "slave skipped 6.00 %" in text and "master skipped" not in text
    assert "departure error p99 is 2.50 ms" in text
    assert "relay delivered 2 of the 5000 commands" in text
    assert "slave reached its loop 0.300 s after its tick 0" in text
    assert leading_late_ticks({"tick": np.arange(50, 60.0)}) == 50  # a gap before the first row counts too
    late = np.zeros(10)
    late[0] = 50.0  # the process says it missed 50 ticks before its first row
    assert leading_late_ticks({"tick": np.arange(50, 60.0), "skipped": late}) == 50  # it reached its loop at tick 50
    late[3] = 2.0  # a later gap (ticks 51, 52 missed before row 53) is a stall, not part of the late start
    assert leading_late_ticks({"tick": np.array([50.0, 53, 54, 55]), "skipped": late[[0, 3, 4, 5]]}) == 50
    flagged = np.zeros(10)
    flagged[:4] = 1.0  # a reference master computes every tick: its first 4 rows computed late
    assert leading_late_ticks({"tick": np.arange(10.0), "skipped": flagged}) == 4
    # rows a recorder did not see (it joined a running system): the first row counts no gap, no late start
    assert leading_late_ticks({"tick": np.arange(14150, 14160.0), "skipped": np.zeros(10)}) == 0


def _drop(s: dict, start: int, n: int, counted: bool) -> dict:
    """The series without the rows of ticks [start, start + n): not run (counted) or lost on the way."""
    keep = np.ones(s["tick"].size, dtype=bool)
    keep[start:start + n] = False
    out = {k: v[keep].copy() for k, v in s.items()}
    if counted:
        out["skipped"][start] = n
    return out


def test_a_stall_longer_than_20_ms_is_doubtful_and_lost_telemetry_is_not_a_stall():
    procs = {"slave": {"timing": {"ticks": 5000, "skipped": 0}}}

    def warnings(series):
        return "\n".join(assess(compute_metrics(series, 1.0, T), None, procs, {"slave": series}, T).warnings)

    stalled = _drop(_slave(), 3000, 35, counted=True)
    assert longest_gap_ticks(stalled) == 35
    assert "the slave was not run for 35 ms at once (limit 20 ms)" in warnings(stalled)
    assert "not run for" not in warnings(_drop(_slave(), 3000, 20, counted=True))  # at the limit
    lost = _drop(_slave(), 3000, 50, counted=False)  # a telemetry batch the recorder never got
    assert longest_gap_ticks(lost) == 0 and "not run for" not in warnings(lost)
    assert longest_gap_ticks({"tick": np.array([0.0, 1, 2, 40])}) == 37  # no skipped column: every gap counts


def test_skipped_fraction_without_summaries_counts_stalls_not_lost_telemetry():
    """A recorder's run has no process summaries: the fraction is then the rows' skipped counts, and a gap no row
    counts (telemetry the recorder lost) is not a skipped tick."""
    n = _slave()["tick"].size
    assert skipped_fraction(None, _slave()) == 0.0
    assert skipped_fraction(None, _drop(_slave(), 3000, 50, counted=False)) == 0.0
    assert skipped_fraction(None, _drop(_slave(), 3000, 50, counted=True)) == pytest.approx(50 / n)
    late = _slave()
    late["skipped"][:300] = 1.0  # a reference master's rows computed late: each one a skipped tick
    assert skipped_fraction(None, late) == pytest.approx(300 / (n + 1))
    assert skipped_fraction(None, {"tick": np.array([0.0, 1, 2, 40])}) == pytest.approx(37 / 41)  # no column
    summary = {"timing": {"ticks": 950, "skipped": 50}}
    assert skipped_fraction(summary, _drop(_slave(), 3000, 50, counted=False)) == 0.05  # the summary wins


def test_sim_warns_on_a_delay_as_long_as_the_run(capsys):
    """A void run exits 3 as ``teleop demo`` does (tests/realtime/test_realtime_reports.py), with the same line naming
    the cause."""
    assert cli.main(["sim", "paper-contact-sine", "--set", "delay.forward.base_s=1000", "--json"]) == EXIT_VOID == 3
    out = capsys.readouterr()
    assert ("teleop sim: void run, no metrics: delay.forward (1000 s) is at least as long as the run (10 s): no "
            "command can reach the slave (exit code 3)") in out.err
    doc = json.loads(out.out.replace("NaN", "null"))
    assert doc["void"] is True and doc["model_following_error_max_m"] is None
    assert any("delay.forward (1000 s) is at least as long as the run (10 s)" in w for w in doc["warnings"])
    assert "WARNING: void run" in out.err
    assert cli.main(["sim", "paper-contact-sine"]) == 0
    assert "VOID" not in capsys.readouterr().out


def test_builtin_scenarios_have_no_warnings():
    # As shipped (the aligned start, issue 23) none has a warning. Unaligned (start.aligned = false) the sines'
    # start-up, the slave yanked 5.5 mm onto the reference, is the one warning they have: the whole run's peak
    # speed above 1.5x the window's (0.060 against 0.038 m/s); the triangle starts on its reference: none.
    for name in ("paper-free-sine", "paper-contact-sine", "paper-contact-triangle", "paper-contact-sine-variable"):
        s = scenario(name)
        r = simulate(s)
        v = assess(r.metrics, s.to_dict(), period_s=s.run.period_s)
        assert v.warnings == (), (name, v.warnings)
        s = scenario(name, "start.aligned=false")
        r = simulate(s)
        v = assess(r.metrics, s.to_dict(), period_s=s.run.period_s)
        want = () if name == "paper-contact-triangle" else (WINDOW_TRANSIENT,)
        assert tuple(c for _w, c in v.causes) == want and len(v.warnings) == len(want), (name, v.warnings)
        assert all("whole run's peak slave speed" in w for w in v.warnings)


def _limited(argv, limit_bytes=1 << 30):
    """Run teleop with its address space capped: an attempt to allocate the run would fail with MemoryError."""
    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes * 4, limit_bytes * 4))

    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "common.lab.cli", *argv], capture_output=True, text=True, preexec_fn=cap,
                       timeout=120)
    return r, time.monotonic() - t0


def test_rate_1e7_is_refused_before_allocating():
    r, wall = _limited(["sim", "paper-contact-sine", "--set", "run.rate_hz=1e7"])
    assert r.returncode == 2, r.stderr
    assert "run.rate_hz: must be in (0, 100000] Hz" in r.stderr and "MemoryError" not in r.stderr
    assert wall < 30


def test_run_too_long_for_memory_is_refused_before_allocating():
    r, wall = _limited(["sim", "paper-contact-sine", "--set", "run.duration_s=1e6"])
    assert r.returncode == 2 and "more than the" in r.stderr and "half the machine's memory" in r.stderr, r.stderr
    assert wall < 30


def test_the_warnings_a_comparison_replays_are_told_apart():
    """Verdict.causes names the warnings of a measured cause (the real-time comparisons replay some in the
    simulator: the stalls, the relay's link), and no other; to_dict gives them by warning text."""
    from common.lab.verdict import LATE_START, RELAY_LATE, SKIPPED_TICKS, STALL

    s = _slave()
    keep = np.ones(5000, bool)
    keep[2000:2100] = False  # a 100 ms stall: 2 % of the ticks, 100 ms at once
    s = {k: v[keep] for k, v in s.items()}
    s["skipped"][2000] = 100.0
    late = _slave(start_tick=300)
    late["skipped"][0] = 300.0
    m = compute_metrics(s, 1.0, T)
    v = assess(m, None, {"netem": {"delay_error_p99_s": 2.5e-3}}, {"slave": s, "master": late}, T)
    causes = v.to_dict()["warning_causes"]
    assert set(causes) <= set(v.warnings)
    # the master's 300 ticks missed before its first row are skipped ticks too, as its summary would count them
    assert sorted(causes.values()) == sorted([f"slave.{SKIPPED_TICKS}", f"slave.{STALL}", f"master.{LATE_START}",
                                              f"master.{SKIPPED_TICKS}", RELAY_LATE]), causes
    by_cause = {c: w for w, c in causes.items()}
    assert "slave skipped 2.0" in by_cause[f"slave.{SKIPPED_TICKS}"]
    assert "not run for 100 ms" in by_cause[f"slave.{STALL}"]
    assert "master reached its loop" in by_cause[f"master.{LATE_START}"]
    assert "master skipped 5.66 %" in by_cause[f"master.{SKIPPED_TICKS}"]  # 300 of 300 + 5000
    assert "relay's departure error p99 is 2.50 ms" in by_cause[RELAY_LATE]


def test_a_force_trip_is_a_warning_with_time_value_limit_and_parameter(capsys):
    """Issue 26: a 12 kN/m wall at 4 mm latches a force trip at about 2.4 s of an 8 s run; the summary says
    so (the metrics window ends there) with the DOB's force, the limit and what to change."""
    args = ["sim", "paper-contact-sine", "--set", "environment.wall_position_m=0.004",
            "--set", "environment.stiffness_n_per_m=12000.0", "--set", "run.duration_s=4", "--json"]
    assert cli.main(args) == 0
    out = capsys.readouterr()
    doc = json.loads(out.out.replace("NaN", "null"))
    trips = [w for w in doc["warnings"] if "supervision tripped force" in w]
    assert len(trips) == 1, doc["warnings"]
    t = float(trips[0].split(" at ")[1].split(" s")[0])
    assert 2.0 < t < 2.8 and doc["window_end_s"] <= t
    assert "limit safety.force_limit_n = 50" in trips[0] and "Change safety.force_limit_n" in trips[0]
    value = float(trips[0].split("|DOB force estimate| ")[1].split(" N")[0])
    assert value > 50.0
    assert doc["warning_causes"][trips[0]] == "slave.trip.force"
    assert "WARNING: doubtful run: the slave's supervision tripped force" in out.err


def test_void_message_names_the_first_void_cause():
    ws = ["doubtful run: x", "void run: delay.forward (120 s) is at least as long as the run (8 s): no command "
          "can reach the slave", "void run: no command was ever in force at the slave"]
    assert void_message("teleop sim", ws) == ("teleop sim: void run, no metrics: delay.forward (120 s) is at least as "
                                              "long as the run (8 s): no command can reach the slave (exit code 3)")
    assert void_message("teleop compare", ws[2:], "direct").startswith("teleop compare: void run (direct), no "
                                                                       "metrics: no command was ever in force")


def test_implausible_values_are_warned_about_naming_the_limit(capsys):
    """Issue 26: a wall at 4 m (metres, far outside the 50 mm soft limits) and a 120 s delay (the relay caps
    delays at 10 s) load, and the summary says why they cannot mean what they say."""
    from netem.limits import MAX_DELAY_S

    from common.lab.plausibility import MAX_DELAY_S as PLAUSIBLE_DELAY_S
    assert PLAUSIBLE_DELAY_S == MAX_DELAY_S
    assert cli.main(["sim", "paper-contact-sine", "--set", "environment.wall_position_m=4", "--set",
                     "run.duration_s=2.5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.replace("NaN", "null"))
    assert doc["contact_force_max_n"] == 0.0
    assert any("environment.wall_position_m = 4 m is outside the slave's travel, safety.soft_min_m = -0.05 m .. "
               "safety.soft_max_m = 0.05 m: the slave can never reach the wall" in w for w in doc["warnings"])
    assert cli.main(["sim", "paper-contact-sine", "--set", "delay.forward.base_s=120", "--set",
                     "run.duration_s=8", "--json"]) == EXIT_VOID
    out = capsys.readouterr()
    doc = json.loads(out.out.replace("NaN", "null"))
    assert any("delay.forward.base_s asks for up to 120 s, above what the relay can apply (netem/limits.py "
               "MAX_DELAY_S = 10 s)" in w for w in doc["warnings"])
    assert "teleop sim: void run, no metrics: delay.forward (120 s) is at least as long as the run (8 s)" in out.err
    assert cli.main(["sim", "paper-contact-sine", "--set", "reference.offset_m=0.049", "--set",
                     "run.duration_s=1.5", "--json"]) in (0, EXIT_VOID)
    doc = json.loads(capsys.readouterr().out.replace("NaN", "null"))
    assert any("the reference spans 0.042 .. 0.056 m" in w for w in doc["warnings"]), doc["warnings"]
    # a wall inside the travel but beyond the reference's reach (3 mm -+ 7 mm: at most 10 mm): no contact, said so
    assert cli.main(["sim", "paper-contact-sine", "--set", "environment.wall_position_m=0.02", "--set",
                     "run.duration_s=2.5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.replace("NaN", "null"))
    assert doc["contact_force_max_n"] == 0.0
    assert any("environment.wall_position_m = 0.02 m is beyond the reference's reach (at most 0.01 m: "
               "reference.offset_m -+ sum(reference.amplitudes_m)): the slave never touches the wall" in w
               for w in doc["warnings"]), doc["warnings"]
    assert cli.main(["sim", "paper-contact-sine", "--set", "environment.wall_position_m=0.0095", "--set",
                     "run.duration_s=2.5", "--json"]) == 0  # within reach (the sum is an upper bound): no such warning
    assert not any("reach" in w for w in json.loads(capsys.readouterr().out.replace("NaN", "null"))["warnings"])


def test_a_wall_not_enabled_a_stage_far_from_its_model_and_a_lag_history_too_short_are_warned_about(capsys):
    """What a student's file gets wrong and the run does not show: a wall set without environment.enabled (free
    motion, 0 N, exit 0, no word before), a mass in grams (the trips that followed named the force limit), and
    cdob.lag_compensation under a round trip longer than its history (the same figures as without it)."""
    def warnings(*sets: str) -> list[str]:
        args = ["sim", "paper-free-sine", "--set", "run.duration_s=2.0", "--json"]
        for v in sets:
            args += ["--set", v]
        cli.main(args)
        return json.loads(capsys.readouterr().out.replace("NaN", "null"))["warnings"]

    got = warnings("environment.stiffness_n_per_m=20000.0", "environment.wall_position_m=0.004")
    assert any("[environment] sets environment.wall_position_m, environment.stiffness_n_per_m but is not enabled"
               in w for w in got), got
    got = warnings("plant.mass_kg=550")
    assert any("plant.mass_kg = 550 kg is 1.1e+03x nominal.mass_kg = 0.5 kg" in w for w in got), got
    got = warnings("cdob.lag_compensation=true", "delay.forward.base_s=1.5", "delay.backward.base_s=1.5")
    assert any("cdob.lag_compensation with a round trip of up to 3 s, longer than cdob.lag_history_s = 2 s" in w
               for w in got), got
    assert not any("implausible" in w for w in warnings("plant.mass_kg=0.8"))  # a stage unlike its model, 1.6x


def test_demo_refuses_a_delay_the_relay_cannot_apply_before_starting_anything(capsys):
    assert cli.main(["demo", "paper-contact-sine", "--set", "delay.forward.base_s=120", "--duration", "2",
                     "--viz", "none"]) == 2
    assert "delay.forward.base_s: must be between 0 and 10 s, got 120.0" in capsys.readouterr().err


def test_a_master_device_torque_off_is_a_warning_with_time_gap_limit_and_parameter(capsys):
    """Issue 26: a device master not run for 80 ms (its drive's setpoint watchdog is 50 ms) has its device's torque
    switched off; the summary says when, for how long the master was not run, the limit and what to change."""
    args = ["sim", "bilateral-contact-sine", "--set", "run.duration_s=4.5", "--set",
            'faults.events=[{kind="master_stall", start_s=3.0, duration_s=0.08}]', "--json"]
    assert cli.main(args) == 0
    doc = json.loads(capsys.readouterr().out.replace("NaN", "null"))
    (w,) = [w for w, c in doc["warning_causes"].items() if c == "master.torque_off.drive"]
    assert ("the master device's drive switched the torque off on its setpoint watchdog at 3.080 s: the master "
            "station was not run for 80 ms, limit drive.setpoint_watchdog_s = 0.05 s") in w, w
    assert "Change drive.setpoint_watchdog_s" in w
    # a stall within the watchdog switches nothing off: no such warning
    args[5] = 'faults.events=[{kind="master_stall", start_s=3.0, duration_s=0.03}]'
    assert cli.main(args) == 0
    doc = json.loads(capsys.readouterr().out.replace("NaN", "null"))
    assert "master.torque_off.drive" not in doc["warning_causes"].values(), doc["warnings"]


def test_the_rules_a_report_states_are_every_rule_of_the_verdict_with_its_threshold():
    """Issue 26 item 5: a report states the verdict's thresholds; each rule of the verdict is named, with its limit."""
    from common.lab import verdict as v
    from common.lab.metrics import TRANSIENT_RATIO
    from common.lab.verdict import rules_text

    text = rules_text()
    for phrase in (f"more than {100 * v.SKIPPED_LIMIT:g} % of its ticks", f"more than {1e3 * v.STALL_LIMIT_S:g} ms at once",
                   f"more than {v.LATE_START_LIMIT_S:g} s late", f"above {1e3 * v.RELAY_ERROR_P99_LIMIT_S:g} ms",
                   f"fewer than {100 * v.FEW_COMMANDS_FRACTION:g} % of the ticks", f"shorter than {v.SHORT_WINDOW_S:g} s",
                   f"above {TRANSIENT_RATIO:g} times the window's", "a backward delay at least as long as the run",
                   "fewer than half the commands", "a conflicting message", "torque off or rest of the slave's supervision",
                   "the master device's torque off", "an implausible scenario", "a forward delay at least as long as the run",
                   "no command played", "no metrics window"):
        assert phrase in text, phrase


def test_a_master_process_device_torque_off_is_timed_on_its_own_series():
    """A real-time master's summary (master.json: bilateral.device_faults and device_fault_ticks) and its series
    (tick, time_s on the run's axis): the warning's instant is the time_s of the row of the tick it was found at."""
    s = _slave()
    m = compute_metrics(s, 1.0, T)
    master = {"tick": np.arange(200.0, 5200.0), "time_s": np.arange(200.0, 5200.0) * T + 0.25}
    sc = scenario("bilateral-contact-sine").to_dict()
    procs = {"master": {"commands_sent": 5000, "bilateral": {"device_faults": 2,
                                                             "device_fault_ticks": [[3000, 61], [4000, 55]]}}}
    v = assess(m, sc, procs, {"slave": s, "master": master}, T)
    (w,) = [w for w, c in v.causes if c == "master.torque_off.drive"]
    assert ("switched the torque off on its setpoint watchdog 2 times, first found at 3.250 s: the master station was "
            "not run for 61 ms, limit drive.setpoint_watchdog_s = 0.05 s") in w, w
    procs["master"]["bilateral"] = {"device_faults": 0, "device_fault_ticks": []}
    assert "master.torque_off.drive" not in dict(assess(m, sc, procs, {"slave": s, "master": master}, T).causes).values()
