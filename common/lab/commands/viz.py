"""teleop viz: live traces of a run in rerun, from the processes' telemetry (common/lab/telemetry_tap.py receives,
common/lab/viz.py logs, common/lab/rerun_sinks.py holds the sinks).

A separate process: it subscribes to teleop/<id>/telemetry/{master,slave,netem} (callbacks only
enqueue bytes; a loop thread decodes every 0.1 s and logs with rr.send_columns), so no control loop
pays for logging. One recording per experiment (recording id = experiment id) with a blueprint of
positions, errors, control, force, delays, loss and loop lateness. Sinks (any combination, at
least one): --spawn, --connect URL, --serve-web [--bind ADDR], --save FILE.rrd. Runs for
--duration or until SIGINT/SIGTERM, then undeclares its subscribers, closes the zenoh session,
flushes the sinks and prints a JSON summary (rows received per role) on stderr.

--serve-web runs the rerun CLI's ``rerun --serve-web --bind ADDR`` (default 127.0.0.1: gRPC
proxy and web viewer on loopback only) and feeds it; the SDK's own rr.serve_grpc /
rr.serve_web_viewer cannot bind to one address (they listen on all interfaces) and are not used.
The web server lives as long as teleop viz. --spawn starts the native viewer itself with
``--bind ADDR`` too (rr.spawn cannot pass it, and the viewer's gRPC server would listen on 0.0.0.0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from common.transport.args import add_zenoh_arguments

HELP = "show a run's telemetry live in rerun (viewer, web viewer, gRPC URL) and/or save it as .rrd"
EXAMPLE = "teleop viz --experiment lab1 --connect tcp/127.0.0.1:7447 --mode client --serve-web --save runs/lab1.rrd"


def configure(p: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(p, identity="viz")
    g = p.add_argument_group("rerun sinks (at least one)")
    g.add_argument("--spawn", action="store_true", help="start a local native rerun viewer (needs a display)")
    g.add_argument("--connect-viewer", dest="viewer_url", metavar="URL",
                   help="log to a running viewer/server, e.g. rerun+http://127.0.0.1:9876/proxy; "
                        "--connect URL does the same when URL has a rerun scheme (rerun://, rerun+http://), "
                        "other --connect endpoints are zenoh's")
    g.add_argument("--serve-web", action="store_true",
                   help="host the rerun web viewer (the rerun CLI's --serve-web, bound to --bind) and log to it; "
                        "rerun's Python API (rr.serve_grpc/serve_web_viewer) cannot bind to loopback only, "
                        "so the CLI is used")
    g.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="address of every viewer port this opens: --serve-web's gRPC proxy and web server, --spawn's "
                        "viewer gRPC server (default 127.0.0.1, loopback only; 0.0.0.0 for all interfaces)")
    g.add_argument("--web-port", type=int, default=0, help="--serve-web HTTP port (default: a free one)")
    g.add_argument("--grpc-port", type=int, default=0, help="--serve-web gRPC port (default: a free one)")
    g.add_argument("--memory-limit", metavar="SIZE",
                   help="--serve-web: how much the gRPC proxy keeps for viewers that connect later (rerun's "
                        "--server-memory-limit, e.g. 256MiB or 10%%; the oldest data is dropped beyond it), so a "
                        "viewer opened late does not replay the whole run")
    g.add_argument("--save", type=Path, metavar="FILE.rrd", help="write the recording to this .rrd file")
    p.add_argument("--duration", type=float, metavar="S", help="stop after this long (default: until SIGINT/SIGTERM)")
    p.add_argument("--status", action="store_true", help="a live status line on stderr (also when not a terminal)")
    p.add_argument("--quiet", action="store_true", help="no summary on stderr at exit")
    p.add_argument("--summary", type=Path, metavar="FILE.json", help="also write the exit summary to this JSON file")
    p.add_argument("--ready-file", type=Path, metavar="FILE",
                   help="write this file (JSON: the sinks) once subscribed, for a launcher to wait on")


def run(args: argparse.Namespace) -> int:
    from common.lab import rerun_sinks as sinks_mod
    from common.lab import viz
    from common.lab.telemetry_tap import TelemetryTap
    from common.status import StatusLine, StatusTracker
    from common.transport.args import config_from_args
    from common.transport.endpoint import StopFlag
    from common.transport.keys import Keys

    # --connect is shared with zenoh: a rerun URL (rerun://, rerun+http(s)://) names a viewer, anything else
    # is a zenoh endpoint.
    urls = [c for c in args.connect if c.startswith("rerun")]
    args.connect = [c for c in args.connect if not c.startswith("rerun")]
    if urls and not args.viewer_url:
        args.viewer_url = urls[0]
    if not (args.spawn or args.viewer_url or args.serve_web or args.save):
        print("teleop viz: no sink: give --spawn, --connect-viewer URL, --serve-web and/or --save FILE.rrd",
              file=sys.stderr)
        return 2
    if args.spawn and not sinks_mod.can_spawn_viewer():
        print("teleop viz: --spawn needs a display (DISPLAY/WAYLAND_DISPLAY) and the rerun viewer executable",
              file=sys.stderr)
        return 2
    stop = StopFlag().install()
    t_start, cpu_start = time.monotonic(), time.process_time()
    sinks = sinks_mod.Sinks()
    tap = None
    rec = None
    status_line = StatusLine(enabled=True if args.status else False)
    try:
        if args.save:
            sinks.save(args.save)
        if args.viewer_url:
            sinks.connect(args.viewer_url)
        if args.spawn:
            sinks.spawn(args.bind)
        if args.serve_web:
            url = sinks.serve_web(args.bind, args.web_port, args.grpc_port, args.memory_limit)
            print(f"teleop viz: web viewer at {url}", file=sys.stderr, flush=True)
        rec = sinks_mod.open_recording(args.experiment, sinks)
        feeder = viz.RerunFeeder(rec)
        tracker = StatusTracker()
        tap = TelemetryTap(Keys(args.experiment), config_from_args(args), [feeder, tracker])
        print(f"teleop viz: experiment {args.experiment}, sinks {json.dumps(sinks.info)}", file=sys.stderr, flush=True)
        if args.ready_file:
            from common.transport.outputs import write_json

            write_json(args.ready_file, {"sinks": sinks.info})
        t_end = time.monotonic() + args.duration if args.duration else float("inf")
        while not stop() and time.monotonic() < t_end:
            time.sleep(0.05)
            status_line.update(tracker)
    finally:
        if tap is not None:
            tap.close()
        status_line.close()
        if rec is not None:
            sinks_mod.close_recording(rec)
        sinks.close()
    if tap is not None:
        doc = {**tap.stats(), "logged_rows": feeder.logged_rows, "sinks": sinks.info, "stopped_by_signal": stop.set,
               "wall_s": time.monotonic() - t_start,
               "cpu_percent": 100.0 * (time.process_time() - cpu_start) / max(time.monotonic() - t_start, 1e-9)}
        if args.summary:
            from common.transport.outputs import write_json

            write_json(args.summary, doc)
        if not args.quiet:
            print(json.dumps({"viz": doc}), file=sys.stderr)
    return 0


