"""One demo run: the processes started (common.lab.harness.processes), waited for and stopped, then its summary.

:func:`run_demo` refuses what the processes would refuse (a [faults] table, a delay the relay cannot apply)
before anything starts, launches the run, waits for master and slave to end, stops the rest and returns the
summary of :func:`summarize`: the control metrics and the verdict of ``teleop report OUT`` (the same
common.lab.runs.load_run, common.lab.metrics and common.lab.verdict: the keys of ``teleop sim --json``),
per-process loop timing, the relay's figures and live profile switches, the slave supervision's stops, and
(``compare_sim``) the lockstep simulator's metrics on the same run, with the ratios demo / simulator
(common.lab.sim_replay: the link as its receivers had it, the ticks the processes did not run as stalls).
``teleop demo`` (common/lab/commands/demo.py) prints it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common.lab.harness.processes import (BILATERAL_STARTUP_S, DEFAULT_SLAVE_PHASE_S, launch, leftover_processes,
                                          stop_all, stop_timeout_s)
from common.lab.sim_replay import METRIC_KEYS

SUMMARY_FILE = "demo.json"  # OUT/demo.json: the demo's summary, as `teleop demo --json` prints it


def _timing(summary: dict) -> dict:
    t = summary.get("timing", {})
    return {"lateness_p99_s": t.get("lateness_p99_s"), "lateness_max_s": t.get("lateness_max_s"),
            "overruns": t.get("overruns"), "skipped": t.get("skipped"), "ticks": t.get("ticks"),
            "cpu_percent": t.get("cpu_percent"), "compute_p99_s": t.get("compute_p99_s"),
            "drift_max_s": t.get("drift_max_s"), "drift_last_s": t.get("drift_last_s"),
            "on_slot_percent": t.get("on_slot_percent"), "skip_events": t.get("skip_events"),
            "longest_skip": t.get("longest_skip"), "sched_fifo": t.get("sched_fifo"),
            "rt_priority": t.get("rt_priority"), "cpu_latency_held": t.get("cpu_latency_held")}


def run_demo(scenario: str, overrides: list[str] | None = None, duration: float | None = None, router: bool = False,
             direct: bool = False, out: Path | None = None, startup_s: float = 2.5, experiment: str | None = None,
             no_smc: bool = False, extra: dict | None = None, compare_sim: bool = True,
             slave_phase_s: float = DEFAULT_SLAVE_PHASE_S, viz: str | None = None, announce: bool = False,
             during=None, open_mode: bool = False) -> dict:
    """``viz``: None = no teleop viz process; "spawn" | "web" = one that shows the run (and, with ``out``,
    saves OUT/demo.rrd); "none" = one that only saves OUT/demo.rrd (nothing without ``out``: a temp dir is
    removed at the end). ``announce``: print the relay's endpoint (for ``teleop netem set``) on stderr.
    ``during(launched)``: called once the processes are started (a test's live ``netem set``).
    ``open_mode``: see :func:`launch` (default: authenticated, through a router)."""
    from common.scenario_args import scenario_from_args

    overrides = list(overrides or [])
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="teleop-demo-")
        out = Path(tmp.name)
    s = scenario_from_args(argparse.Namespace(scenario=scenario, overrides=overrides, no_smc=no_smc))
    from common.params.faults import refuse_in_real_time

    refuse_in_real_time(s.faults, "demo")  # before anything is started
    from netem.limits import check_bounds

    for name, d in (("forward", s.delay.forward), ("backward", s.delay.backward)):  # what the relay would refuse
        check_bounds(d, f"delay.{name}")
    dur = duration if duration else s.run.duration_s
    viz_args = rrd = None
    if viz is not None and not (tmp is not None and viz == "none"):
        rrd = None if tmp is not None else out / "demo.rrd"
        viz_args = [*(["--save", str(rrd)] if rrd else []), *{"spawn": ["--spawn"], "web": ["--serve-web"], "none": []}[viz],
                    *(["--status", "--quiet"] if sys.stderr.isatty() else [])]
    # A bilateral run's master and slave calibrate their motors before their loops (common/lab/calibration.py:
    # a fraction of a second each, several times that on a loaded machine): they get that much more time.
    r = launch(scenario, overrides, out, duration, router, direct, startup_s, experiment, no_smc, extra,
               slave_phase_s=slave_phase_s, viz=viz_args, startup_extra_s=BILATERAL_STARTUP_S if s.bilateral else 0.0,
               open_mode=open_mode)
    if announce and not direct:
        time.sleep(max(0.0, r["start_at"] - time.time()))  # at tick 0 every process has had its start-up time
        print(f"teleop demo: experiment {r['experiment']}, relay reachable at {r['hub']}; change its profile live with\n"
              f"  teleop netem set forward 'uniform base=100ms spread=20ms' --experiment {r['experiment']} "
              f"--connect {r['hub']}{' --open' if open_mode else ''}", file=sys.stderr, flush=True)
    codes = {}
    try:
        if during is not None:
            during(r)
        deadline = r["start_at"] + dur + 30.0
        for role in ("slave", "master"):
            p = r["procs"][role]
            try:
                codes[role] = p.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                codes[role] = None
    finally:
        stop_all(r, stop_timeout_s(dur))
    for role, p in r["procs"].items():
        codes.setdefault(role, p.returncode)
    t_done = time.time()
    topology = "router" if r["router"] else ("direct" if direct else "peer")
    if r["router"] and direct:
        topology = "direct via router"
    summary = summarize(out, s, r["experiment"], codes, topology)
    summary["authenticated"] = not open_mode
    from common.exit_reasons import exit_reason

    # read before a temporary out directory (with the logs) goes; printed by finish()
    summary["exit_reasons"] = {role: why for role, code in codes.items()
                               if (why := exit_reason(role, code, out / f"{role}.log")) is not None}
    if s.bilateral and "error" not in summary:  # force feedback: master and slave recordings on one tick grid
        from common.lab.runs import load_run

        try:  # the same function on the same series as ``teleop report OUT`` (common/lab/runs.py)
            summary["feedback_mode"] = s.feedback.mode
            summary.update(load_run(out).bilateral_metrics())
        except Exception as e:
            summary["error"] = f"no bilateral metrics: {e}"
    if rrd is not None:
        summary["rrd"] = str(rrd)
    if viz_args is not None:
        try:
            summary["viz"] = json.loads((out / "viz.json").read_text())
        except (OSError, ValueError) as e:
            summary["viz"] = {"error": f"no viz summary: {e}"}
    summary["processes_stopped_after_run_end_s"] = t_done - (r["start_at"] + dur)
    summary["leftover_processes"] = len(leftover_processes(r["experiment"]))
    if compare_sim:
        from common.lab.sim_replay import compare_with_sim
        from common.params import apply_overrides

        compare_with_sim(out, apply_overrides(s, [f"run.duration_s={dur!r}"]) if duration else s, summary, direct)
    summary["out"] = None if tmp else str(out)
    if tmp is not None:
        tmp.cleanup()
    summary["exit_after_run_end_s"] = time.time() - (r["start_at"] + dur)  # all done but printing
    if tmp is None:  # what the demo prints, kept: the metrics, the simulator's and their ratios (vs_sim)
        summary["summary_file"] = str(out / SUMMARY_FILE)
        from common.safe_write import write_file  # atomic: a reader sees the old summary or the new one

        write_file(out / SUMMARY_FILE, (json.dumps(summary, indent=1, default=float) + "\n").encode(), 0o644)
    return summary


def summarize(out: Path, s, experiment: str, codes: dict, topology: str) -> dict:
    """The demo's summary of a finished run in ``out``: the metrics and verdict of common.lab.runs.load_run (the
    same as ``teleop report OUT``), the processes' timing and the relay's figures."""
    from common.build_info import provenance
    from common.lab.runs import load_run

    summary: dict = {"scenario": s.name, "experiment": experiment, "smc": s.smc.enabled, "topology": topology,
                     "exit_codes": codes, "resolved_scenario": s.to_dict(), "provenance": provenance()}
    procs: dict = {}
    try:
        run = load_run(out)
        procs = run.processes
        m = run.metrics()
        summary.update(m.to_dict())
        verdict = run.verdict(m)
        summary.update(verdict.to_dict())
        summary["profile_switches"] = run.switches
        if not m.void:  # the delays each receiver played, over the window (the report's "Delay regulator")
            from common.lab.report_delay import played_delays

            summary["played_delay"] = played_delays(run.series, (m.window_start_s, m.window_end_s))
        if run.relay_profiles:
            summary["relay_profiles"] = run.relay_profiles
    except Exception as e:  # a process failed: report it, do not hide it
        summary["error"] = f"no slave series: {e}"
        spooled = sorted(r.name for r in out.glob("*.rows"))  # a process that died left its rows spooled
        hint = (f"; {', '.join(spooled)} kept what the processes recorded: teleop recover {out}, then teleop report"
                if spooled else "")
        summary.update({"void": True, "warnings": [f"void run: no slave series ({e}){hint}"]})
        for k in METRIC_KEYS:
            summary.setdefault(k, float("nan"))
    bad = {role: c for role, c in codes.items() if c != 0}
    if bad:
        summary["warnings"] = list(summary.get("warnings", [])) + [f"doubtful run: exit codes {bad}"]
    summary["wall_time_s"] = procs.get("slave", {}).get("timing", {}).get("wall_s", float("nan"))
    summary["processes"] = {role: _timing(v) for role, v in procs.items() if role != "netem"}
    if "netem" in procs:
        n = procs["netem"]
        summary["processes"]["netem"] = {"cpu_percent": n.get("cpu_percent"), "sched_fifo": n.get("sched_fifo"),
                                         "rt_priority": n.get("rt_priority")}
        summary["relay_delay_error_p99_s"] = n.get("delay_error_p99_s")
        summary["relay"] = {d: {k: n[d].get(k) for k in ("received", "delivered", "dropped", "error_p99_s",
                                                         "held_delay_p50_s", "intended_delay_mean_s")}
                            for d in ("forward", "backward")}
    for role in ("master", "slave"):
        if role in procs:
            summary["processes"][role]["link"] = procs[role].get("link")
            summary["processes"][role]["decode_dropped"] = procs[role].get("decode", {}).get("dropped_total")
    if "slave" in procs:  # what the slave's supervision did: stops and their reasons, trips, stalls, the latch
        sv = procs["slave"].get("supervisor", {})
        c = sv.get("counters", {})
        summary["safety"] = {"rests": c.get("rests", {}), "trips": sv.get("trips", {}),
                             "torque_offs": c.get("torque_offs"), "drive_faults": c.get("drive_faults"),
                             "stalls": c.get("stalls"), "stalled_ticks": c.get("stalled_ticks"),
                             "longest_stall_ticks": c.get("longest_stall_ticks"), "hold_retreats": c.get("hold_retreats"),
                             "hold_retreat_max_m": c.get("hold_retreat_max_m"), "latch": sv.get("latch", {})}
    return summary
