"""teleop estop: engage the emergency stop, or release it (common/lab/commands/latch_request.py).

Engaging latches in the slave (persisted: a restarted slave comes up engaged): it makes a controlled
stop and holds, discarding commands; the master stops commanding. Releasing (``--release``) is a
separate action on its own key and right, and never restarts motion: the slave then waits to be
re-armed by the master's station (``teleop arm``). An engage is confirmed only once the slave's
states have said "engaged" (and stored: a slave whose latch store failed says "NOT persisted", exit 2)
for ``--hold`` seconds without a release or re-arm by anyone (exit 2, naming the stations seen).
"""

from __future__ import annotations

import argparse

from common.lab.commands.latch_request import configure_common, request

HELP = "emergency stop: the slave stops and holds until released (--release) and re-armed (teleop arm)"
EXAMPLE = "teleop estop --experiment lab1 --connect tcp/127.0.0.1:7447"


def configure(p: argparse.ArgumentParser) -> None:
    configure_common(p, hold=True)
    p.add_argument("--release", action="store_true", help="release the emergency stop (the slave stays at rest)")


def run(args: argparse.Namespace) -> int:
    return request(args, "release" if args.release else "engage", "released" if args.release else "ON")
