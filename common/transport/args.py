"""The command-line options every real-time process shares (zenoh, security, run) and what they build.

Three security modes (docs/security.md), decided by :func:`auth_mode`:

    default   no security option given: authenticated. The session is a client (``--mode client``, connecting
              to ``tcp/127.0.0.1:7447`` unless --connect or --zenoh-config says where) that authenticates with
              zenoh user/password as its identity (``--user NAME``, else the command's own: master, slave,
              netem, viz, observer, or the e-stop station), the password from the per-user store
              (common.credentials, made at first use). ``teleop router`` requires that authentication of every
              client (the store's dictionary) and enforces the ACL of common.security. A peer session (or a
              router other than ``teleop router``) is refused: the ACL is enforced by the router, which alone
              knows every link's authenticated identity.
    explicit  any of --tls-ca/--tls-cert/--tls-key/--mtls/--password-file: exactly those (secure mode beyond
              one host, its own CA and passwords); nothing is added.
    open      --open: no authentication and no ACL, peers allowed (the mode before authentication was the
              default); a warning says so at start.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

from common.transport.config import check_security, make_config, read_password
from common.transport.keys import check_experiment_id


def add_zenoh_arguments(p: argparse.ArgumentParser, default_mode: str = "peer", identity: str = "observer") -> None:
    """``identity``: whom the command authenticates as in the default mode (common.credentials.IDENTITIES)."""
    p.set_defaults(_identity=identity)
    g = p.add_argument_group("zenoh")
    g.add_argument("--experiment", type=check_experiment_id, default="default", metavar="ID",
                   help="experiment id: all keys are under teleop/<ID>/ (default: default)")
    g.add_argument("--mode", choices=("peer", "client", "router"), default=None,
                   help=f"zenoh session mode (default: the config file's, else {default_mode})")
    p.set_defaults(_default_mode=default_mode)
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; default: loopback only)")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--zenoh-config", type=Path, metavar="FILE",
                   help="zenoh json5 config file, applied over the project's safe defaults (loopback listening, no "
                        "multicast, no shared memory, message size bounds; docs/security.md), which it can override "
                        "explicitly; --mode/--listen/--connect given here override it")
    g.add_argument("--multicast", action="store_true",
                   help="enable zenoh multicast scouting (off by default: explicit endpoints only)")
    s = p.add_argument_group("zenoh security (docs/security.md)")
    s.add_argument("--tls-ca", type=Path, metavar="FILE",
                   help="CA certificate (PEM) that the peer's TLS certificate must chain to (tls/... endpoints)")
    s.add_argument("--tls-cert", type=Path, metavar="FILE",
                   help="this host's TLS certificate (PEM): served on tls/ listen endpoints, and presented to the "
                        "router with --mtls")
    s.add_argument("--tls-key", type=Path, metavar="FILE", help="the private key (PEM) of --tls-cert")
    s.add_argument("--mtls", action="store_true",
                   help="mutual TLS: a listener requires a client certificate signed by --tls-ca; a client presents "
                        "--tls-cert/--tls-key (needs --tls-ca, --tls-cert and --tls-key)")
    s.add_argument("--user", metavar="NAME",
                   help="zenoh user/password authentication: this identity's user name (default mode: one of the "
                        "per-user store's identities, default the command's own)")
    s.add_argument("--password-file", type=Path, metavar="FILE",
                   help="the password of --user: a file holding the password, or a user:password dictionary "
                        "(its line for --user is used); default mode: the per-user store's")
    s.add_argument("--open", action="store_true",
                   help="open mode: no authentication and no access control (any local user can command, release "
                        "and arm); prints a warning. Default: authenticated with the per-user credentials as a "
                        "client of an authenticating router (docs/security.md)")


#: where a client of the default (authenticated) mode connects unless told otherwise: teleop router's default
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
OPEN_WARNING = ("teleop: WARNING: open mode (--open): no authentication and no access control: any local user "
                "(every uid on this host) and anyone who reaches its endpoints can command the slave, release its "
                "e-stop and re-arm it (docs/security.md)")
_EXPLICIT = ("tls_ca", "tls_cert", "tls_key", "mtls", "password_file")
_warned_open: list[bool] = []


def auth_mode(args: argparse.Namespace) -> str:
    """"open" (--open), "explicit" (any TLS option or --password-file), else "default" (see the module
    docstring). Exits with a message if --open is combined with a security option."""
    given = [f"--{k.replace('_', '-')}" for k in _EXPLICIT + ("user",) if getattr(args, k, None)]
    if getattr(args, "open", False):
        if given:
            raise SystemExit(f"teleop: --open (no authentication) contradicts {', '.join(given)}")
        return "open"
    return "explicit" if any(getattr(args, k, None) for k in _EXPLICIT) else "default"


def identity_of(args: argparse.Namespace) -> str:
    """The identity a default-mode session authenticates as: --user, else the command's (``_identity``)."""
    return getattr(args, "user", None) or getattr(args, "_identity", None) or "observer"


