"""teleop scenarios: list the built-in scenarios, or print one resolved as TOML-like JSON."""

from __future__ import annotations

import argparse
import json

HELP = "list the built-in scenarios, or show one fully resolved"
EXAMPLE = "teleop scenarios paper-contact-sine-variable"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", metavar="SCENARIO_OR_FILE", help="show this one with every parameter")


def run(args: argparse.Namespace) -> int:
    from common.scenarios import builtin_names, load_scenario

    if args.scenario is None:
        for name in builtin_names():
            print(f"{name:32s} {load_scenario(name).description}")
        return 0
    print(json.dumps(load_scenario(args.scenario).to_dict(), indent=2))
    return 0
