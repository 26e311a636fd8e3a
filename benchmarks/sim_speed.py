"""Lockstep simulator speed: wall time of a 10 s, 1 kHz scenario, and its real-time factor against the targets
(on one core of a quiet machine): 400x real time for every scripted built-in (0.025 s per 10 s scenario),
100x for every bilateral one, with the pure-Python build of the same source beside the scripted ones as the
baseline, in the same run.

The scripted-master scenarios (the reference path) run in fresh processes, the installed build and the
pure-Python one (``TELEOP_PURE_PYTHON=1``, common/build_info.py) in alternating rounds, so that the
machine's load falls on both alike; the summary is over them: the worst scenario's median. The wall time
is ``SimResult.wall_time_s``: the loop and the series it records (not the metrics after it). The bilateral
built-ins (master.kind = "device": a second motor, two observers and the estimator per tick) are
measured in this process, listed with ``bilateral`` set and summarised apart; their free-motion
calibration before the loop (common/lab/calibration.py, once per process, then cached) is reported as
calibration_s.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

DURATION_S = 10.0
TARGET_REALTIME_FACTOR = 400.0  # every scripted built-in (paper-*)
TARGET_BILATERAL_REALTIME_FACTOR = 100.0  # every bilateral built-in (bilateral-*)
NAME = "sim_speed"
DESCRIPTION = "lockstep simulator wall time per 10 s scenario at 1 kHz, real-time factor, and the pure-Python baseline"
ROOT = Path(__file__).resolve().parents[1]
_CODE = r'''
import json, sys
from common import build_info
from common.lab.lockstep import simulate
from common.params import apply_overrides
from common.scenarios import load_scenario
names, repeats, duration = json.loads(sys.argv[1])
out = {"build": build_info.describe()}
for name in names:
    s = apply_overrides(load_scenario(name), [f"run.duration_s={duration}"])
    out[name] = [simulate(s).wall_time_s for _ in range(repeats)]
print(json.dumps(out))
'''


def _round(names: list[str], repeats: int, pure: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "TELEOP_PURE_PYTHON"}
    if pure:
        env["TELEOP_PURE_PYTHON"] = "1"
    r = subprocess.run([sys.executable, "-c", _CODE, json.dumps([names, repeats, DURATION_S])], cwd=ROOT,
                       capture_output=True, text=True, check=True, env=env, timeout=1800)
    return json.loads(r.stdout)


def run(quick: bool = False) -> dict:
    from common import build_info
    from common.lab.calibration import calibration_cache_clear, device_force_model, slave_force_model
    from common.lab.lockstep import simulate
    from common.params import apply_overrides
    from common.scenarios import builtin_names, load_scenario

    scripted = [n for n in builtin_names() if not load_scenario(n).bilateral]
    rounds, repeats, pure_repeats = (2, 3, 1) if quick else (3, 5, 2)
    walls: dict[str, list[float]] = {n: [] for n in scripted}
    pure_walls: dict[str, list[float]] = {n: [] for n in scripted}
    build = pure_build = ""
    for _ in range(rounds):
        got = _round(scripted, repeats, pure=False)
        build = got.pop("build")
        for n, w in got.items():
            walls[n] += w
        got = _round(scripted, pure_repeats, pure=True)
        pure_build = got.pop("build")
        for n, w in got.items():
            pure_walls[n] += w
    out: dict = {}
    for n in scripted:
        med, pmed = statistics.median(walls[n]), statistics.median(pure_walls[n])
        out[n] = {"wall_time_s_best": min(walls[n]), "wall_time_s_median": med,
                  "realtime_factor_median": DURATION_S / med, "us_per_tick_median": med / (DURATION_S * 1e3) * 1e6,
                  "pure_python_wall_time_s_median": pmed, "speedup_over_pure_python": pmed / med,
                  "runs": len(walls[n]), "bilateral": False}
    for n in builtin_names():
        s = apply_overrides(load_scenario(n), [f"run.duration_s={DURATION_S}"])
        if not s.bilateral:
            continue
        calibration_cache_clear()
        t0 = time.perf_counter()
        slave_force_model(s), device_force_model(s)
        cal = time.perf_counter() - t0
        w = [simulate(s).wall_time_s for _ in range(2 if quick else 3)]
        out[n] = {"wall_time_s_best": min(w), "wall_time_s_median": statistics.median(w),
                  "realtime_factor_median": DURATION_S / statistics.median(w), "bilateral": True,
                  "calibration_s": cal}
    worst = max(out[n]["wall_time_s_median"] for n in scripted)
    pure_worst = max(out[n]["pure_python_wall_time_s_median"] for n in scripted)
    out["summary"] = {"build": build, "baseline_build": pure_build,
                      "worst_median_wall_time_s": worst, "worst_realtime_factor": DURATION_S / worst,
                      "target_realtime_factor": TARGET_REALTIME_FACTOR,
                      "meets_target": DURATION_S / worst >= TARGET_REALTIME_FACTOR,
                      "pure_python_worst_median_wall_time_s": pure_worst,
                      "pure_python_worst_realtime_factor": DURATION_S / pure_worst,
                      "in_process_build": build_info.describe()}
    bil = [v["wall_time_s_median"] for v in out.values() if v.get("bilateral")]
    if bil:
        out["summary_bilateral"] = {"worst_median_wall_time_s": max(bil),
                                    "worst_realtime_factor": DURATION_S / max(bil),
                                    "target_realtime_factor": TARGET_BILATERAL_REALTIME_FACTOR,
                                    "meets_target": DURATION_S / max(bil) >= TARGET_BILATERAL_REALTIME_FACTOR}
    return out
