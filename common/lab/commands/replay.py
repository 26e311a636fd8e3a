"""teleop replay: a real-time run run again in the lockstep simulator, as it went, and the two side by side.

RUN is the ``--out`` directory of the real-time processes on one host or of ``teleop demo``: slave.parquet, the
processes' JSON summaries (the resolved scenario, each loop's ticks), the receivers' arrival logs or the relay's
record, and for a run at the operator console the master's operator-trace.csv. The simulator runs the run's
scenario for as many ticks as the run had, on the link as its receivers had it, with the ticks the processes did
not run as stalls (common/lab/sim_replay.py) and, where the master kept it, the person's input sample by sample.
The simulator is deterministic, so what differs between the two is what it does not model: the operating
system's timing within a tick and a packet's way from the relay to its receiver within a tick.

Prints the run's metrics, the simulator's and their ratio run / simulator, the same figures as ``teleop demo``'s
"sim" and "vs_sim" for the run it made; --json prints one object ``{"run", "sim", "vs_sim", "sim_link",
"sim_stalls", "duration_s", "operator_samples", "windows_s", "run_warnings"}`` (the two metrics windows, the run's
verdict warnings: its rests, trips and timing, which the simulator may not share); --out DIR also writes the simulator's series
(DIR/series.parquet and DIR/metrics.json, for ``teleop report DIR``) with the scenario it ran: the run's, on
the link as received and with the run's stalls as faults, so that the report's delays and stalls are those. Exit code 2 when RUN is not such a
directory, holds no resolved scenario or its operator trace cannot be read.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

HELP = "run a real-time run's directory again in the simulator, as it went (its link, its stalls), side by side"
EXAMPLE = "teleop demo paper-contact-sine --out runs/demo && teleop replay runs/demo --out runs/demo/sim"

TRACE_FILE = "operator-trace.csv"  # the master's record of a person's input (master/process.py)


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="RUN", type=Path, help="the processes' --out directory (or teleop demo --out)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--out", type=Path, metavar="DIR", help="write the simulator's series and metrics here")


def _duration_s(run, period_s: float) -> float:
    """The run's length: the slave loop's ticks run and skipped (its summary), else its series' last tick + 1."""
    timing = (run.processes.get("slave") or {}).get("timing") or {}
    if timing.get("ticks") is not None and timing.get("skipped") is not None:
        return (int(timing["ticks"]) + int(timing["skipped"])) * period_s
    ticks = run.role_series.get("slave", {}).get("tick")
    if ticks is None or len(ticks) == 0:
        raise ValueError("no slave ticks to tell the run's length from")
    return (int(max(ticks)) + 1) * period_s


def replay(path: Path) -> tuple[dict, Any, Any]:
    """(the run in ``path`` beside the simulator's run of it: the keys the module's docstring lists; the scenario
    the simulator ran; its result)."""
    from common.lab.runs import load_run
    from common.lab.sim_replay import METRIC_KEYS, compare_with_sim
    from common.params import apply_overrides
    from common.params.scenario import from_dict

    run = load_run(path)
    if run.kind != "processes":
        raise ValueError(f"{path}: a {run.kind} run; replay takes the real-time processes' --out directory")
    if run.scenario is None:
        raise ValueError(f"{path}: no resolved scenario in the processes' summaries")
    d = run.path if run.path.is_dir() else run.path.parent
    scenario = from_dict(run.scenario)
    duration = _duration_s(run, scenario.run.period_s)
    scenario = apply_overrides(scenario, [f"run.duration_s={duration!r}"])
    m = run.metrics()
    summary: dict = {**m.to_dict(), "profile_switches": run.switches}
    if scenario.bilateral:
        summary.update(run.bilateral_metrics())
    samples = None
    if (d / TRACE_FILE).exists():
        from master.operator_trace import read_trace, samples_by_tick

        samples = samples_by_tick(read_trace(d / TRACE_FILE))
    result = compare_with_sim(d, scenario, summary, operator_samples=samples)
    recorded = {k: summary[k] for k in METRIC_KEYS if k in summary}
    if scenario.bilateral:
        recorded.update({k: summary[k] for k in summary["sim"] if k in summary and k not in recorded})
    sm = result.metrics
    return {"run": recorded, "sim": summary["sim"], "vs_sim": summary["vs_sim"], "sim_link": summary["sim_link"],
            "sim_stalls": summary["sim_stalls"], "duration_s": duration,
            "operator_samples": None if samples is None else sum(len(v) for v in samples.values()),
            "windows_s": {"run": [m.window_start_s, m.window_end_s], "sim": [sm.window_start_s, sm.window_end_s]},
            "run_warnings": list(run.verdict(m).warnings)}, scenario, result


def _cell(x) -> str:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    if isinstance(x, int):  # tick counts
        return str(x)
    return "nan" if math.isnan(x) else f"{x:.4g}"


def run(args: argparse.Namespace) -> int:
    try:
        r, scenario, result = replay(args.run)
    except (FileNotFoundError, ValueError, OSError) as e:
        print(f"teleop replay: {e}", file=sys.stderr)
        return 2
    if args.out:
        from common.lab.commands.sim import summary_of
        from common.timeseries import write_series

        ran = result.scenario  # what the simulator ran: the run's scenario on its link, with its stalls
        summary = summary_of(ran, result)
        write_series(args.out / "series.parquet", result.series, {"scenario": ran.to_dict(), "summary": summary})
        (args.out / "metrics.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
        r["series_path"] = str(args.out / "series.parquet")
    if args.json:
        json.dump(r, sys.stdout, default=float)
        sys.stdout.write("\n")
        return 0
    print(f"{args.run}: {scenario.name}, {r['duration_s']:.3f} s; the simulator on {r['sim_link']}; "
          f"{r['sim_stalls']['events']} stalls ({r['sim_stalls']['ticks']} ticks) put in"
          + (f"; {r['operator_samples']} operator samples" if r["operator_samples"] is not None else ""))
    print("| metric | run | simulator | run / simulator |\n|---|---|---|---|")
    for k, v in r["sim"].items():
        print(f"| {k} | {_cell(r['run'].get(k))} | {_cell(v)} | {_cell(r['vs_sim'].get(k, ''))} |")
    (a0, a1), (b0, b1) = r["windows_s"]["run"], r["windows_s"]["sim"]
    print(f"metrics window: run {a0:.3f}-{a1:.3f} s, simulator {b0:.3f}-{b1:.3f} s"
          + ("" if (a0, a1) == (b0, b1) else " (they differ: the maxima are over different spans)"))
    for w in r["run_warnings"]:  # why the run may differ from the simulator (its rests, trips, stalls, timing)
        print(f"run: {w}")
    return 0
