"""teleop config check: validate an experiment file (scenario tables + [network]) and print it resolved.

It prints one JSON object: ``scenario`` (every parameter resolved, as ``teleop scenarios FILE``),
``network`` (experiment id, mode, router endpoint, listen/connect per role with the defaults filled
in) and ``commands``: the command line of each role on its host (common.deploy.command), whose
scenario argument is the scenario part of the file (``--write-scenario PATH`` writes it; the
processes take it as their scenario). Exit 0 if valid, 2 with a message naming the bad key if not.
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

HELP = "validate an experiment file (scenario + [network]) and print the resolved configuration"
EXAMPLE = "teleop config check examples/three-hosts.toml --write-scenario /tmp/three-hosts.scenario.toml"


def configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    c = sub.add_parser("check", help="validate FILE and print the resolved scenario, network and command lines",
                       description="validate FILE and print the resolved scenario, network and command lines",
                       epilog=f"Example:\n  {EXAMPLE}", formatter_class=argparse.RawDescriptionHelpFormatter)
    c.add_argument("file", type=Path, metavar="FILE", help="experiment (or plain scenario) TOML file")
    c.add_argument("--write-scenario", type=Path, metavar="PATH",
                   help="write the scenario part (the file without its [network] tables) here; the printed "
                        "command lines use this path as their scenario")
    c.add_argument("--commands", action="store_true", help="print only the command lines, one per line")


def run(args: argparse.Namespace) -> int:
    from common.experiment import load_experiment, scenario_text

    exp = load_experiment(args.file)
    text = scenario_text(args.file)
    scen_arg = str(args.write_scenario) if args.write_scenario else f"{args.file.stem}.scenario.toml"
    if args.write_scenario:
        args.write_scenario.parent.mkdir(parents=True, exist_ok=True)
        args.write_scenario.write_text(text)
    commands = ({role: exp.argv(role, scen_arg) for role in exp.network.active_roles()}
                if exp.network is not None else {})
    if args.commands:
        for role, argv in commands.items():
            print(shlex.join(argv))
        return 0
    out = {"file": str(args.file), **exp.to_dict(),
           "commands": {role: shlex.join(argv) for role, argv in commands.items()},
           "scenario_file": scen_arg if commands else None}
    print(json.dumps(out, indent=2))
    return 0
