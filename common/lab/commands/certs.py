"""teleop certs: a throw-away CA and per-host TLS certificates (common.certs) for tests, demos and labs.

Writes DIR/ca.pem, DIR/ca.key and, per host, DIR/<host>.pem and DIR/<host>.key (CN = the host's
role name; SAN = the name, localhost, 127.0.0.1 and every --dns / --ip). An existing CA in DIR is
reused (so hosts can be added later) unless --force.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "make a test CA and per-host TLS certificates (CN = role name) for tls/ and mutual TLS"
EXAMPLE = "teleop certs certs --hosts router,master,slave,netem,viz --ip 10.77.1.1 --dns relay.lab"


def configure(p: argparse.ArgumentParser) -> None:
    from common.certs import DEFAULT_HOSTS

    p.add_argument("directory", type=Path, metavar="DIR", help="where to write the CA and the certificates")
    p.add_argument("--hosts", default=",".join(DEFAULT_HOSTS), metavar="NAMES",
                   help=f"comma-separated host (role) names, one certificate each (default: {','.join(DEFAULT_HOSTS)})")
    p.add_argument("--ip", action="append", default=[], metavar="ADDR",
                   help="an IP address added to every certificate's SAN (repeatable; 127.0.0.1 always is)")
    p.add_argument("--dns", action="append", default=[], metavar="NAME",
                   help="a DNS name added to every certificate's SAN (repeatable; localhost always is)")
    p.add_argument("--days", type=int, default=365, help="validity in days (default 365)")
    p.add_argument("--force", action="store_true", help="make a new CA even if DIR has one")
    p.add_argument("--json", action="store_true", help="print the written files and each certificate's CN/SAN as JSON")


def run(args: argparse.Namespace) -> int:
    try:
        from common.certs import describe, make_certs
    except ImportError as e:  # pragma: no cover
        print(f"teleop certs: needs the 'cryptography' package ({e})", file=sys.stderr)
        return 2
    hosts = [h.strip() for h in args.hosts.split(",") if h.strip()]
    try:
        files = make_certs(args.directory, hosts, args.dns, args.ip, args.days, args.force)
    except ValueError as e:
        print(f"teleop certs: {e}", file=sys.stderr)
        return 2
    info = {name: {"cert": str(f["cert"]), "key": str(f["key"]), **describe(f["cert"])} for name, f in files.items()}
    if args.json:
        json.dump(info, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for name, d in info.items():
            print(f"{name:8s} {d['cert']}  CN={d['cn']}  SAN={','.join(d['dns'] + d['ip'])}  until {d['not_after']}")
        print(f"keep {files['ca']['key']} off the hosts: only ca.pem and each host's own .pem/.key go there",
              file=sys.stderr)
    return 0
