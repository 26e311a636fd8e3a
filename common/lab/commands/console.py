"""teleop console: a person at the master, through a browser page (common/console/).

    teleop console SCENARIO [--set K=V] [--port P] [--out DIR] [--duration S]     relay, slave, master and
                                                                                 the page, as the demo runs them
    teleop console SCENARIO --experiment ID --connect ENDPOINT                   the page for a running system
                                                                                 (its master started with
                                                                                 --operator-input)

It prints ``console: http://127.0.0.1:PORT/`` once the page is served and runs until --duration ends or
Ctrl-C. The master takes the page's target samples (teleop/<id>/operator/input) through its input filter
(master/operator_input.py, the scenario's ``[console]`` table): with ``master.kind = "device"`` as the
hand's intended position on the simulated master device (the rendered force resists it), otherwise as
the master's reference. The page's e-stop engages as station ``console``; its arm releases and re-arms as
``console`` (the console's own run lets that station do both; a running system only if its slave and
master were started so). With --out the run is recorded as the demo records it (``teleop report OUT``),
the master's input trace included (``operator-trace.csv``: replay it with ``teleop sim SCENARIO
--operator-trace FILE``).

The page is served on 127.0.0.1 unless --bind says otherwise; beyond loopback only over TLS
(--tls-cert/--tls-key) and with a token, printed in the URL.
"""

from __future__ import annotations

import argparse
import asyncio
import ipaddress
import json
import secrets
import signal
import sys
import tempfile
import time
from pathlib import Path

from common.scenario_args import add_scenario_arguments

HELP = "operate the master live from a browser page (drag pad, e-stop, delay profiles)"
EXAMPLE = "teleop console bilateral-contact-sine --out runs/console1"

STATION = "console"
PROFILES = (
    ("no added delay", "constant base=0"),
    ("20 ms", "constant base=20ms"),
    ("100 ms (the paper's)", "constant base=100ms"),
    ("100 ± 20 ms, 1 % loss", "uniform base=100ms spread=20ms loss=1%"),
    ("250 ms", "constant base=250ms"),
)
STOP_TIMEOUT_S = 20.0  # per process, to write its outputs after a Ctrl-C (a loaded machine takes seconds for it)
CONSOLE_BATCH = 16  # telemetry batches of 16 ms: the page's view at about its display rate


def configure(p: argparse.ArgumentParser) -> None:
    from common.transport.args import add_zenoh_arguments

    add_scenario_arguments(p)
    for a in p._actions:  # the positional scenario is optional here
        if a.dest == "scenario":
            a.nargs, a.default = "?", "bilateral-contact-sine"
    add_zenoh_arguments(p, default_mode="peer", identity=STATION)
    p.add_argument("--port", type=int, default=0, help="the page's TCP port (default: a free one)")
    p.add_argument("--bind", default="127.0.0.1", metavar="HOST",
                   help="address to serve the page on (default 127.0.0.1; beyond loopback needs --tls-cert/--tls-key)")
    p.add_argument("--page-cert", type=Path, metavar="FILE", help="TLS certificate of the page (beyond loopback)")
    p.add_argument("--page-key", type=Path, metavar="FILE", help="its private key")
    p.add_argument("--out", type=Path, metavar="DIR", help="record the run here (teleop report OUT)")
    p.add_argument("--duration", type=float, metavar="S", help="run this long (default: until Ctrl-C)")
    p.add_argument("--startup", type=float, default=2.5, metavar="S",
                   help="time given to the processes to start and connect before tick 0 (default 2.5)")
    p.add_argument("--ready-file", type=Path, metavar="FILE", help=argparse.SUPPRESS)  # tests: the URL, once served


def page_config(s) -> dict:
    env = s.environment
    return {"scenario": s.name, "master_kind": s.master.kind, "soft_min_m": s.safety.soft_min_m,
            "soft_max_m": s.safety.soft_max_m, "key_step_m": s.console.key_step_m,
            "input_timeout_s": s.console.input_timeout_s,
            "wall_m": env.wall_position_m if env.enabled else None, "force_scale_n": max(5.0, s.safety.force_limit_n / 5),
            "profiles": [{"name": n, "spec": spec} for n, spec in PROFILES]}


