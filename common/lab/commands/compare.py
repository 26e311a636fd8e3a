"""teleop compare: a scenario with and without the model-following SMC, side by side.

Runs SCENARIO (after the --set overrides) twice in the lockstep simulator, once with
``smc.enabled = true`` (compensated) and once with ``smc.enabled = false`` (uncompensated, DOB and
CDOB only); everything else, seeds included, is identical. Prints a Markdown table of both metric
sets and their ratio uncompensated / compensated (or, with --json, one JSON object
``{"scenario", "compensated", "uncompensated", "ratio"}``, each metric set with the keys of
``teleop sim --json``). With --out DIR it also writes (the figures as PNG, or ``--format pdf|svg``)

    compare_errors.png     tracking and model-following errors, SMC on vs off (cf. paper Fig. 8/10)
    compare_positions.png  position responses of both runs (cf. paper Fig. 7/9 and Fig. 4)
    compare.md, compare.json
    compensated/series.parquet, uncompensated/series.parquet (+ metrics.json): ready for ``teleop report``

With --feedback (a bilateral scenario, master.kind = "device") it compares the force-feedback modes
instead: SCENARIO once per ``feedback.mode`` (none, direct, model; --modes to choose), the SMC as the
scenario has it, and prints the bilateral metrics side by side (common/lab/report_force.py); --json prints
``{"scenario", "modes": {mode: the keys of teleop sim --json}}``; --out writes compare_feedback.png,
compare_feedback.md, compare_feedback.json and <mode>/series.parquet (+ metrics.json) per mode.

Below each table, a note per column for a run that is void or doubtful (its warnings: a trip with its time,
value and limit); the exit code is 3 (common.lab.verdict.EXIT_VOID) when a run compared is void.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "run a scenario with and without the SMC and compare errors, figures and metrics"
EXAMPLE = ("teleop compare paper-contact-triangle --set delay.forward.base_s=0.2 --out runs/cmp-triangle\n"
           "  teleop compare bilateral-stiff-wall --feedback --out runs/cmp-feedback")


def configure(p: argparse.ArgumentParser) -> None:
    from common.scenarios import builtin_names

    p.add_argument("scenario", metavar="SCENARIO_OR_FILE",
                   help=f"built-in name ({', '.join(builtin_names())}), or a TOML or JSON file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override one parameter for both runs, value in TOML syntax (repeatable); "
                        "smc.enabled is set by the comparison itself")
    p.add_argument("--out", type=Path, metavar="DIR", help="write figures, tables and both series here")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--format", choices=("png", "pdf", "svg"), default="png",
                   help="figure file format with --out (default png)")
    p.add_argument("--feedback", action="store_true",
                   help="compare the force-feedback modes of a bilateral scenario instead of SMC on/off")
    p.add_argument("--modes", default="none,direct,model", metavar="LIST",
                   help="with --feedback: the modes to run, comma-separated (default none,direct,model)")


def run_feedback(args: argparse.Namespace) -> int:
    from common.lab import report, report_force, report_plot
    from common.scenario_args import scenario_from_args
    from common.lab.commands.sim import summary_of
    from common.lab.lockstep import simulate
    from common.params.schema import ScenarioError
    from common.params import apply_overrides

    base = scenario_from_args(args)
    if not base.bilateral:
        raise ScenarioError("teleop compare --feedback: the scenario needs master.kind = 'device' "
                            "(e.g. bilateral-contact-sine)")
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    runs, summaries, mds = {}, {}, {}
    for mode in modes:
        s = apply_overrides(base, [f"feedback.mode={mode}"])
        r = simulate(s)
        runs[mode] = r
        summaries[mode] = summary_of(s, r)
        mds[mode] = {"scenario": s.to_dict(), "summary": summaries[mode]}
    info = report.run_info(mds[modes[-1]])
    doc = {"scenario": base.name, "modes": summaries}
    rel = None
    if args.out:
        from common.timeseries import write_series

        out: Path = args.out
        for mode in modes:
            write_series(out / mode / "series.parquet", runs[mode].series, mds[mode])
            (out / mode / "metrics.json").write_text(json.dumps(summaries[mode], indent=2) + "\n")
        with report_plot.style():
            fig = report_force.compare_modes_figure({m: runs[m].series for m in modes}, mds[modes[-1]])
            paths = report_plot.save_figures({"compare_feedback": fig}, out, args.format)
        rel = {name: p.name for name, p in paths.items()}
        doc["figures"] = {n: str(p) for n, p in paths.items()}
        (out / "compare_feedback.md").write_text(report_force.compare_modes_markdown(summaries, info, figures=rel))
        (out / "compare_feedback.json").write_text(json.dumps(doc, indent=2) + "\n")
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(report_force.compare_modes_markdown(summaries, info))
        if args.out:
            print(f"\nwrote {', '.join(rel.values())}, compare_feedback.md, compare_feedback.json and the series "
                  f"to {args.out}")
    return void_exit({mode: summaries[mode] for mode in modes})


def run(args: argparse.Namespace) -> int:
    if args.feedback:
        return run_feedback(args)
    from common.lab import report, report_figures, report_plot
    from common.scenario_args import scenario_from_args
    from common.lab.commands.sim import summary_of as _summary
    from common.lab.lockstep import simulate
    from common.params import apply_overrides

    if any(o.split("=", 1)[0].strip() == "smc.enabled" for o in args.overrides):
        raise SystemExit("teleop compare: --set smc.enabled: the comparison runs the SMC on and off itself; leave it "
                         "out (to compare other settings, run `teleop sim` twice, or a sweep)")
    base = scenario_from_args(args)
    on = apply_overrides(base, ["smc.enabled=true"])
    off = apply_overrides(base, ["smc.enabled=false"])
    r_on, r_off = simulate(on), simulate(off)
    s_on, s_off = _summary(on, r_on), _summary(off, r_off)
    md_on = {"scenario": on.to_dict(), "summary": s_on}
    md_off = {"scenario": off.to_dict(), "summary": s_off}
    info = report.run_info(md_on)
    warnings = [f"compensated: {w}" for w in s_on["warnings"]] + [f"uncompensated: {w}" for w in s_off["warnings"]]
    doc = {"scenario": on.name, "compensated": s_on, "uncompensated": s_off, "ratio": report.ratio(s_off, s_on),
           "warnings": warnings}
    for w in warnings:
        print(f"teleop compare: WARNING: {w}", file=sys.stderr)

    rel = None
    if args.out:
        from common.timeseries import write_series

        out: Path = args.out
        for which, res, md in (("compensated", r_on, md_on), ("uncompensated", r_off, md_off)):
            write_series(out / which / "series.parquet", res.series, md)
            (out / which / "metrics.json").write_text(json.dumps(md["summary"], indent=2, default=float) + "\n")
        with report_plot.style():
            paths = report_plot.save_figures(report_figures.compare_figures(r_on.series, r_off.series, md_on), out,
                                             args.format)
        rel = {name: p.name for name, p in paths.items()}
        doc["figures"] = {n: str(p) for n, p in paths.items()}
        (out / "compare.md").write_text(report.compare_markdown(s_on, s_off, info, figures=rel))
        (out / "compare.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
    if args.json:
        json.dump(doc, sys.stdout, default=float)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(report.compare_markdown(s_on, s_off, info))
        if args.out:
            print(f"\nwrote {', '.join(rel.values())}, compare.md, compare.json and both series to {args.out}")
    return void_exit({"compensated": s_on, "uncompensated": s_off})


def void_exit(summaries: dict) -> int:
    """0, or 3 (common.lab.verdict.EXIT_VOID) when a run compared is void, with one line per void run naming it and
    its cause (as teleop sim and teleop demo); a void run's column is NaN, never a result."""
    from common.lab.verdict import EXIT_VOID, void_message

    void = [name for name, s in summaries.items() if s.get("void")]
    for name in void:
        print(void_message("teleop compare", summaries[name]["warnings"], name), file=sys.stderr)
    return EXIT_VOID if void else 0