def security_from_args(args: argparse.Namespace) -> dict:
    """make_config's security keywords from the parsed --tls-*/--mtls/--user/--password-file, or in the default
    mode the identity's stored password (a router authenticates no one to itself: none). Exits with a message
    if they do not go together or the store is unusable."""
    mode = auth_mode(args)
    none = {"tls_ca": None, "tls_cert": None, "tls_key": None, "mtls": False, "user": None, "password": None}
    if mode == "open":
        if not _warned_open:
            _warned_open.append(True)
            import sys

            print(OPEN_WARNING, file=sys.stderr, flush=True)
        return none
    if mode == "default":
        if getattr(args, "_default_mode", "peer") == "router":
            return none
        from common.credentials import CredentialError, ensure

        ident = identity_of(args)
        try:
            return dict(none, user=ident, password=ensure().password(ident))
        except (CredentialError, OSError) as e:
            raise SystemExit(f"teleop: credentials of the authenticated default mode: {e}") from None
    user, pw_file = getattr(args, "user", None), getattr(args, "password_file", None)
    try:
        if pw_file is not None and user is None:
            raise ValueError("--password-file needs --user")
        if user is not None and pw_file is None:
            raise ValueError(f"--user {user} needs --password-file")
        sec = {"tls_ca": getattr(args, "tls_ca", None), "tls_cert": getattr(args, "tls_cert", None),
               "tls_key": getattr(args, "tls_key", None), "mtls": bool(getattr(args, "mtls", False)),
               "user": user, "password": read_password(pw_file, user) if pw_file is not None else None}
        check_security(**sec)
    except (ValueError, OSError) as e:
        raise SystemExit(f"teleop: zenoh security options: {e}") from None
    return sec


def config_from_args(args: argparse.Namespace):
    """The session's zenoh.Config: mode from --mode, else the --zenoh-config file's, else the command's default
    (in the default mode: client, connecting to DEFAULT_ROUTER unless --connect or a file says where)."""
    sec = security_from_args(args)
    default_mode, connect = getattr(args, "_default_mode", "peer"), args.connect
    authenticated = auth_mode(args) == "default"
    if authenticated and default_mode != "router":
        default_mode = "client"
        if not connect and not args.zenoh_config:
            connect = [DEFAULT_ROUTER]
    conf = make_config(args.mode, args.listen, connect, args.zenoh_config, args.multicast,
                       default_mode=default_mode, **sec)
    if authenticated:
        import json

        mode, want = json.loads(conf.get_json("mode")), "router" if default_mode == "router" else "client"
        if mode != want:
            raise SystemExit(f"teleop: --mode {mode} in the authenticated default mode: the access-control list is "
                             f"enforced by a router, which alone knows each link's authenticated identity, and every "
                             f"other process is its client (--mode client --connect ENDPOINT of `teleop router`); "
                             f"or run every process with --open (no authentication)")
    return conf


#: Where each role's ticks fall within the period on the wall clock's tick grid (unix time = m T + phase x T):
#: the slave in phase with the master, so that on one host the commands and the states cross the relay (whose
#: departures follow the senders' ticks) and the router in one burst a period (common/lab/harness/processes.py
#: DEFAULT_SLAVE_PHASE_S says why; it starts its master on the grid and its slave that much later). A process started
#: without --start-at takes its role's place: a master restarted by hand next to a running slave (or a slave
#: next to a running master) keeps the phase the pair was started with, instead of a random one.
ROLE_PHASE = {"master": 0.0, "slave": 0.0}


def grid_instant(after_s: float, period_s: float, phase_s: float = 0.0) -> float:
    """The first instant t >= ``after_s`` with t = m ``period_s`` + ``phase_s`` (m an integer)."""
    return math.ceil((after_s - phase_s) / period_s) * period_s + phase_s


#: the longest a process waits for its start instant in --start-file (s): its starter gone, it gives up
START_WAIT_S = 600.0


#: how long a --start-file that is not yet JSON is read again (s): a writer that does not write a temporary file
#: and rename it (``echo ... > PATH`` by hand) may be caught between the truncation and the write
START_SETTLE_S = 1.0


def ready_marker(start_file: Path, role: str) -> Path:
    """The file a process writes once it is set up (calibrated, connected) and waits for ``start_file``."""
    return start_file.with_name(f"{start_file.name}.{role}.ready")


