"""teleop arm: re-arm the slave after a released e-stop or a latched safety trip (common/lab/commands/latch_request.py).

Only an arm station (the master's, by default) may arm; the slave refuses while an e-stop is engaged.
Armed, the slave follows the next commands played, re-joining the master's model smoothly; the
master, which stopped commanding at the e-stop, re-anchors on the slave's position and commands again.
"""

from __future__ import annotations

import argparse

from common.lab.commands.latch_request import configure_common, request

HELP = "re-arm the slave (after an e-stop release or a safety trip): it follows commands again"
EXAMPLE = "teleop arm --experiment lab1 --connect tcp/127.0.0.1:7447"


def configure(p: argparse.ArgumentParser) -> None:
    configure_common(p)


def run(args: argparse.Namespace) -> int:
    return request(args, "arm", "armed")
