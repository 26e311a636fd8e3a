"""teleop alive: is a role's liveliness token present? (docker healthchecks, scripts, the multi-host test)

It opens a Zenoh session (client mode by default, multicast scouting off), asks for the liveliness
token ``teleop/<id>/alive/<role>`` (common.transport.keys.Keys.alive) until it is seen or ``--timeout``
has passed (opening the session is retried within it too), and exits 0 if it was seen, 1 otherwise
(2 if no session could be opened, e.g. the router is not reachable). It declares no token of its own, so watching processes never see it.
"""

from __future__ import annotations

import argparse
import sys
import time

from common.transport.args import add_zenoh_arguments
from common.transport.keys import ROLES

HELP = "exit 0 if a process's liveliness token teleop/<id>/alive/<role> is present, 1 if not (health checks)"
EXAMPLE = "teleop alive slave --experiment lab --connect tcp/10.0.0.1:7447 --timeout 3"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("role", choices=ROLES, help="whose token to look for")
    add_zenoh_arguments(p, default_mode="client")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S",
                   help="give up after this long (s, default 3)")
    p.add_argument("--quiet", action="store_true", help="print nothing")


def token_present(session, key: str, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        for reply in session.liveliness().get(key, timeout=max(0.05, min(1.0, left))):
            if reply.ok is not None:
                return True
        time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))


def run(args: argparse.Namespace) -> int:
    import zenoh

    from common.transport.args import config_from_args
    from common.transport.keys import Keys

    key = Keys(args.experiment).alive(args.role)
    deadline = time.monotonic() + args.timeout
    while True:  # the router may not be listening yet: retry until the timeout
        try:
            session = zenoh.open(config_from_args(args))
            break
        except Exception as e:  # e.g. "Unable to connect to any of [...]"
            if time.monotonic() + 0.2 >= deadline:
                if not args.quiet:
                    print(f"teleop alive: no zenoh session ({str(e).split(' at ')[0]}): no router listening there, "
                          f"or it refused this session's credentials (another host needs the same credential store: "
                          f"docs/security.md)", file=sys.stderr)
                return 2
            time.sleep(0.2)
    try:
        ok = token_present(session, key, max(0.05, deadline - time.monotonic()))
    finally:
        session.close()
    if not args.quiet:
        print(f"{key}: {'alive' if ok else 'not seen'}", file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1
