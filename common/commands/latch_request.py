"""Shared by ``teleop estop`` and ``teleop arm``: put one latch message and confirm it from the slave's state.

The message goes on the key of its kind and station (common.transport.Keys.latch): an engage or a
release on ``teleop/<id>/estop/<engage|release>/<station>``, an arm on ``teleop/<id>/arm/<station>``.
The station is ``--station``, else the ``--user`` name, else ``master``; in secure mode the router
lets an identity put only on the keys that end in its own name (in the default mode the station is the
identity the command authenticates as, with the per-user store's password). The command waits (up to --timeout)
for the slave's token so that the message has a route, puts it --repeat times (idempotent), then
watches the slave's state messages until their latch field shows the result: 1 (e-stop engaged)
after an engage, 2 (released, waiting to be re-armed) after a release, 0 (armed) after an arm. Exit
0 when confirmed, 1 when not seen within the timeout (the slave absent, the station refused, or the
router's access control dropped the message).
"""

from __future__ import annotations

import argparse
import sys
import time

from common.transport import add_zenoh_arguments

EXPECTED_LATCH = {"engage": (1,), "release": (2, 0), "arm": (0,)}


def configure_common(p: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(p, default_mode="peer")
    p.add_argument("--station", default=None, metavar="NAME",
                   help="the station this request comes from (default: --user, else master)")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S",
                   help="wait this long for the slave and for its confirmation (default 3)")
    p.add_argument("--repeat", type=int, default=3, help="put the message this many times, 20 ms apart (default 3)")


def station_of(args: argparse.Namespace) -> str:
    from common.transport import check_experiment_id

    name = args.station or getattr(args, "user", None) or "master"
    try:
        return check_experiment_id(name)  # the same rules as a key segment
    except argparse.ArgumentTypeError:
        raise SystemExit(f"teleop: station {name!r}: must be non-empty, without / * $ ? # or spaces") from None


def request(args: argparse.Namespace, kind: str, label: str) -> int:
    import zenoh

    from common.codec import Decoder, encode_latch
    from common.commands.alive import token_present
    from common.transport import Keys, config_from_args

    station = station_of(args)
    args._identity = station  # the default mode authenticates as the station (the ACL: its own keys only)
    keys = Keys(args.experiment)
    key = keys.latch(kind, station)
    expected = EXPECTED_LATCH[kind]
    session = zenoh.open(config_from_args(args))
    seen_latch: list[int] = []
    dec = Decoder()

    def on_state(sample) -> None:
        m = dec.state(sample.payload.to_bytes())
        if m is not None:
            seen_latch.append(m.latch)

    subs = []
    try:
        deadline = time.monotonic() + max(0.05, args.timeout)
        present = token_present(session, keys.alive("slave"), max(0.05, args.timeout))
        for k in (keys.state, keys.raw_state):
            subs.append(session.declare_subscriber(k, on_state))
        time.sleep(0.1)  # let the subscribers' declarations reach this session
        pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        data = encode_latch(kind)
        for _ in range(max(1, args.repeat)):
            pub.put(data)
            time.sleep(0.02)
        n0 = len(seen_latch)
        confirmed = False
        while time.monotonic() < deadline + 1.0:
            if any(x in expected for x in seen_latch[n0:]):
                confirmed = True
                break
            time.sleep(0.02)
        pub.undeclare()
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()
    state = f"latch {seen_latch[-1]}" if seen_latch else "no slave state seen"
    if confirmed:
        print(f"teleop {args.command}: {label} on {key}; confirmed by the slave", file=sys.stderr)
        return 0
    why = "slave not seen" if not present else f"not confirmed by the slave ({state})"
    print(f"teleop {args.command}: {label} put on {key}, {why}", file=sys.stderr)
    return 1
