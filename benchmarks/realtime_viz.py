"""Loop timing of master and slave with ``teleop viz --save`` running, next to the same run without it.

One benchmark run = pairs of ``teleop demo paper-contact-sine`` runs (2 x 20 s; --quick: 1 x 10 s),
alternating without / with a viz process (``run_demo(viz=None)`` / ``run_demo(viz="none")``: it
saves the .rrd and shows nothing), so that a change in the machine's load hits both. Per variant:
master and slave lateness p99 (the worst of the runs), overruns and skipped ticks (summed), CPU;
with viz also its CPU share, the ticks it logged and the .rrd size.
"""

from __future__ import annotations

NAME = "realtime_viz"
DESCRIPTION = "master + slave + relay with and without teleop viz --save (2 x 20 s each, --quick: 10 s): loop timing"


def run(quick: bool = False) -> dict:
    import os
    import tempfile
    from pathlib import Path

    from common.lab.harness.demo_run import run_demo

    duration, pairs = (10.0, 1) if quick else (20.0, 2)
    runs: dict[str, list] = {"without_viz": [], "with_viz": []}
    with tempfile.TemporaryDirectory(prefix="teleop-bench-viz-") as tmp:
        for i in range(pairs):
            for variant in ("without_viz", "with_viz"):
                out = Path(tmp) / f"{variant}-{i}"
                s = run_demo("paper-contact-sine", duration=duration, out=out, compare_sim=False,
                             viz="none" if variant == "with_viz" else None)
                r = {"exit_codes": s["exit_codes"]}
                for role in ("master", "slave"):
                    t = s["processes"][role]
                    r[role] = {k: t[k] for k in ("lateness_p99_s", "overruns", "skipped", "ticks", "cpu_percent")}
                if variant == "with_viz":
                    v = s.get("viz", {})
                    r["viz"] = {"cpu_percent": v.get("cpu_percent"), "logged_rows": v.get("logged_rows"),
                                "rrd_bytes": os.path.getsize(s["rrd"]) if os.path.exists(s["rrd"]) else None}
                runs[variant].append(r)
    out = {"duration_s": duration, "runs_per_variant": pairs}
    for variant, rs in runs.items():
        v = {}
        for role in ("master", "slave"):
            v[role] = {"lateness_p99_s": max(r[role]["lateness_p99_s"] for r in rs),
                       "lateness_p99_s_runs": [r[role]["lateness_p99_s"] for r in rs],
                       "overruns": sum(r[role]["overruns"] for r in rs),
                       "skipped": sum(r[role]["skipped"] for r in rs),
                       "ticks": sum(r[role]["ticks"] for r in rs),
                       "cpu_percent": max(r[role]["cpu_percent"] for r in rs)}
        if variant == "with_viz":
            v["viz"] = {"cpu_percent": max((r["viz"]["cpu_percent"] or 0.0) for r in rs),
                        "logged_rows": [r["viz"]["logged_rows"] for r in rs],
                        "rrd_bytes": [r["viz"]["rrd_bytes"] for r in rs]}
        v["exit_codes_ok"] = all(all(c == 0 for c in r["exit_codes"].values()) for r in rs)
        out[variant] = v
    return out