def wait_for_start(start_file: Path, role: str, stopped=lambda: False) -> float:
    """Say ready (:func:`ready_marker`), then wait for ``start_file`` (JSON: each role's tick-0 instant,
    time.time()) and return this role's. A stop signal meanwhile starts now (the loop then stops at once);
    SystemExit after START_WAIT_S, or for a file without a finite instant for the role (a file that does not
    parse is read again for START_SETTLE_S first: its writer may be half-way)."""
    import json

    ready_marker(start_file, role).write_text(str(os.getpid()))
    give_up = time.monotonic() + START_WAIT_S
    while not start_file.exists():
        if stopped():
            return time.time()
        if time.monotonic() > give_up:
            raise SystemExit(f"teleop {role}: no start instant in {start_file} after {START_WAIT_S:g} s "
                             f"(--start-file: whoever started this process writes it once all are ready)")
        time.sleep(0.005)
    settle = time.monotonic() + START_SETTLE_S
    while True:
        try:
            at = float(json.loads(start_file.read_text())[role])
            break
        except ValueError as e:  # empty or cut short: a writer that did not rename is still writing
            if time.monotonic() > settle:
                raise SystemExit(f"teleop {role}: {start_file} has no start instant for {role}: {e}") from None
            time.sleep(0.005)
        except (OSError, KeyError, TypeError) as e:
            raise SystemExit(f"teleop {role}: {start_file} has no start instant for {role}: {e}") from None
    if not math.isfinite(at):
        raise SystemExit(f"teleop {role}: {start_file}: the start instant {at} is not finite")
    return at


def start_time_from_args(start_at_unix_s: float | None, period_s: float | None = None,
                         role: str | None = None, start_file: Path | None = None, stopped=lambda: False) -> float | None:
    """Convert a shared CLOCK_REALTIME start instant into this process' perf_counter time base (with
    ``start_file``, the instant waited for there: :func:`wait_for_start`). Without one, ``role`` (with
    ``period_s``) starts a period from now at its place on the tick grid (:data:`ROLE_PHASE`); None (start
    now) for a role without a place."""
    if start_file is not None and role is not None:
        start_at_unix_s = wait_for_start(start_file, role, stopped)
    if start_at_unix_s is None:
        if period_s is None or role not in ROLE_PHASE:
            return None
        start_at_unix_s = grid_instant(time.time() + period_s, period_s, ROLE_PHASE[role] * period_s)
    return time.perf_counter() + (start_at_unix_s - time.time())


def bounded(kind, lo: float, hi: float, reason: str):
    """An argparse type: ``kind`` (int or float) within [lo, hi], else an error that gives the bound's reason."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a{'n integer' if kind is int else ' number'}: {text!r}") from None
        if not (lo <= v <= hi):  # NaN fails too
            raise argparse.ArgumentTypeError(f"{text} is not in [{lo:g}, {hi:g}]: {reason}")
        return v
    parse.__name__ = kind.__name__
    return parse


DEFAULT_SPIN_US = 20.0  # common.rtloop.DEFAULT_SPIN_S; the loops' pre-deadline spin (teleop bench spin_choice: what each buys)
DEFAULT_RELAY_SPIN_US = 30.0  # the relay's spin before each departure (the same benchmark)
SPIN_US_REASON = "a spin of up to 900 us; a longer one keeps the loop's core busy through most of every 1 ms period"
MAX_DURATION_S = 86_400.0 * 365


def add_run_arguments(p: argparse.ArgumentParser, relay: bool = False) -> None:
    g = p.add_argument_group("run")
    g.add_argument("--duration", type=bounded(float, 0.0, MAX_DURATION_S, "at most a year: use --forever for a "
                                             "run without an end"), metavar="S",
                   help="run this long (s) instead of the scenario's run.duration_s" if not relay
                   else "stop after this long (s); default: until SIGINT/SIGTERM")
    if not relay:
        g.add_argument("--forever", action="store_true", help="run until SIGINT/SIGTERM")
        g.add_argument("--direct", action="store_true",
                       help="no relay: publish straight to the delivered key, do not wait for the relay's token")
        g.add_argument("--start-at", type=float, metavar="UNIX_S",
                       help="wall-clock instant (time.time()) of tick 0, shared by master and slave so that their "
                            "tick counters line up as in the simulator (default: start now)")
        g.add_argument("--start-file", type=Path, metavar="PATH",
                       help="once set up, write PATH.<role>.ready and wait for PATH (JSON: each role's tick-0 instant, "
                            "time.time()) instead of --start-at: teleop demo starts the loops once all are ready")
        g.add_argument("--spin-us", type=bounded(float, 0.0, 900.0, SPIN_US_REASON), default=DEFAULT_SPIN_US,
                       help=f"spin this long before each deadline (us, default {DEFAULT_SPIN_US:g}, at most 900)")
        g.add_argument("--batch", type=bounded(int, 1, 10_000, "rows the loop holds before each hand-over to "
                                               "the telemetry writer (10 s at 1 kHz)"),
                       default=50, help="telemetry batch size in ticks (default 50, at most 10000)")
    g.add_argument("--out", type=Path, metavar="DIR",
                   help="write the recorded series and timing/stats JSON here at exit (rows are spooled to "
                        "DIR/<role>.rows as they come, so a killed process leaves them: teleop recover DIR)")
    g.add_argument("--quiet", action="store_true", help="no summary on stderr at exit")
