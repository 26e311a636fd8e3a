"""Shared command-line handling of a scenario argument and its --set overrides."""

from __future__ import annotations

import argparse

from common.params import Scenario, apply_overrides
from common.scenarios import builtin_names, load_scenario


def add_scenario_arguments(p: argparse.ArgumentParser, positional: bool = True, smc_option: bool | None = None) -> None:
    """``smc_option``: offer --no-smc in the help (None: yes, except for the relay, ``teleop netem``, which runs
    no controller; it still accepts the flag, so that one set of scenario arguments fits every process)."""
    names = ", ".join(builtin_names())
    if positional:
        p.add_argument("scenario", metavar="SCENARIO_OR_FILE", help=f"built-in name ({names}), or a TOML or JSON file")
    else:
        p.add_argument("--scenario", default="paper-contact-sine", metavar="SCENARIO_OR_FILE",
                       help=f"built-in name ({names}), or a TOML or JSON file (default: paper-contact-sine)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override one parameter, value in TOML syntax (repeatable), e.g. --set delay.forward.base_s=0.2")
    if smc_option is None:
        smc_option = not p.prog.endswith(" netem")
    p.add_argument("--no-smc", action="store_true",
                   help="switch the model-following SMC off (uncompensated baseline)" if smc_option else argparse.SUPPRESS)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    s = apply_overrides(load_scenario(args.scenario), list(args.overrides))
    if getattr(args, "no_smc", False):
        s = apply_overrides(s, ["smc.enabled=false"])
    return s
