"""teleop router: a Zenoh router in Python (a zenoh session opened in mode "router" is a router).

It listens on --listen (default tcp/127.0.0.1:7447), declares teleop/<id>/alive/router and runs until
SIGINT/SIGTERM (or --duration), then closes its session. Clients connect to it with
``--mode client --connect tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import argparse
import sys
import time

from common.transport import add_zenoh_arguments

HELP = "run a Zenoh router (Python, loopback by default) for the real-time processes"
EXAMPLE = "teleop router --listen tcp/127.0.0.1:7447 --experiment demo1"


def configure(p: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(p, default_mode="router")
    p.add_argument("--duration", type=float, metavar="S", help="stop after this long (default: until a signal)")


def run(args: argparse.Namespace) -> int:
    from common.transport import Endpoint, Keys, StopFlag, config_from_args

    stop = StopFlag().install()
    ep = Endpoint("router", Keys(args.experiment), config_from_args(args), watch=False)
    try:
        where = args.listen or ([f"(from {args.zenoh_config})"] if args.zenoh_config else ['tcp/127.0.0.1:7447'])
        print(f"teleop router: zid {ep.session.zid()}, listening on {where}",
              file=sys.stderr, flush=True)
        t_end = time.monotonic() + args.duration if args.duration else float("inf")
        while not stop.set and time.monotonic() < t_end:
            time.sleep(0.05)
    finally:
        ep.close()
    return 0
