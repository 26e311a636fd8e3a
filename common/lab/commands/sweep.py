"""teleop sweep: parameter studies with the lockstep simulator (a local process pool or a Dask cluster).

    teleop sweep FILE_OR_STUDY [--jobs N | --scheduler tcp://HOST:PORT] [--out DIR] [--resume]
                 [--keep-series all|N|KEY=VALUE[,...]] [--dry-run]
    teleop sweep --list                 the built-in studies
    teleop sweep --show STUDY           print a built-in study's TOML (to copy and edit)
    teleop sweep plot DIR [--metric KEY] [--x KEY] [--y KEY] [--out FIGDIR] [--format png|pdf|svg]

The file is checked whole before anything runs (a misspelled key, an empty axis, an invalid point
are refused, naming it); the number of runs and an estimated time are printed first; DIR
(default sweeps/<name>) gets results.parquet, sweep.json and series/ (see docs/sweeps.md).
Exit code: 0 when every run has its row (ok or error), 3 when a run is void (status "void", as
``teleop sim`` and ``demo`` exit for a void run, with the same line naming its cause), 1 when runs were
lost (a worker died; run again with --resume), 2 for a refused file or option, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "run a parameter study (sweep file or built-in study) on a process pool or a Dask cluster; plot it"
EXAMPLE = ("teleop sweep paper-delay-stiffness --out sweeps/pds && teleop sweep plot sweeps/pds\n"
           "  teleop sweep --list")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("target", nargs="?", metavar="FILE|STUDY|plot",
                   help="a sweep TOML file or a built-in study name; or 'plot' followed by a sweep directory")
    p.add_argument("plot_dir", nargs="?", metavar="DIR", type=Path, help="(plot) the sweep directory to draw")
    p.add_argument("--list", action="store_true", help="list the built-in studies")
    p.add_argument("--show", metavar="STUDY", help="print a built-in study's TOML")
    p.add_argument("--jobs", "-j", type=int, metavar="N", help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler (tcp://HOST:PORT; "
                   "needs pip install 'teleop-mfc[cluster]')")
    p.add_argument("--out", type=Path, metavar="DIR", help="sweep directory (default sweeps/<name>); "
                   "for plot: the figure directory (default DIR/plots)")
    p.add_argument("--resume", action="store_true", help="finish a sweep in --out: skip the runs already in its table")
    p.add_argument("--keep-series", action="append", default=[], metavar="SELECTOR",
                   help="keep the time series of: all, the first N runs, or runs with KEY=VALUE[,KEY=VALUE] (repeatable)")
    p.add_argument("--dry-run", action="store_true", help="check the file, print the runs and the estimate, run nothing")
    p.add_argument("--metric", default="model_following_error_max_m", help="(plot) the metric to draw")
    p.add_argument("--where", action="append", default=[], metavar="KEY=VALUE",
                   help="(plot) only the rows with this value of a table column (repeatable), e.g. feedback.mode=model")
    p.add_argument("--x", metavar="KEY", help="(plot) x axis key (default: the first swept key)")
    p.add_argument("--y", metavar="KEY", help="(plot) heat-map y axis key (default: the second swept key)")
    p.add_argument("--format", choices=("png", "pdf", "svg"), default="png", help="(plot) figure file format")


def _list() -> int:
    from common.lab.sweep.expand import grid
    from common.lab.sweep.load import load_sweep
    from common.lab.sweep.studies import study_names

    for name in study_names():
        spec = load_sweep(name)
        print(f"{name:24s} {len(grid(spec)):5d} runs  {spec.description}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from common.lab.sweep import plot

    if args.plot_dir is None:
        print("teleop sweep plot: give the sweep directory (teleop sweep plot DIR)", file=sys.stderr)
        return 2
    paths = plot.plot_sweep(args.plot_dir, args.out, metric=args.metric, x=args.x, y=args.y, fmt=args.format,
                            where=args.where)
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.list:
        return _list()
    if args.show:
        from common.lab.sweep.studies import study_path

        sys.stdout.write(study_path(args.show).read_text())
        return 0
    if args.target is None:
        print("teleop sweep: give a sweep file or a built-in study (teleop sweep --list)", file=sys.stderr)
        return 2
    if args.target == "plot" and not Path("plot").exists():
        return _plot(args)
    if args.plot_dir is not None:
        print(f"teleop sweep: unexpected argument {args.plot_dir} (only 'plot' takes a directory)", file=sys.stderr)
        return 2
    if args.jobs is not None and args.scheduler:
        print("teleop sweep: --jobs is for the local pool; with --scheduler the cluster's workers run", file=sys.stderr)
        return 2

    from common.lab.sweep.expand import expand
    from common.lab.sweep.keep import parse_keep
    from common.lab.sweep.runner import calibrate, header, run_sweep
    from common.lab.sweep.load import load_sweep

    spec = load_sweep(args.target)
    keep = parse_keep(args.keep_series)
    plan = expand(spec)
    out_dir = args.out or Path("sweeps") / spec.name
    if args.dry_run:
        cal = calibrate(plan)
        print(header(plan, cal, list(plan.points), args.jobs or _cpus(), f"{args.jobs or _cpus()} local workers"))
        for p in plan.points[:10]:
            print(f"  {p.index:5d} {p.run_id}  {p.label()}")
        if len(plan.points) > 10:
            print(f"  ... ({len(plan.points) - 10} more)")
        return 0
    from common.lab.sweep.executors import DaskCluster, LocalPool

    executor = DaskCluster(args.scheduler) if args.scheduler else LocalPool(args.jobs)
    try:
        summary = run_sweep(plan, out_dir, executor, resume=args.resume, keep=keep)
    except KeyboardInterrupt:
        print(f"\nteleop sweep: interrupted; the finished runs are in {out_dir} (--resume to finish)", file=sys.stderr)
        return 130
    finally:
        executor.close()
    ran = summary.ok + summary.void + summary.errors
    rate = ran / summary.elapsed_s if summary.elapsed_s > 0 else 0.0
    print(f"done: {ran} runs in {summary.elapsed_s:.1f} s ({rate:.2f} runs/s; workers started in "
          f"{summary.startup_s:.1f} s), {summary.ok} ok ({summary.warned} with warnings), {summary.void} void, "
          f"{summary.tripped} tripped, {summary.errors} errors"
          + (f", {summary.skipped} were already done" if summary.skipped else ""))
    for line in summary.first_errors:
        print(f"  error: {line}")
    if summary.lost:
        print(f"  {len(summary.lost)} runs lost (not in the table; teleop sweep ... --resume runs them): "
              f"{summary.lost[0][1]}")
    print(f"table: {summary.table}")
    if summary.lost:
        return 1
    if summary.void:
        from common.lab.verdict import EXIT_VOID, void_message

        for label, warnings in summary.first_void:
            print(void_message("teleop sweep", warnings, label), file=sys.stderr)
        print(f"teleop sweep: {summary.void} void runs (status void; every run's warnings are in the table's "
              f"warnings column; exit code {EXIT_VOID})", file=sys.stderr)
        return EXIT_VOID
    return 0


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0))