def _loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _launch(args, s, out: Path):
    from common.lab.harness.processes import BILATERAL_STARTUP_S, launch

    both = f"master,{STATION}"
    forever = [] if args.duration else ["--forever"]
    stations = ["--release-stations", both, "--arm-stations", both]
    extra = {"master": ["--operator-input", "--batch", str(CONSOLE_BATCH), *stations, *forever],
             "slave": ["--batch", str(CONSOLE_BATCH), *stations, *forever],
             "router": ["--operators", both, *stations]}
    return launch(args.scenario, list(args.overrides), out, args.duration, startup_s=args.startup,
                  extra=extra, no_smc=args.no_smc, open_mode=args.open,
                  startup_extra_s=BILATERAL_STARTUP_S if s.bilateral else 0.0)


def run(args: argparse.Namespace) -> int:
    from common.scenario_args import scenario_from_args
    from common.console.bridge import ConsoleBridge
    from common.console.server import ConsoleServer, raise_priority, restore_priority, ssl_context_from
    from common.transport.args import config_from_args

    s = scenario_from_args(args)
    if not _loopback(args.bind) and (args.page_cert is None or args.page_key is None):
        print(f"teleop console: serving beyond loopback ({args.bind}) needs --page-cert and --page-key (TLS)",
              file=sys.stderr)
        return 2
    attach = bool(args.connect)
    launched = None
    tmp = None
    if not attach:
        if args.out is None:
            tmp = tempfile.TemporaryDirectory(prefix="teleop-console-")
        out = args.out or Path(tmp.name)
        launched = _launch(args, s, out)
        args.experiment = launched["experiment"]
        args.connect = [launched["hub"]]
        print(f"teleop console: experiment {args.experiment}, relay reachable at {launched['hub']}; change its "
              f"profile from a terminal with\n  teleop netem set both 'constant base=20ms' --experiment "
              f"{args.experiment} --connect {launched['hub']}{' --open' if args.open else ''}", file=sys.stderr,
              flush=True)
    if not args.open and args.mode is None:  # the authenticated default: a client of the router, as `console`
        args.mode = "client"
    bridge = None
    server = None
    policy = raise_priority()  # after the launch (its processes set their own), before the zenoh session
    try:
        bridge = ConsoleBridge(args.experiment, config_from_args(args), STATION)
        ssl = None if _loopback(args.bind) else ssl_context_from(args.page_cert, args.page_key)
        token = None if _loopback(args.bind) else secrets.token_urlsafe(18)
        server = ConsoleServer(bridge, page_config(s), args.bind, args.port, ssl, token)

        def ready(url: str) -> None:
            print(f"console: {url}", flush=True)
            if args.ready_file is not None:
                args.ready_file.write_text(url + "\n")

        loop = asyncio.new_event_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, server.stop)
        duration = None
        if args.duration:
            t0 = launched["start_at"] if launched else time.time()
            duration = max(0.0, t0 + args.duration - time.time()) + 0.5
        try:
            loop.run_until_complete(server.serve(ready, duration))
        finally:
            loop.close()
            restore_priority(policy)
    finally:
        if bridge is not None:
            bridge.close()
        if launched is not None:
            from common.lab.harness.processes import stop_all

            stop_all(launched, timeout=STOP_TIMEOUT_S)
        if tmp is not None:
            tmp.cleanup()
    counts = server.counts() if server is not None else {}
    if server is not None and args.out is not None:  # per input its times on the console, the page's clock offset
        from common.safe_write import write_file

        args.out.mkdir(parents=True, exist_ok=True)
        write_file(args.out / "console-input.json", json.dumps(server.record()).encode(), 0o644)
    nan = float("nan")
    hops = ", ".join(f"{h} p50 {counts.get(h + '_p50_ms', nan):.2f} p99 {counts.get(h + '_p99_ms', nan):.2f} ms"
                     for h in ("page", "websocket", "server", "console"))
    print(f"teleop console: {counts.get('inputs', 0)} input samples sent ({counts.get('inputs_dropped', 0)} over the "
          f"rate bound dropped; {hops}), {counts.get('estops', 0)} e-stops"
          + (f"; recorded in {args.out} (teleop report {args.out})" if args.out and launched else ""), file=sys.stderr)
    if args.out is not None and launched is not None:  # what teleop report would warn of, as the demo says it
        _print_warnings(args.out)
    return 0


def _print_warnings(out: Path) -> None:
    """The recorded run's verdict warnings (a doubtful run: stalls, rests, trips), or why none could be read."""
    from common.lab.runs import load_run

    try:
        warnings = load_run(out).verdict().warnings
    except Exception as e:  # a run cut short leaves files the report cannot read: say so, the recording stays
        print(f"teleop console: no verdict of the recording ({type(e).__name__}: {e})", file=sys.stderr)
        return
    for w in warnings:
        print(f"teleop console: WARNING: {w}", file=sys.stderr)
