"""``teleop``: one command-line entry point; each subcommand lives in its own module.

A subcommand module defines HELP (one line), EXAMPLE (shown in --help), configure(parser) and
run(args) -> exit code. Modules are imported only to build the parser (only the one named when a
subcommand is given); heavy imports (zenoh, rerun) happen inside run().
"""

from __future__ import annotations

import argparse
import importlib
import sys

from common.params.schema import ScenarioError

SUBCOMMANDS = {
    "sim": "common.lab.commands.sim",
    "scenarios": "common.lab.commands.scenarios",
    "report": "common.lab.commands.report",
    "compare": "common.lab.commands.compare",
    "replay": "common.lab.commands.replay",
    "sweep": "common.lab.commands.sweep",
    "master": "common.lab.commands.master",
    "slave": "common.lab.commands.slave",
    "netem": "netem.relay",
    "router": "common.lab.commands.router",
    "demo": "common.lab.commands.demo",
    "console": "common.lab.commands.console",
    "bench": "benchmarks.runner",
    "alive": "common.lab.commands.alive",
    "config": "common.lab.commands.config",
    "viz": "common.lab.commands.viz",
    "record": "common.lab.commands.record",
    "recover": "common.lab.commands.recover",
    "certs": "common.lab.commands.certs",
    "security": "common.lab.commands.security",
    "estop": "common.lab.commands.estop",
    "arm": "common.lab.commands.arm",
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("teleop-mfc")
    except PackageNotFoundError:
        return "0+unknown"


class _VersionAction(argparse.Action):
    """``--version``: the installed distribution's version, looked up only when asked (importlib.metadata
    costs ~30 ms at every start otherwise)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show program's version number and exit"):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from common.build_info import describe

        print(f"teleop {_version()} ({describe()} build)")  # on stdout, as argparse's own version action
        parser.exit()


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``only`` (a subcommand's name) one that knows that subcommand alone: a health
    check run every few seconds (``teleop alive``) then imports its own module, not all twenty."""
    parser = argparse.ArgumentParser(
        prog="teleop",
        description="Time-delayed bilateral teleoperation with model-following discrete-time SMC.",
        epilog="Example: teleop sim paper-contact-sine --json",
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in SUBCOMMANDS.items():
        if only is not None and name != only:
            continue
        mod = importlib.import_module(module_name)
        p = sub.add_parser(
            name,
            help=mod.HELP,
            description=mod.HELP,
            epilog=f"Example:\n  {mod.EXAMPLE}",
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        mod.configure(p)
        p.set_defaults(_run=mod.run)
    return parser


def _refused(args: argparse.Namespace) -> str | None:
    """What cannot run on this host, said before anything starts (None: nothing)."""
    if args.command == "netem" and getattr(args, "out", None) and getattr(args, "scenario", None) not in ("set", "status"):
        from common.timeseries import have_pyarrow

        if not have_pyarrow():
            return ("--out needs pyarrow for the relay's per-packet records (pip install 'teleop-mfc[record]'); "
                    "run without --out on a lean host, or record with teleop record on another one")
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    only = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    args = build_parser(only).parse_args(argv)
    refused = _refused(args)
    if refused:
        print(f"teleop {args.command}: {refused}", file=sys.stderr)
        return 2
    try:
        code = int(args._run(args) or 0)
        sys.stdout.flush()  # inside the try: a closed pipe raises here, not at the interpreter's exit
        return code
    except ScenarioError as e:
        print(f"teleop {args.command}: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `teleop scenarios | head`: the reader left; say nothing more
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Exception as e:
        if type(e).__name__ != "ZError" or "Unable to connect" not in str(e):
            raise
        # no router there, or it refused this session's credentials (it closes the link either way)
        print(f"teleop {args.command}: no zenoh session: {str(e).split(' at ')[0]} (no router listening there, or it "
              f"refused this session's credentials (another host needs the same credential store); the default "
              f"mode connects to `teleop router` on "
              f"tcp/127.0.0.1:7447 unless --connect says where; docs/security.md)", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
