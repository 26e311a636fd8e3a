"""Real-time loop timing: master, slave and relay running together on this machine (60 s by default).

Targets: tick lateness p99 <= 200 us, overruns <= 0.1 % of ticks, no cumulative drift (tick N starts
at N T +- 1 ms), each process <= 50 % of one core.
"""

from __future__ import annotations

NAME = "realtime_timing"
DESCRIPTION = "master + slave + relay on loopback for 60 s (--quick: 15 s): lateness, overruns, drift, CPU"


def run(quick: bool = False) -> dict:
    from common.lab.harness.demo_run import run_demo

    duration = 15.0 if quick else 60.0
    s = run_demo("paper-contact-sine", duration=duration, compare_sim=False)
    out = {"duration_s": duration, "exit_codes": s["exit_codes"]}
    ok = {"lateness": True, "overruns": True, "drift": True, "cpu": True}
    for role in ("master", "slave"):
        t = s["processes"][role]
        ticks_total = t["ticks"] + t["skipped"]
        out[role] = {"lateness_p99_s": t["lateness_p99_s"], "lateness_max_s": t["lateness_max_s"],
                     "compute_p99_s": t["compute_p99_s"], "overruns": t["overruns"], "skipped": t["skipped"],
                     "skip_events": t["skip_events"], "longest_skip": t["longest_skip"],
                     "sched_fifo": t["sched_fifo"], "cpu_latency_held": t["cpu_latency_held"],
                     "overrun_percent": 100.0 * (t["overruns"] + t["skipped"]) / max(ticks_total, 1),
                     "drift_max_s": t["drift_max_s"], "drift_last_s": t["drift_last_s"],
                     "on_slot_percent": t["on_slot_percent"], "cpu_percent": t["cpu_percent"], "ticks": ticks_total}
        ok["lateness"] &= t["lateness_p99_s"] <= 200e-6
        ok["overruns"] &= out[role]["overrun_percent"] <= 0.1
        # Absolute deadlines: a tick's start is off its N T slot only by its own lateness (no
        # accumulation): every tick run must start within 1 ms of its slot, and the last one too.
        ok["drift"] &= t["drift_max_s"] <= 1e-3 and abs(t["drift_last_s"]) <= 1e-3
        ok["cpu"] &= t["cpu_percent"] <= 50.0
    out["netem"] = {"cpu_percent": s["processes"]["netem"]["cpu_percent"],
                    "delay_error_p99_s": s["relay_delay_error_p99_s"]}
    ok["cpu"] &= s["processes"]["netem"]["cpu_percent"] <= 50.0
    out["meets"] = ok
    return out
