"""teleop recover: turn the row spools a killed process left in its --out directory into its usual outputs.

A master, slave or relay run with ``--out DIR`` appends its rows to ``DIR/<role>.rows`` as they come
(common.transport.spool) and, at a clean exit, writes ``DIR/<role>.parquet`` and ``<role>.json`` and removes
the spool. After a kill (SIGKILL, a crash, a power-cut of the process) the spool is still there, whole up to
its last batch (~50 ms for master and slave, ~0.5 s for the relay); this writes ``<role>.parquet`` (relay:
``netem.parquet`` and ``netem-packets.csv``) and ``<role>.json`` (``"recovered": true``) from it. A role that
already has its parquet is left alone.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "recover the outputs of killed master/slave/netem processes from the row spools in their --out DIR"
EXAMPLE = "teleop recover runs/demo1"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("directory", type=Path, metavar="DIR", help="the --out directory of the killed process(es)")


def run(args: argparse.Namespace) -> int:
    from common.transport.outputs import recover_outputs
    from netem.spool import write_recovered

    if not args.directory.is_dir():
        print(f"teleop recover: {args.directory}: no such directory", file=sys.stderr)
        return 2
    try:
        done = recover_outputs(args.directory, {"netem": write_recovered})
    except ValueError as e:
        print(f"teleop recover: {e}", file=sys.stderr)
        return 2
    print(json.dumps({role: str(p) for role, p in done.items()}))
    if not done:
        print(f"teleop recover: nothing to recover in {args.directory} (no <role>.rows without its .parquet)",
              file=sys.stderr)
    return 0
