"""teleop report: figures (PNG) and a metrics table (Markdown, JSON) of a run of any kind.

RUN is a run directory, or a series file in one (common/lab/runs.py): ``teleop sim --out`` (series.parquet),
the ``--out`` of the real-time processes or of ``teleop demo`` (slave.parquet, master.parquet and their
JSON), or a ``teleop record`` directory (series.parquet, recording.json). The run is labelled from its
resolved scenario and the relay's profiles and live switches ("unknown" where the run does not say).
Writes into --out (default RUN/report, or RUN's directory/report), the figures as PNG (``--format pdf`` or
``svg`` for vector figures; the style is common/lab/teleop.mplstyle):

    positions.png  errors.png  control.png  delays.png   (see common/lab/report_figures.py; cf. paper Fig. 4, 7-10)
    force.png      a bilateral run's force feedback (common/lab/report_force.py): rendered vs true vs delayed
                   estimate, the estimates with their uncertainty; its metrics under "bilateral"
    report.md      run description, warnings (or "no warnings") with the verdict's rules, metrics table, a
                   real-time run's timing health (common/lab/report_timing.py), the raw and the played delay
                   and why they differ (common/lab/report_delay.py), and the figures
    report.json    the metrics recomputed from the series (the keys of ``teleop sim --json``), "warnings",
                   "void", "source", "figures"

and prints the Markdown (or, with --json, the JSON object). Warnings (common/lab/verdict.py) also go to
stderr; the exit code is 0 unless the run cannot be read (2). Without matplotlib (a lean host, no ``.[record]`` extra) it
writes the tables without the figures, and says so.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

HELP = "turn a run (sim, demo, processes' --out or teleop record) into PNG figures and a metrics table"
EXAMPLE = "teleop sim paper-contact-sine --out runs/sine && teleop report runs/sine --out runs/sine/report"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="RUN", type=Path,
                   help="run directory (series.parquet, slave.parquet or a teleop record directory) or a series file")
    p.add_argument("--out", type=Path, metavar="DIR", help="output directory (default: RUN/report)")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object instead of the table")
    p.add_argument("--format", choices=("png", "pdf", "svg"), default="png", help="figure file format (default png)")


def run(args: argparse.Namespace) -> int:
    from common.lab import report, report_delay, report_figures, report_force, report_plot, report_timing
    from common.lab.runs import load_run

    try:
        r = load_run(args.run)
    except (FileNotFoundError, ValueError) as e:
        print(f"teleop report: {e}", file=sys.stderr)
        return 2
    series, metadata, path = r.series, report.metadata_of(r), r.path
    missing = [c for c in ("time_s", "x_master_delayed", "x_slave", "x_virtual", "f_env") if c not in series]
    if missing:
        print(f"teleop report: {path}: missing columns {', '.join(missing)} (needed for the metrics)", file=sys.stderr)
        return 2
    out = args.out if args.out is not None else (path.parent / "report")
    info = report.run_info(metadata)
    metrics = report.run_metrics(series, metadata)
    verdict = r.verdict()
    shown = r.shown_delays()  # the delay columns as delays, where the two loops did not share a tick 0
    bilateral_run = report_force.has_force(series) and "k_estimate" in series  # master.kind = "device"
    bilateral = r.bilateral_metrics() if bilateral_run else None
    paths: dict = {}
    if importlib.util.find_spec("matplotlib") is None:  # a lean host: the tables without the figures
        print("teleop report: no matplotlib here (the .[record] extra): writing the tables without figures",
              file=sys.stderr)
        out.mkdir(parents=True, exist_ok=True)
    else:
        with report_plot.style():
            raw = report_delay.raw_delay_points(path.parent) if r.kind == "processes" else None
            figures = report_figures.report_figures(shown, metadata, raw)
            if bilateral_run:
                bseries = r.bilateral_series()  # master and slave at the same instant, as the demo's summary has them
                figures["force"] = report_force.force_figure(bseries, metadata)
            paths = report_plot.save_figures(figures, out, args.format)
    rel = {name: p.name for name, p in paths.items()}
    md = report.metrics_markdown(metrics, info, source=str(path), figures=rel, warnings=verdict.warnings)
    timing = report_timing.timing_markdown(r)  # a real-time run's (empty for a simulator run)
    w0, w1 = metrics.get("window_start_s", float("nan")), metrics.get("window_end_s", float("nan"))
    window = (w0, w1) if w0 == w0 and w1 == w1 else (float("-inf"), float("inf"))
    regulator = report_delay.regulator_markdown(shown, r.scenario, {"forward": info.delay_forward,
                                                                     "backward": info.delay_backward},
                                                window, path.parent if r.kind == "processes" else None)
    extra = ("\n" + timing if timing else "") + "\n" + regulator + ("\n" + report_force.bilateral_markdown(bilateral) if bilateral else "")
    (out / "report.md").write_text(md + extra)
    doc = {**metrics, **verdict.to_dict(), "kind": r.kind, "resolved_scenario": r.scenario,
           "profile_switches": r.switches, "source": str(path), "figures": {n: str(p) for n, p in paths.items()}}
    if bilateral:
        doc["bilateral"] = bilateral
    (out / "report.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
    for w in verdict.warnings:
        print(f"teleop report: WARNING: {w}", file=sys.stderr)
    if args.json:
        json.dump(doc, sys.stdout, default=float)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(report.metrics_markdown(metrics, info, source=str(path), warnings=verdict.warnings) + extra)
        print(f"\nwrote {', '.join(p.name for p in paths.values())}, report.md, report.json to {out}")
    return 0
