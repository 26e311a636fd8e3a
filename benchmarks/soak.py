"""Soak: the demo (relay, slave, master) on paper-contact-sine-variable (variable delay and loss) for N
minutes (default 10; --quick 1), sampling each process's resident memory (VmRSS, /proc/PID/status)
every few seconds.

Reported per process: RSS after the warm-up (the first 20 % of the run, at least 15 s) and at the end,
the growth in between (target < 10 MB; the processes spool their ``--out`` recording to disk, so it
is not in memory) and its slope; the loop timing of master and slave against the runtime issue's
bounds; whether the slave's recording holds every tick (rows = ticks, ticks 0, 1, 2, ... without a
gap); the control metrics and the relay's loss counts.

    teleop bench soak --quick            # 1 minute
    python -m benchmarks.soak --minutes 10
"""

from __future__ import annotations

import json
import subprocess
import tempfile
import time
from pathlib import Path

NAME = "soak"
DESCRIPTION = "demo on paper-contact-sine-variable for 10 min (--quick: 1 min): RSS growth, timing, full recording"
SCENARIO = "paper-contact-sine-variable"
TARGET_GROWTH_MB = 10.0


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def run(quick: bool = False, minutes: float | None = None, sample_s: float | None = None,
        out: Path | None = None) -> dict:
    import numpy as np

    from common.lab.harness.processes import launch, stop_all, stop_timeout_s
    from common.lab.metrics import compute_metrics
    from common.timeseries import read_series

    minutes = minutes if minutes is not None else (1.0 if quick else 10.0)
    duration = 60.0 * minutes
    sample_s = sample_s or (2.0 if duration <= 120 else 5.0)
    warm_s = max(15.0, 0.2 * duration)
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="teleop-soak-")
        out = Path(tmp.name)
    r = launch(SCENARIO, [], out, duration=duration, startup_s=2.5)
    procs = r["procs"]
    samples: dict[str, list[tuple[float, int]]] = {role: [] for role in procs}
    t_start = r["start_at"]
    try:
        while True:
            now = time.time()
            for role, p in procs.items():
                kb = rss_kb(p.pid) if p.poll() is None else None
                if kb is not None:
                    samples[role].append((now - t_start, kb))
            if procs["slave"].poll() is not None and procs["master"].poll() is not None:
                break
            if now > t_start + duration + 30:
                break
            time.sleep(sample_s)
        for role in ("slave", "master"):
            try:
                procs[role].wait(max(0.1, t_start + duration + 30 - time.time()))
            except subprocess.TimeoutExpired:
                pass
    finally:
        stop_all(r, stop_timeout_s(duration))
    reports = {role: json.loads((out / f"{role}.json").read_text()) for role in ("slave", "master", "netem")
               if (out / f"{role}.json").exists()}
    series, _ = read_series(out / "slave.parquet")
    ticks = series["tick"]
    expected_ticks = int(round(duration / 1e-3))
    res: dict = {"scenario": SCENARIO, "duration_s": duration, "sample_s": sample_s, "warm_up_s": warm_s,
                 "exit_codes": {role: p.returncode for role, p in procs.items()}, "memory": {}}
    for role, sm in samples.items():
        if not sm:
            continue
        t = np.array([a for a, _ in sm])
        kb = np.array([b for _, b in sm], dtype=float)
        after = kb[t >= warm_s]
        if after.size < 2:
            continue
        t_after = t[t >= warm_s]
        growth_mb = (after[-1] - after[0]) / 1024.0
        slope = float(np.polyfit(t_after, after / 1024.0, 1)[0]) if after.size >= 3 else float("nan")
        res["memory"][role] = {"rss_after_warm_up_mb": after[0] / 1024.0, "rss_end_mb": after[-1] / 1024.0,
                               "rss_max_mb": kb.max() / 1024.0, "growth_mb": growth_mb,
                               "slope_mb_per_min": slope * 60.0, "samples": int(kb.size),
                               "meets": bool(growth_mb < TARGET_GROWTH_MB)}
    for role in ("master", "slave"):
        if role in reports:
            t = reports[role]["timing"]
            res[role] = {k: t.get(k) for k in ("ticks", "skipped", "skip_events", "longest_skip", "overruns",
                                               "lateness_p99_s", "lateness_max_s", "cpu_percent", "drift_max_s")}
            res[role]["overrun_percent"] = 100.0 * (t["overruns"] + t["skipped"]) / max(t["ticks"] + t["skipped"], 1)
            res[role]["link"] = reports[role].get("link")
            res[role]["input_rejected"] = reports[role].get("input", {}).get("rejected_total")
    d = np.diff(ticks)
    res["recording"] = {"rows": int(ticks.size), "expected_ticks": expected_ticks,
                        "every_tick": bool(ticks.size == expected_ticks and ticks[0] == 0 and np.all(d == 1)),
                        "skipped_rows": int(np.sum(series["skipped"] > 0.5)),
                        "resting_rows": int(np.sum(series["resting"] > 0.5))}
    m = compute_metrics(series, 1.0)
    res["metrics"] = {"model_following_error_max_m": m.model_following_error_max_m,
                      "model_following_error_rms_m": m.model_following_error_rms_m,
                      "tracking_error_max_m": m.tracking_error_max_m, "tracking_error_rms_m": m.tracking_error_rms_m}
    if "netem" in reports:
        n = reports["netem"]
        res["relay"] = {d_: {k: n[d_].get(k) for k in ("received", "delivered", "dropped")}
                        for d_ in ("forward", "backward")}
    timed = [res[r] for r in ("master", "slave") if r in res]
    res["meets"] = {"memory": bool(all(v["meets"] for v in res["memory"].values())),
                    "lateness_p99_200us": bool(timed and all(t["lateness_p99_s"] <= 200e-6 for t in timed)),
                    "overruns_0_1_percent": bool(timed and all(t["overrun_percent"] <= 0.1 for t in timed)),
                    "every_tick_recorded": bool(res["recording"]["every_tick"])}
    if tmp is not None:
        tmp.cleanup()
    return res


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=DESCRIPTION)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true", help="1 minute")
    ap.add_argument("--out", type=Path, help="keep the processes' series and reports here")
    a = ap.parse_args()
    print(json.dumps(run(quick=a.quick, minutes=1.0 if a.quick else a.minutes, out=a.out), indent=2, default=float))
