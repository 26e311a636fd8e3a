"""teleop router: a Zenoh router in Python (a zenoh session opened in mode "router" is a router).

It listens on --listen (default tcp/127.0.0.1:7447), declares teleop/<id>/alive/router and runs until
SIGINT/SIGTERM (or --duration), then closes its session. Clients connect to it with
``--mode client --connect tcp/127.0.0.1:7447``.

Security (docs/security.md). By default (no security option, no --open) the router authenticates every
client by user/password against the per-user credential store's dictionary (common.credentials, made at
first use) and enforces the ACL for --experiment: the authenticated default mode. ``--open`` runs it with
neither. Otherwise, explicitly: ``--users FILE`` requires user/password authentication of every client
(FILE: the user:password dictionary of ``teleop security users``); ``--tls-ca/--tls-cert/--tls-key``
with a ``tls/...`` listen endpoint serve TLS, ``--mtls`` also requires client certificates; ``--acl``
enforces common.security's access-control list for --experiment (only the master puts raw/command,
only the relay command and state, only the slave raw/state; each station only its own e-stop/arm keys).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from common.transport.args import add_zenoh_arguments

HELP = "run a Zenoh router (Python, loopback by default) for the real-time processes"
EXAMPLE = "teleop router --listen tcp/127.0.0.1:7447 --experiment demo1"


def configure(p: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(p, default_mode="router")
    p.add_argument("--duration", type=float, metavar="S", help="stop after this long (default: until a signal)")
    g = p.add_argument_group("access control (docs/security.md)")
    g.add_argument("--users", type=Path, metavar="FILE",
                   help="require zenoh user/password authentication: the user:password dictionary (teleop security users)")
    g.add_argument("--acl", action="store_true",
                   help="enforce the access-control list of common.security for --experiment (needs --users or --mtls; "
                        "on in the default mode)")
    g.add_argument("--acl-by", choices=("username", "cert", "both"), default=None,
                   help="match identities by user name, client-certificate common name, or both "
                        "(default: both if --users and --mtls, else whichever is given)")
    g.add_argument("--operators", default="master", metavar="NAMES",
                   help="comma-separated identities that may change the relay's profile, teleop netem set "
                        "(default: master; '' for none)")
    from common.security import add_station_arguments

    add_station_arguments(g)
    g.add_argument("--acl-direct", action="store_true",
                   help="also allow the --direct wiring (master puts command, slave puts state; no relay)")


def run(args: argparse.Namespace) -> int:
    from common.transport.args import auth_mode, config_from_args
    from common.transport.endpoint import Endpoint, StopFlag
    from common.transport.keys import Keys

    stop = StopFlag().install()
    conf = config_from_args(args)
    if auth_mode(args) == "default" and args.users is None:
        from common.credentials import CredentialError, ensure

        try:
            args.users = ensure().check_dictionary()
        except (CredentialError, OSError) as e:
            print(f"teleop router: credentials of the authenticated default mode: {e}", file=sys.stderr)
            return 2
        args.acl = True
    if args.users is not None or args.acl:
        from common import security

        try:
            names = security.station_names
            settings = security.router_security(args.experiment, args.users, args.mtls, args.acl, args.acl_by,
                                                names(args.operators), direct=args.acl_direct,
                                                engage_stations=names(args.engage_stations),
                                                release_stations=names(args.release_stations),
                                                arm_stations=names(args.arm_stations))
        except ValueError as e:
            print(f"teleop router: {e}", file=sys.stderr)
            return 2
        security.apply(conf, settings)
    from common.rtloop import HELPER_RT_PRIORITY, open_at_helper_priority

    # Every packet of the loops crosses the router (client mode): its threads at the loops' helper priority.
    ep, rt = open_at_helper_priority(lambda: Endpoint("router", Keys(args.experiment), conf, watch=False))
    try:
        where = args.listen or ([f"(from {args.zenoh_config})"] if args.zenoh_config else ['tcp/127.0.0.1:7447'])
        from common.security import resolve_by

        by = resolve_by(args.users, args.mtls, args.acl_by)
        sec = [w for w, on in (("tls", args.tls_cert is not None), ("mtls", args.mtls),
                                ("usrpwd", args.users is not None), (f"acl for teleop/{args.experiment}/** by {by}", args.acl)) if on]
        print(f"teleop router: zid {ep.session.zid()}, listening on {where}"
              + (f" ({', '.join(sec)})" if sec else "")
              + (f", threads at SCHED_FIFO {HELPER_RT_PRIORITY}" if rt else ""), file=sys.stderr, flush=True)
        t_end = time.monotonic() + args.duration if args.duration else float("inf")
        while not stop.set and time.monotonic() < t_end:
            time.sleep(0.05)
    finally:
        ep.close()
    return 0
