"""Connect to a running teleop-mfc system, print the slave's state, then engage its emergency stop.

In the style of zenoh-python's examples (z_sub.py, z_put.py): arguments, a session, a subscriber, prints, a
clean close. The slave publishes its state every tick on ``teleop/<id>/raw/state``; each message is decoded
with the project's codec (``common.codec.Decoder``: a ``StateMessage``, or None for a message it refuses).
After ``--count`` printed states the script puts an engage (``common.codec.encode_latch("engage")``) on
``teleop/<id>/estop/engage/<station>`` (``common.transport.keys.Keys.latch``) every 0.1 s until the slave's state
says it latched (latch 1), then exits 0; 1 if that is not seen within ``--timeout``. Release with
``teleop estop --release`` and re-arm with ``teleop arm`` (docs/safety.md).

    teleop demo paper-contact-sine --duration 30      # prints its relay's endpoint, e.g. tcp/127.0.0.1:PORT
    python examples/estop_client.py --experiment ID --connect tcp/127.0.0.1:PORT
"""

from __future__ import annotations

import argparse
import time

import zenoh

from common.codec import Decoder, encode_latch
from common.messages import LATCH_NAMES
from common.transport.args import add_zenoh_arguments, config_from_args
from common.transport.keys import Keys

MODES = {0: "follow", 1: "stop", 2: "hold", 3: "torque off"}
LATCHES = LATCH_NAMES


def main() -> int:
    parser = argparse.ArgumentParser(prog="estop_client", description="print the slave's state, engage the e-stop")
    add_zenoh_arguments(parser, default_mode="peer")
    parser.add_argument("--station", default="viz",
                        help="the station engaging (the key's last segment; in the default, authenticated mode also "
                             "the identity it logs in as: one of the engage stations, default viz)")
    parser.add_argument("--count", type=int, default=5, help="states to print before engaging (default 5)")
    parser.add_argument("--every", type=int, default=100, help="print every N-th slave tick (default 100)")
    parser.add_argument("--timeout", type=float, default=10.0, help="give up after this long, s (default 10)")
    args = parser.parse_args()
    keys, decoder = Keys(args.experiment), Decoder()
    key = keys.latch("engage", args.station)
    args._identity = args.station  # the default mode authenticates as the station (the router's ACL: its keys)

    print("Opening session...")
    with zenoh.open(config_from_args(args)) as session:
        print(f"Declaring Subscriber on '{keys.raw_state}'...")
        sub = session.declare_subscriber(keys.raw_state)  # a FIFO channel this loop drains
        pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        printed, last_put, deadline = 0, 0.0, time.monotonic() + args.timeout
        while time.monotonic() < deadline:
            sample = sub.try_recv()
            if sample is None:
                time.sleep(0.002)
                continue
            m = decoder.state(sample.payload.to_bytes())
            if m is None:
                continue  # refused by the codec (counted in decoder.dropped)
            if m.state.seq % args.every == 0 or m.latch == 1:
                print(f"slave tick {m.state.seq:7d}  x {m.state.position_m * 1e3:8.3f} mm  "
                      f"v {m.state.velocity_m_per_s * 1e3:8.2f} mm/s  {MODES.get(m.mode, m.mode)}, "
                      f"{LATCHES.get(m.latch, m.latch)}")
                printed += 1
            if m.latch == 1 and last_put:
                print(f"E-stop engaged on '{key}': confirmed by the slave at tick {m.state.seq}")
                break
            if printed >= args.count and time.monotonic() - last_put >= 0.1:
                print(f"Putting an engage on '{key}'...")
                pub.put(encode_latch("engage"))  # idempotent: a repeated engage changes nothing
                last_put = time.monotonic()
        else:
            print(f"No confirmation within {args.timeout} s ({decoder.accepted} states decoded)")
            return 1
        pub.undeclare()
        sub.undeclare()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
