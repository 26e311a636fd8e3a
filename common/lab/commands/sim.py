"""teleop sim: run a scenario in lockstep (deterministic, faster than real time).

Prints the metrics (common/lab/metrics.py) and the verdict's warnings (common/lab/verdict.py: a void or
doubtful run, e.g. a delay at least as long as the run); ``--json`` prints one object with the
metrics, ``warnings``, ``void`` and ``resolved_scenario``. ``--out DIR`` writes series.parquet (the
resolved scenario and that summary in its metadata) and metrics.json (the summary). Exit code 0, or 3
(common.lab.verdict.EXIT_VOID) for a void run, as ``teleop demo``, with the same line naming its cause.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common.scenario_args import add_scenario_arguments, scenario_from_args
from common.lab.verdict import EXIT_VOID, void_message

HELP = "run a scenario in the deterministic lockstep simulator and print its metrics"
EXAMPLE = "teleop sim paper-contact-sine --set delay.forward.base_s=0.2 --out runs/ --json"


def configure(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--out", type=Path, metavar="DIR", help="write the time series (series.parquet) and metrics.json here")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet", help="time-series file format")
    p.add_argument("--json", action="store_true", help="print one JSON object with the metrics")
    p.add_argument("--operator-trace", type=Path, metavar="FILE",
                   help="a console run's operator-trace.csv: the master's target from a person's recorded input, "
                        "sample for sample at the ticks the real-time master took them (teleop console)")


def summary_of(scenario, result) -> dict:
    """The object ``teleop sim --json`` prints (and metrics.json holds)."""
    from common.build_info import provenance
    from common.lab.verdict import assess

    verdict = assess(result.metrics, scenario.to_dict(), {"slave": {"supervisor": result.slave},
                                                          "master": {"bilateral": result.master.get("bilateral")}},
                     {"slave": result.series}, scenario.run.period_s)
    out = {"scenario": scenario.name, "smc": scenario.smc.enabled, **result.metrics.to_dict(),
           "wall_time_s": result.wall_time_s, "link": result.link_stats, **verdict.to_dict(),
           "resolved_scenario": scenario.to_dict(), "provenance": provenance()}
    sv = result.slave  # what the slave's supervision did (docs/safety.md): stops, trips, the latch
    c = sv["counters"]
    out["safety"] = {"rests": c["rests"], "resumes": c["resumes"], "trips": sv["trips"],
                     "torque_offs": c["torque_offs"], "drive_faults": c["drive_faults"], "stalls": c["stalls"],
                     "hold_retreats": c["hold_retreats"], "hold_retreat_max_m": c["hold_retreat_max_m"],
                     "latch": {k: sv["latch"][k] for k in ("estop", "armed", "fault")}, "gate": sv["gate"],
                     "events": sv["events"]}
    if result.bilateral is not None:  # master.kind = "device": force feedback and the environment estimate
        out.update({"feedback_mode": scenario.feedback.mode, **result.bilateral.to_dict(),
                    "calibration": result.calibration})
    out["approach"] = result.approach
    warning = approach_warning(result.approach, result.metrics)
    if warning is not None:
        out["warnings"] = [*out["warnings"], warning]
    return out


def approach_warning(approach: dict | None, metrics) -> str | None:
    """A warning where the metrics window holds part of the exploratory approach (the window's figures are then
    not the task's alone), or the approach never ended."""
    if approach is None or metrics.void:
        return None
    if approach["ended_by"] is None:
        return (f"the exploratory approach ([operator] approach) never ended: the run is all approach, the window "
                f"from {metrics.window_start_s:.3f} s holds no task")
    if metrics.window_start_s < approach["task_from_s"]:
        return (f"the metrics window opens at {metrics.window_start_s:.3f} s, before the exploratory approach has "
                f"blended into the task ({approach['task_from_s']:.3f} s): raise run.metrics_start_s")
    return None


def approach_line(approach: dict) -> str:
    """The approach as ``teleop sim`` prints it."""
    if approach["ended_by"] is None:
        return f"  exploratory approach   from {approach['start_s']:.3f} s, never ended"
    return (f"  exploratory approach   {approach['start_s']:.3f} s to {approach['ended_s']:.3f} s ({approach['ended_by']}"
            f" with the intention at {approach['ended_at_m'] * 1e3:.3f} mm), the task alone from "
            f"{approach['task_from_s']:.3f} s")


def _um(x: float) -> str:
    return f"{x * 1e6:10.1f} µm"


def run(args: argparse.Namespace) -> int:
    from common.lab.lockstep import simulate
    from common.timeseries import write_series

    scenario = scenario_from_args(args)
    samples = None
    if args.operator_trace is not None:
        from master.operator_trace import read_trace, samples_by_tick

        try:
            samples = samples_by_tick(read_trace(args.operator_trace))
        except (OSError, ValueError) as e:
            print(f"teleop sim: --operator-trace: {e}", file=sys.stderr)
            return 2
    result = simulate(scenario, samples)
    summary = summary_of(scenario, result)
    if args.out:
        series_path = write_series(args.out / f"series.{args.format}", result.series,
                                   {"scenario": scenario.to_dict(), "summary": summary})
        (args.out / "metrics.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
        summary["series_path"] = str(series_path)
    for w in summary["warnings"]:
        print(f"teleop sim: WARNING: {w}", file=sys.stderr)
    if args.json:
        json.dump(summary, sys.stdout, default=float)
        sys.stdout.write("\n")
    else:
        m = result.metrics
        print(f"scenario {scenario.name}  smc={'on (' + scenario.smc.form + ')' if scenario.smc.enabled else 'off'}  "
              f"{m.ticks} ticks in {result.wall_time_s:.3f} s wall ({m.duration_s / result.wall_time_s:.0f}x real time)")
        if m.void:
            print("  VOID RUN: no metrics (see the warnings above)")
        else:
            print(f"  metrics window         {m.window_start_s:.3f} s to {m.window_end_s:.3f} s "
                  f"(first command played at {m.first_command_s:.3f} s)")
        if result.approach is not None:
            print(approach_line(result.approach))
        print(f"  model-following error  max {_um(m.model_following_error_max_m)}   "
              f"rms {_um(m.model_following_error_rms_m)}")
        print(f"  tracking error         max {_um(m.tracking_error_max_m)}   rms {_um(m.tracking_error_rms_m)}")
        print(f"  contact force          max {m.contact_force_max_n:10.2f} N")
        if not m.void:
            from common.lab.report_delay import played_delays, played_line

            played = played_line(played_delays(result.series, (m.window_start_s, m.window_end_s)),
                                 summary["resolved_scenario"])
            if played:
                print(played)
        sf = summary["safety"]
        if sf["rests"] or sf["trips"] or sf["stalls"] or sf["torque_offs"]:
            print(f"  slave supervision      rests {sf['rests'] or 'none'}, trips {sf['trips'] or 'none'}, "
                  f"torque offs {sf['torque_offs']}, stalls {sf['stalls']}, resumes {sf['resumes']}"
                  + (f"; latched: {sf['latch']['fault'] or 'e-stop'}" if sf['latch']['estop'] or sf['latch']['fault']
                     else ""))
        b = result.bilateral
        if b is not None:
            print(f"  feedback {scenario.feedback.mode:6s}        force error rms {b.force_feedback_error_rms_n:.3f} N, "
                  f"max {b.force_feedback_error_max_n:.3f} N (peak environment force {b.environment_force_max_n:.2f} N)  "
                  f"stable {b.stable}")
            print(f"  environment estimate   k {b.stiffness_estimate_n_per_m:.0f} N/m  c {b.damping_estimate_n_s_per_m:.1f} N s/m"
                  f"  wall {b.wall_position_estimate_m * 1e3:.4f} mm  converged after {b.estimate_converged_s:.3f} s")
            print(f"  master penetration     max {b.master_penetration_max_m * 1e3:10.3f} mm   "
                  f"port energy min {b.port_energy_min_j * 1e3:.3f} mJ   energy burst {b.energy_burst_j * 1e3:.4f} mJ")
        if args.out:
            print(f"  series: {summary['series_path']}")
    if summary["void"]:
        print(void_message("teleop sim", summary["warnings"]), file=sys.stderr)
        return EXIT_VOID
    return 0
