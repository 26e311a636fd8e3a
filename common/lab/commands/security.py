"""teleop security: user/password files and the router's access-control list (common.security).

    teleop security users DIR [--names master,slave,netem,viz]
        random passwords: DIR/users.txt (user:password dictionary, for ``teleop router --users``) and
        DIR/<name>.password (for each client's ``--user NAME --password-file``), mode 0600
    teleop security acl --experiment ID [--by username|cert|both] [--operators master,...] [--direct]
        [--engage-stations ...] [--release-stations ...] [--arm-stations ...]
        print the access-control list ``teleop router --acl`` enforces, as a json5 config
        (``{access_control: {...}}``) usable with ``--zenoh-config`` or zenohd
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "make user/password files, print the router's access-control list (docs/security.md)"
EXAMPLE = "teleop security users secrets --names master,slave,netem,viz"


def configure(p: argparse.ArgumentParser) -> None:
    from common.transport.keys import check_experiment_id

    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    raw = argparse.RawDescriptionHelpFormatter
    u = sub.add_parser("users", help="random passwords: DIR/users.txt (router) and DIR/<name>.password (clients)",
                       epilog="Example:\n  teleop security users secrets --names master,slave,netem,viz",
                       formatter_class=raw)
    u.add_argument("directory", type=Path, metavar="DIR")
    u.add_argument("--names", default="master,slave,netem,viz", metavar="NAMES",
                   help="comma-separated user names (default: master,slave,netem,viz)")
    u.add_argument("--force", action="store_true", help="new passwords for existing names too")
    a = sub.add_parser("acl", help="print the access-control list of `teleop router --acl` as json5",
                       epilog="Example:\n  teleop security acl --experiment lab1 --by both > acl.json5",
                       formatter_class=raw)
    a.add_argument("--experiment", type=check_experiment_id, default="default", metavar="ID")
    a.add_argument("--by", choices=("username", "cert", "both"), default="username",
                   help="match identities by user name, certificate common name, or both (default username)")
    a.add_argument("--operators", default="master", metavar="NAMES",
                   help="identities that may change the relay's profile (default: master)")
    from common.security import add_station_arguments

    add_station_arguments(a)
    a.add_argument("--direct", action="store_true", help="also allow the --direct wiring (no relay)")


def run(args: argparse.Namespace) -> int:
    from common import security

    if args.action == "users":
        names = [n.strip() for n in args.names.split(",") if n.strip()]
        try:
            files = security.write_users(args.directory, names, args.force)
        except ValueError as e:
            print(f"teleop security users: {e}", file=sys.stderr)
            return 2
        for name, f in files.items():
            print(f"{name:8s} {f}")
        print(f"{files['users']} goes to the router host only; each <name>.password to its own host",
              file=sys.stderr)
        return 0
    names = security.station_names
    acl = security.build_acl(args.experiment, args.by, names(args.operators), direct=args.direct,
                             engage_stations=names(args.engage_stations),
                             release_stations=names(args.release_stations), arm_stations=names(args.arm_stations))
    json.dump({"access_control": acl}, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0
