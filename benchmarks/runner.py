"""teleop bench: run benchmarks, print their figures and write them as JSON.

``teleop bench`` alone lists the benchmarks and runs nothing; ``teleop bench NAME...`` runs those;
``teleop bench --all`` runs every one except the soak (which is 10 minutes long: name it to run it).
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
import time
from pathlib import Path

HELP = "run benchmarks, print their figures and write them to a JSON file"
EXAMPLE = "teleop bench sim_speed --out bench.json"
LONG = ("soak",)  # only when named

BENCHMARKS = {
    "platform_floor": "benchmarks.platform_floor",
    "cpu": "benchmarks.cpu",
    "spin_choice": "benchmarks.spin_choice",
    "sim_speed": "benchmarks.sim_speed",
    "sim_speed_ab": "benchmarks.sim_speed_ab",
    "bilateral_figures": "benchmarks.bilateral_figures",
    "tracking_lag": "benchmarks.tracking_lag",
    "sweep_throughput": "benchmarks.sweep_throughput",
    "realtime_timing": "benchmarks.realtime_timing",
    "realtime_relay": "benchmarks.realtime_relay",
    "relay_accuracy": "benchmarks.relay_accuracy",
    "delay_kinds": "benchmarks.delay_kinds",
    "realtime_fidelity": "benchmarks.realtime_fidelity",
    "realtime_viz": "benchmarks.realtime_viz",
    "qos_latency": "benchmarks.qos_latency",
    "auth_cost": "benchmarks.auth_cost",
    "console_latency": "benchmarks.console_latency",
    "soak": "benchmarks.soak",
}


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("names", nargs="*", metavar="NAME", help=f"benchmarks to run, of {', '.join(BENCHMARKS)} "
                   "(none: list them)")
    p.add_argument("--all", action="store_true", help=f"run all except {', '.join(LONG)} (name those to run them)")
    p.add_argument("--out", type=Path, default=Path("bench-results.json"), help="JSON file to write")
    p.add_argument("--quick", action="store_true", help="fewer repetitions / shorter runs")


def _print(prefix: str, value) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _print(f"{prefix}.{k}" if prefix else k, v)
    elif isinstance(value, float):
        print(f"  {prefix:60s} {value:.6g}")
    else:
        print(f"  {prefix:60s} {value}")


def run(args: argparse.Namespace) -> int:
    if not args.names and not args.all:
        print("teleop bench: name the benchmarks to run (or --all for all but the soak):")
        for name, module in BENCHMARKS.items():
            print(f"  {name:18s} {importlib.import_module(module).DESCRIPTION}")
        return 0
    names = args.names or [n for n in BENCHMARKS if n not in LONG]
    print(f"teleop bench: running {', '.join(names)}", flush=True)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"teleop bench: unknown benchmark {unknown[0]!r} (known: {', '.join(BENCHMARKS)})", file=sys.stderr)
        return 2
    results = {"host": platform.node(), "python": platform.python_version(), "started_unix_s": time.time(),
               "benchmarks": {}}
    for name in names:
        mod = importlib.import_module(BENCHMARKS[name])
        print(f"{name}: {mod.DESCRIPTION}")
        fig = mod.run(quick=args.quick)
        results["benchmarks"][name] = fig
        _print("", fig)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0
