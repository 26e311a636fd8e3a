"""teleop demo: relay, slave and master (and optionally a router) as real processes on loopback, and the run's
metrics printed.

The command parses its options and hands them to :func:`common.lab.harness.demo_run.run_demo` (the processes
started by common.lab.harness.processes: authenticated through a router by default, ``--open`` for open mode;
peers, a router or ``--direct`` as the topology; tick 0 fixed once every process is set up, the slave
``--slave-phase-ms`` after the master). It prints the relay's endpoint at the start, for ``teleop netem set``,
then the summary: the control metrics and the verdict of ``teleop report OUT``, per-process loop timing, the
relay's figures and live profile switches, and the simulator's metrics on the same run for comparison. Warnings
go to stderr; a void run (no command played, no metrics) exits with code 3, a failed process with 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common.scenario_args import add_scenario_arguments
from common.lab.harness.demo_run import run_demo
from common.lab.harness.processes import DEFAULT_SLAVE_PHASE_S
from common.lab.verdict import EXIT_VOID, void_message

HELP = "run master, slave and relay as real-time processes on loopback and print the run's metrics"
EXAMPLE = "teleop demo paper-contact-sine --duration 10 --json"


def configure(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    for a in p._actions:  # the positional scenario is optional here
        if a.dest == "scenario":
            a.nargs, a.default = "?", "paper-contact-sine"
    p.add_argument("--duration", type=float, metavar="S", help="run length in s (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--router", action="store_true",
                   help="also start a router; all processes are its clients (always so unless --open)")
    p.add_argument("--open", action="store_true",
                   help="open mode: no authentication and no access control (any local user can command, release and "
                        "arm); prints a warning. Default: authenticated, through a router that enforces the ACL")
    p.add_argument("--direct", action="store_true", help="no relay: master and slave wired directly (no added delay)")
    p.add_argument("--out", type=Path, metavar="DIR", help="keep the processes' series and JSON here")
    p.add_argument("--startup", type=float, default=2.5, metavar="S",
                   help="time given to the processes to start and connect before tick 0 (default 2.5)")
    p.add_argument("--experiment", default=None, help="experiment id (default: a fresh one)")
    p.add_argument("--slave-phase-ms", type=float, default=DEFAULT_SLAVE_PHASE_S * 1e3, metavar="MS",
                   help="slave ticks this long after the master's (default 0: in phase, so that the commands and "
                        "the states cross the relay and the router in one burst a period; 0.5 puts the slave half a "
                        "period later)")
    p.add_argument("--viz", choices=("spawn", "web", "none"), default=None,
                   help="show the run live in rerun: spawn = a local viewer, web = the web viewer on 127.0.0.1, "
                        "none = no viewer; with --out the run is also saved as OUT/demo.rrd by a teleop viz process "
                        "(default: spawn if a display and the viewer exist, else none)")


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except KeyboardInterrupt:  # the children got the SIGINT too and stopped; run_demo reaped them
        print("teleop demo: interrupted", file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    viz = args.viz
    if viz is None:
        from common.lab.rerun_sinks import can_spawn_viewer

        viz = "spawn" if can_spawn_viewer() else "none"
    from common.credentials import CredentialError
    from common.transport.args import OPEN_WARNING

    if args.open:
        print(OPEN_WARNING, file=sys.stderr, flush=True)
    try:
        summary = run_demo(args.scenario, args.overrides, args.duration, args.router, args.direct, args.out,
                           args.startup, args.experiment, args.no_smc, slave_phase_s=args.slave_phase_ms * 1e-3,
                           viz=viz, announce=not args.json, open_mode=args.open)
    except CredentialError as e:
        print(f"teleop demo: credentials of the authenticated default mode: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # the router did not come up
        print(f"teleop demo: {e}", file=sys.stderr)
        return 1
    return finish(summary, args.json)


def exit_code(summary: dict) -> int:
    """0 a run with results; 3 a void run (no metrics: nothing was controlled); 1 a process failed."""
    if summary.get("void"):
        return EXIT_VOID
    ok = all(c == 0 for c in summary["exit_codes"].values()) and "error" not in summary
    return 0 if ok else 1


def finish(summary: dict, as_json: bool = False) -> int:
    """Print the summary (text or JSON) and the warnings (stderr); the exit code of :func:`exit_code`."""
    for w in summary.get("warnings", []):
        print(f"teleop demo: WARNING: {w}", file=sys.stderr)
    for why in summary.get("exit_reasons", {}).values():
        print(f"teleop demo: {why}", file=sys.stderr)
    if "error" in summary:
        print(f"teleop demo: ERROR: {summary['error']}", file=sys.stderr)
    code = exit_code(summary)
    if code == EXIT_VOID:
        print(void_message("teleop demo", summary.get("warnings", [])), file=sys.stderr)
    if as_json:
        json.dump(summary, sys.stdout, default=float)
        sys.stdout.write("\n")
        return code
    print(f"scenario {summary['scenario']}  ({summary['topology']}, experiment {summary['experiment']})")
    if "error" in summary:
        print(f"  ERROR: {summary['error']}")
    um = 1e6
    sim = summary.get("sim", {})
    if summary.get("sim_link"):
        print(f"  (sim: {summary['sim_link']})")
    if summary.get("window_ticks"):
        print(f"  metrics window         {summary['window_start_s']:.3f} s to {summary['window_end_s']:.3f} s "
              f"(first command played at {summary['first_command_s']:.3f} s)")
    for key, label in (("model_following_error_max_m", "model-following max"),
                       ("model_following_error_rms_m", "model-following rms"),
                       ("tracking_error_max_m", "tracking max"), ("tracking_error_rms_m", "tracking rms")):
        print(f"  {label:22s} {summary[key] * um:9.1f} µm   (sim {sim.get(key, float('nan')) * um:9.1f} µm)")
    print(f"  contact force max      {summary['contact_force_max_n']:9.2f} N")
    from common.lab.report_delay import played_line

    played = played_line(summary.get("played_delay") or {}, summary.get("resolved_scenario"))
    if played:
        print(played)
    if "force_feedback_error_rms_n" in summary:
        print(f"  feedback {summary['feedback_mode']}: force error rms {summary['force_feedback_error_rms_n']:.3f} N "
              f"(sim {sim.get('force_feedback_error_rms_n', float('nan')):.3f} N), peak environment force "
              f"{summary['environment_force_max_n']:.2f} N, stiffness estimate "
              f"{summary['stiffness_estimate_n_per_m']:.0f} N/m, stable {summary['stable']}")
    for w in summary.get("profile_switches") or []:
        at = f"{w['t_s']:.2f} s" if w.get("t_s") is not None else "?"
        print(f"  profile switch at {at}: {w['direction']} {w['spec']}")
    for role, t in summary["processes"].items():
        policy = f"SCHED_FIFO {t['rt_priority']}" if t.get("sched_fifo") and t.get("rt_priority") else \
            "SCHED_FIFO" if t.get("sched_fifo") else "normal scheduling"
        if "lateness_p99_s" in t:
            print(f"  {role:7s} ticks {t['ticks']}  lateness p99 {t['lateness_p99_s'] * 1e6:7.1f} µs  "
                  f"overruns {t['overruns']}  skipped {t['skipped']}  cpu {t['cpu_percent']:5.1f} %  {policy}")
        else:
            print(f"  {role:7s} cpu {t['cpu_percent']:5.1f} %  {policy}")
    sf = summary.get("safety")
    if sf:
        print(f"  slave   stalls {sf['stalls']} ({sf['stalled_ticks']} ticks not run, longest {sf['longest_stall_ticks']})"
              f"  rests {sf['rests'] or 'none'}  trips {sf['trips'] or 'none'}"
              + (f"  latched: {sf['latch'].get('fault') or 'e-stop'}" if sf["latch"].get("fault")
                 or sf["latch"].get("estop") else ""))
    if summary.get("relay_delay_error_p99_s") is not None:
        print(f"  relay departure error p99 {summary['relay_delay_error_p99_s'] * 1e6:.1f} µs")
    if summary.get("rrd"):
        print(f"  recording {summary['rrd']}  (rerun {summary['rrd']})")
    if summary.get("out"):
        print(f"  outputs in {summary['out']}  (teleop report {summary['out']}; this summary, with the "
              f"simulator's figures and the ratios to them: {summary['summary_file']})")
    print(f"  exit {summary['exit_after_run_end_s']:.2f} s after the run's end; exit codes {summary['exit_codes']}; "
          f"{summary['leftover_processes']} processes left behind")
    return code
