"""Reports of real-time runs name what was run, and every kind of run gets the same metrics.

- a ``teleop demo --out`` run with a live ``teleop netem set``: ``teleop report OUT`` names the wall, the SMC
  form, the relay's actual profiles and the switch (with its instant, drawn on the figures);
- a ``teleop record`` of separately started processes (router, relay, slave, then the master seconds later,
  each with its own tick origin): its report names the same, and its metrics are within 25 % of the same
  scenario's ``teleop demo``;
- a void demo (the master never commands) exits non-zero with a message.

Marker ``realtime``; about 60 s. On a loaded machine a run can be doubtful (skipped ticks, a late relay); the
compared metrics are RMS values that missed ticks no longer move (docs/safety.md, "Stalls are physical"), so a
doubtful pair is compared too. By the shared rule (tests/retry.py), a pair outside 25 % is run again (up to
three pairs) if either run of it is doubtful, and fails the test at once if both are clean; a failure lists
every pair's verdicts.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from common.lab import cli
from common.lab.commands.demo import finish
from common.lab.harness.demo_run import run_demo
from common.lab.harness.processes import teleop_cmd
from common.lab.verdict import EXIT_VOID
from common.scenarios import load_scenario
from retry import judge, retry_if_doubtful
from common.timeseries import read_series

pytestmark = pytest.mark.realtime

SCENARIO = "paper-contact-sine-variable"  # uniform 100 ms +- 20 ms, 1 % loss each way
ATTEMPTS = 3
# What the kind of run could get wrong (the window, the master's alignment): the RMS errors against the virtual
# slave and against the master's reference, the contact, the window itself. The maxima are printed, not compared:
# a single event sets them, and a real-time slave that misses a few ticks in a row holds the drive's current
# over them (slave/node.py, docs/safety.md), which at speed costs tens of um once in the maxima and nothing
# measurable in the RMS values. Both runs' maxima are bounded as in tests/realtime/test_realtime_demo.py instead.
COMPARED = ("tracking_error_rms_m", "model_following_error_rms_m", "contact_force_max_n", "window_s")
PRINTED = ("model_following_error_max_m", "tracking_error_max_m")


def _report(run_dir: Path, tmp: Path, capsys) -> tuple[dict, str]:
    capsys.readouterr()
    assert cli.main(["report", str(run_dir), "--out", str(tmp), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.replace("NaN", "null"))
    return doc, (tmp / "report.md").read_text()


def _netem_set(hub: str, exp: str, spec: str) -> subprocess.CompletedProcess:
    return subprocess.run(teleop_cmd("netem", "set", "forward", spec, "--experiment", exp, "--connect", hub),
                          capture_output=True, text=True, timeout=30)


#: the run's length and when the live switch is asked for: ``teleop netem set`` is a Python process that lands
#: its switch a fraction of a second after it starts on a quiet machine and seconds after on a loaded one, so
#: the switch is asked for early in a run long enough to leave seconds of link after it
SWITCH_RUN_S, SWITCH_ASKED_S = 9.0, 1.5


def test_demo_report_names_wall_smc_profiles_and_the_live_switch(tmp_path, capsys):
    out = tmp_path / "demo"
    replies = {}

    def switch(launched):
        def later():
            time.sleep(max(0.0, launched["start_at"] + SWITCH_ASKED_S - time.time()))
            replies["asked"] = time.time() - launched["start_at"]
            replies["set"] = _netem_set(launched["hub"], launched["experiment"], "constant base=150ms")
            replies["at"] = time.time() - launched["start_at"]
        th = threading.Thread(target=later)
        th.start()
        replies["thread"] = th

    s = run_demo(SCENARIO, duration=SWITCH_RUN_S, out=out, during=switch)
    replies["thread"].join(30)
    assert replies["set"].returncode == 0, replies["set"].stderr
    assert "error" not in s and not s["void"], s.get("warnings")
    (sw,) = s["profile_switches"]
    assert sw["direction"] == "forward" and "base_s=0.15" in sw["spec"]
    # on the slave's time axis: after the command started and before it returned (to the clocks' few ms)
    assert replies["asked"] - 0.01 < sw["t_s"] < replies["at"] + 0.01, (sw, replies["asked"], replies["at"])
    # the simulator replays the link as the receivers had it, the switch included, when it happened
    # (netem.replay.received_link); the relay's record has the switch too (below)
    assert "replayed from their arrivals" in s["sim_link"], s["sim_link"]
    from netem.replay import replayed_link

    # A switch with less than a second of the run after it leaves nothing to compare: the check is void and
    # says so rather than measuring an empty sequence.
    assert sw["t_s"] < SWITCH_RUN_S - 1.0, (f"void for this check: the switch came {sw['t_s']:.2f} s into the "
                                            f"{SWITCH_RUN_S:g} s run (teleop netem set returned at "
                                            f"{replies['at']:.2f} s): no link after it to replay")
    fwd = replayed_link(out, load_scenario(SCENARIO).delay, 1e-3).delay.forward.segments
    # A segment's start_s counts from the master's first tick k_0 (its first packet); on the run's time axis
    # it begins at start_s + (k_0 + 1/2) T (netem.replay). The delays in force before and after the switch:
    # every segment that covers some of [0, t_s - 50 ms), and of (t_s + 50 ms, end], the one in force at
    # t_s + 50 ms included (an on-time relay applies the constant 150 ms as one segment from the switch on).
    k0 = int(read_series(out / "master.parquet")[0]["tick"][0])
    starts = [g.start_s + (k0 + 0.5) * 1e-3 for g in fwd]
    ends = starts[1:] + [float("inf")]
    before = [g.base_s for g, a in zip(fwd, starts) if a < sw["t_s"] - 0.05 and not g.loss]
    after = [g.base_s for g, b in zip(fwd, ends) if b > sw["t_s"] + 0.05 and not g.loss]
    assert before and after, (sw["t_s"], [(round(a, 3), g.base_s) for g, a in zip(fwd, starts)][-5:])
    # uniform 100 +- 20 ms through a FIFO (the floor stretches it: median about 113 ms), then constant 150 ms
    assert 0.1 <= np.median(before) <= 0.12 and min(after) >= 0.15 - 1e-9, (before[-3:], after[:3])
    # the demo's summary says which delays were played (the uniform 100 +- 20 ms, then 150 ms: up to about 150 ms)
    assert 0.1 <= s["played_delay"]["forward"]["p50_s"] <= s["played_delay"]["forward"]["max_s"] <= 0.2, s["played_delay"]
    doc, md = _report(out, tmp_path / "report", capsys)
    assert "SMC: on (equivalent form, inside dob)" in md
    assert "environment: kelvin-voigt wall at 6 mm" in md
    assert "delay forward: uniform 100 ms ± 20 ms, 1 % loss" in md
    assert "delay backward: uniform 100 ms ± 20 ms, 1 % loss" in md
    assert f"profile switch (teleop netem set) at {sw['t_s']:.3f} s: forward to constant 150 ms" in md
    # every real-time report: the timing health table, the warnings section with the rules, the regulator
    assert "## Timing health" in md and "| relay departure error p99 |" in md and "doubtful above 20 ms" in md
    assert "## Warnings" in md and "Rules: void: no command played" in md
    assert "| forward | p50 " in md and "(relay record)" in md and "Why they differ" in md
    assert doc["kind"] == "processes" and doc["resolved_scenario"]["name"] == SCENARIO
    from common.lab import report, report_figures, report_plot

    series, metadata, _ = report.load_run(out)
    fig = report_figures.positions_figure(series, metadata)
    assert report_plot.line_by_gid(fig, "switch:0").get_xdata()[0] == pytest.approx(sw["t_s"])
    assert "free motion" not in report_plot.caption(fig) and "wall at 6 mm" in report_plot.caption(fig)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _alive(role: str, exp: str, hub: str) -> None:
    r = subprocess.run(teleop_cmd("alive", role, "--experiment", exp, "--connect", hub, "--timeout", "15"),
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, (role, r.stdout, r.stderr)


def _recorded_separate_run(tmp: Path, duration_s: float) -> Path:
    """Router, relay, recorder and slave started one after the other, the master last with its own tick 0."""
    exp, hub = f"rec-{os.getpid()}-{time.monotonic_ns() % 10**6}", f"tcp/127.0.0.1:{_free_port()}"
    net = ["--experiment", exp, "--mode", "client", "--connect", hub]
    rec = tmp / "rec"
    procs: dict[str, subprocess.Popen] = {}
    logs = {}

    def start(role: str, argv: list[str]) -> None:
        logs[role] = open(tmp / f"{role}.log", "wb")
        procs[role] = subprocess.Popen(teleop_cmd(*argv), stdout=logs[role], stderr=subprocess.STDOUT,
                                       env=dict(os.environ, PYTHONUNBUFFERED="1"))

    try:
        start("router", ["router", "--experiment", exp, "--listen", hub])
        _alive("router", exp, hub)
        start("netem", ["netem", SCENARIO, *net])
        start("record", ["record", *net, "--scenario", SCENARIO, "--out", str(rec), "--quiet"])
        _alive("netem", exp, hub)
        start("slave", ["slave", SCENARIO, *net, "--forever"])
        _alive("slave", exp, hub)
        time.sleep(1.0)  # the slave's ticks run on alone: the two tick origins differ by seconds
        start("master", ["master", SCENARIO, *net, "--duration", repr(duration_s)])
        assert procs["master"].wait(duration_s + 60) == 0, (tmp / "master.log").read_text()
        time.sleep(0.5)
        for role in ("slave", "record", "netem", "router"):
            procs[role].send_signal(signal.SIGTERM)
            assert procs[role].wait(20) == 0, (role, (tmp / f"{role}.log").read_text())
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(5)
        for fh in logs.values():
            fh.close()
    return rec


def test_recorded_separate_processes_match_the_demo_and_are_labelled(tmp_path, capsys):
    """Up to ATTEMPTS pairs (recorded run, demo); passes at the first pair within 25 % on COMPARED. What the kind
    of run could get wrong (a window or a master misaligned by the separate tick origins) moves these metrics
    whatever the verdict, so a clean pair outside 25 % fails at once; a machine's stalls, which make a run
    doubtful, move them by a few % (a relay late by milliseconds, a long stall, by more), so a doubtful pair
    outside is run again. A clean run is also held to the wide bounds of tests/realtime/test_realtime_demo.py on its
    maxima."""
    duration = 8.0

    def one_pair(attempt):
        work = tmp_path / str(attempt)
        work.mkdir()
        rec = _recorded_separate_run(work, duration)
        doc, md = _report(rec, work / "report", capsys)
        assert doc["kind"] == "recording" and not doc["void"], doc["warnings"]
        assert "SMC: on (equivalent form, inside dob)" in md and "wall at 6 mm" in md
        assert "delay forward: uniform 100 ms ± 20 ms, 1 % loss" in md  # the relay's own profile, from its status
        info = json.loads((rec / "recording.json").read_text())
        assert info["relay_profiles"]["forward"].startswith("uniform")
        # the master started a second or more after the slave: its first command came late in the slave's time
        assert doc["first_command_s"] > 1.0, doc["first_command_s"]
        demo = run_demo(SCENARIO, duration=duration, out=work / "demo")
        assert not demo["void"], demo["warnings"]
        for d in (doc, demo):
            d["window_s"] = d["window_end_s"] - d["window_start_s"]
        ratios = {k: doc[k] / demo[k] for k in COMPARED}
        line = ", ".join(f"{k} {doc[k]:.3g} vs {demo[k]:.3g} ({r:.2f})" for k, r in ratios.items())
        line += "; not compared: " + ", ".join(f"{k} {doc[k]:.3g} vs {demo[k]:.3g}" for k in PRINTED)
        verdicts = "/".join("clean" if not d["warnings"] else "doubtful" for d in (doc, demo))
        print(f"attempt {attempt} ({verdicts}): recorded vs demo: {line}")
        for d in (doc, demo):
            if not d["warnings"]:  # the wide bounds of tests/realtime/test_realtime_demo.py
                assert d["model_following_error_max_m"] < 1e-3 and d["tracking_error_max_m"] < 1.5e-3, line
        judge(all(0.75 <= r <= 1.25 for r in ratios.values()), doc["warnings"] + demo["warnings"],
              f"recorded vs demo ({verdicts}) not within 25 %: {line}")

    retry_if_doubtful("recorded run against the demo", ATTEMPTS, one_pair)


def test_void_demo_exits_non_zero_with_a_message(tmp_path, capsys):
    # the master in another experiment: it never sees the slave and the relay, so it never commands
    s = run_demo("paper-contact-sine", duration=3.0, out=tmp_path / "void",
                 extra={"master": ["--experiment", f"nobody-{os.getpid()}"]}, compare_sim=False)
    assert s["void"] and s["in_force_ticks"] == 0
    capsys.readouterr()
    assert finish(s) == EXIT_VOID
    err = capsys.readouterr().err
    assert "void run: no command was ever in force at the slave" in err
    assert "teleop demo: void run, no metrics" in err


def test_void_demo_command_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "common.lab.cli", "demo", "paper-contact-sine", "--duration", "3",
                        "--set", "delay.forward.base_s=5", "--viz", "none", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == EXIT_VOID, r.stderr
    assert "delay.forward (5 s) is at least as long as the run (3 s)" in r.stderr
    assert json.loads(r.stdout.replace("NaN", "null"))["void"] is True
    # teleop sim on the same scenario exits as the demo does and names the cause in the same words (issue 26)
    sim = subprocess.run([sys.executable, "-m", "common.lab.cli", "sim", "paper-contact-sine", "--set",
                          "run.duration_s=3", "--set", "delay.forward.base_s=5", "--json"],
                         capture_output=True, text=True, timeout=120)
    assert sim.returncode == r.returncode == EXIT_VOID, sim.stderr

    def void_line(err: str, program: str) -> str:
        (line,) = [ln for ln in err.splitlines() if ln.startswith(f"{program}: void run, no metrics: ")]
        return line[len(program):]

    assert void_line(sim.stderr, "teleop sim") == void_line(r.stderr, "teleop demo"), (sim.stderr, r.stderr)
