"""teleop estop: publish an emergency stop (or its release) on teleop/<id>/estop.

Message (slave/safety.py): one msgpack map ``{"v": 1, "k": "estop", "on": true|false, "who": str}``.
The slave comes to rest (ramped at its --rest-decel) and stays there, discarding commands, until a
release (``--release``, "on": false); the master stops commanding meanwhile and re-anchors on the
slave afterwards. The command waits (up to --timeout) until the slave's liveliness token is seen, so
that the message has a route, then publishes it --repeat times (idempotent: the state is latched) and
exits 0, or 1 if the slave was not seen (the message is published anyway). Who may publish is the
transport's access control (TLS/ACL, common/transport.py); ``who`` (default user@host) is logged by
master and slave in their reports (``estop_events``). A process started after the e-stop was
published does not see it: publish it again.
"""

from __future__ import annotations

import argparse
import getpass
import socket
import sys
import time

from common.transport import add_zenoh_arguments

HELP = "emergency stop: the slave rests and stays at rest, the master stops commanding (--release to undo)"
EXAMPLE = "teleop estop --experiment lab1 --connect tcp/127.0.0.1:7447"


def configure(p: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(p, default_mode="peer")
    p.add_argument("--release", action="store_true", help="release the emergency stop")
    p.add_argument("--who", default=None, help="operator name recorded by the processes (default user@host)")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S",
                   help="wait this long for the slave's token before publishing (default 3)")
    p.add_argument("--repeat", type=int, default=5, help="publish this many times, 20 ms apart (default 5)")


def run(args: argparse.Namespace) -> int:
    import zenoh

    from common.commands.alive import token_present
    from common.transport import Keys, config_from_args
    from slave.safety import encode_estop, estop_key

    try:
        who = args.who or f"{getpass.getuser()}@{socket.gethostname()}"
    except Exception:
        who = "unknown"
    keys = Keys(args.experiment)
    session = zenoh.open(config_from_args(args))
    try:
        seen = token_present(session, keys.alive("slave"), max(0.05, args.timeout))
        time.sleep(0.1)  # let the subscribers' declarations reach this session
        pub = session.declare_publisher(estop_key(args.experiment), congestion_control=zenoh.CongestionControl.BLOCK,
                                        express=True)
        data = encode_estop(not args.release, who)
        for i in range(max(1, args.repeat)):
            pub.put(data)
            time.sleep(0.02)
        time.sleep(0.05)
        pub.undeclare()
    finally:
        session.close()
    what = "released" if args.release else "ON"
    print(f"teleop estop: {what} on teleop/{args.experiment}/estop by {who}"
          + ("" if seen else " (slave not seen: it may not have received it)"), file=sys.stderr)
    return 0 if seen else 1
