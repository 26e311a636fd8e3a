"""teleop demo against teleop sim: the real-time run's control metrics next to the simulator's.

Targets: paper-contact-sine meets model-following max <= 50 um and tracking max <= 200 um, and its
model-following and tracking errors are within 25 % of the simulator's; paper-contact-sine-variable
meets model-following max <= 100 um and tracking max <= 400 um; the demo exits within 3 s of the
run's end and leaves no process behind.
"""

from __future__ import annotations

NAME = "realtime_fidelity"
DESCRIPTION = "teleop demo vs teleop sim on paper-contact-sine(-variable): errors, ratios, exit time"

KEYS = ("model_following_error_max_m", "model_following_error_rms_m", "tracking_error_max_m", "tracking_error_rms_m")


def run(quick: bool = False) -> dict:
    from common.lab.harness.demo_run import run_demo

    out = {}
    bounds = {"paper-contact-sine": (50e-6, 200e-6), "paper-contact-sine-variable": (100e-6, 400e-6)}
    for name, (mf_bound, trk_bound) in bounds.items():
        s = run_demo(name, duration=None)
        r = {"demo": {k: s[k] for k in KEYS}, "sim": {k: s["sim"][k] for k in KEYS}, "ratio_demo_over_sim": s["vs_sim"],
             "exit_after_run_end_s": s["exit_after_run_end_s"], "leftover_processes": s["leftover_processes"],
             "exit_codes": s["exit_codes"],
             "slave_skipped_ticks": s["processes"]["slave"]["skipped"],
             "relay_delay_error_p99_s": s["relay_delay_error_p99_s"]}
        r["meets_bounds"] = s["model_following_error_max_m"] <= mf_bound and s["tracking_error_max_m"] <= trk_bound
        if name == "paper-contact-sine":
            r["within_25_percent_of_sim"] = {k: abs(v - 1.0) <= 0.25 for k, v in s["vs_sim"].items()}
        r["exits_within_3_s"] = s["exit_after_run_end_s"] <= 3.0 and s["leftover_processes"] == 0
        out[name] = r
    return out
