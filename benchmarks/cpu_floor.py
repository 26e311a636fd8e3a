"""The two CPU floors of ``teleop bench cpu``, one process each, run as ``python -m benchmarks.cpu_floor``.

- ``bare``: :class:`common.rtloop.RealTimeLoop` at 1 kHz with an empty body, set up as the master and slave
  set themselves up (:func:`common.rtloop.tune_process`, SCHED_FIFO where allowed, the default spin);
- ``zenoh``: the same loop, and per tick one 200-byte put and a drain of one subscriber that receives the
  partner's 200-byte put of each tick: two such processes, peers on loopback (one listens, the other connects),
  with the project's session config and QoS (common.transport: the command and state keys, a channel inbox as the
  master's and the slave's loops drain theirs);
- ``relay``: the least a relay does, as a floor for the relay: the same loop, and per tick every sample its two
  subscribers' rings hold (raw/command, raw/state: the relay's polled rings, netem.scheduler) republished at once
  on command and state with the relay's QoS (not express). Its partners are two ``zenoh`` sides, ``a`` as
  above (puts commands, subscribes states) and ``b`` with ``--through-relay`` (puts raw states, subscribes
  commands), so that it carries the relay's traffic: two streams in, two out, 1 kHz each.

Each sets up, says it is ready and waits for its tick-0 instant in ``--start-file`` (common.transport.args.
wait_for_start: the parent writes it once every process of the floor is ready, so that they are linked before
tick 0 however long a loaded machine takes to start them), runs
``--ticks`` ticks and prints one JSON line: its loop's timing (lateness p99, skipped ticks), the process's and
its threads' CPU between the first tick run and the last (benchmarks.proc_cpu), and for ``zenoh`` the samples it
received (none received is an error: a floor of a link that did not carry anything is no floor).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

PAYLOAD_BYTES = 200


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.cpu_floor")
    p.add_argument("kind", choices=("bare", "zenoh", "relay"))
    p.add_argument("--ticks", type=int, required=True)
    p.add_argument("--start-file", type=Path, required=True, help="the tick-0 instants, written once all are ready")
    p.add_argument("--role", required=True, help="this process's name in --start-file")
    p.add_argument("--listen", action="append", default=[])
    p.add_argument("--connect", action="append", default=[])
    p.add_argument("--side", choices=("a", "b"), default="a", help="zenoh: a puts commands, b states")
    p.add_argument("--through-relay", action="store_true",
                   help="zenoh side b: put raw states and subscribe the commands a relay floor republishes")
    p.add_argument("--experiment", default=f"cpu-floor-{os.getpid()}")
    p.add_argument("--mode", choices=("peer", "client"), default="peer",
                   help="client: through a router, as the default demo's processes are")
    a = p.parse_args(argv)

    from benchmarks.proc_cpu import snapshot, usage
    from common.rtloop import RealTimeLoop, tune_process
    from common.transport.args import start_time_from_args

    ep = inbox = pub = None
    rings: list = []
    if a.kind != "bare":
        from common.transport.config import make_config
        from common.transport.endpoint import Endpoint
        from common.transport.keys import Keys

        keys = Keys(a.experiment)
        ep = Endpoint(f"floor-{a.kind}-{a.side}", keys, make_config(a.mode, a.listen, a.connect, warn=False), watch=False)
    if a.kind == "zenoh":
        if a.side == "a":
            put_key, sub_key = keys.raw_command, keys.state
        else:
            put_key, sub_key = (keys.raw_state, keys.command) if a.through_relay else (keys.state, keys.raw_command)
        pub = ep.publisher(put_key)
        inbox = ep.channel_inbox(sub_key)
    elif a.kind == "relay":
        from netem.scheduler import RING_CAPACITY

        for sub_key, put_key in ((keys.raw_command, keys.command), (keys.raw_state, keys.state)):
            rings.append((ep.ring_subscriber(sub_key, RING_CAPACITY).try_recv,
                          ep.publisher(put_key, express=False).put))
    payload = bytes(PAYLOAD_BYTES)
    received = 0
    tune_process()
    loop = RealTimeLoop(1e-3, start_time_from_args(None, 1e-3, a.role, a.start_file))
    marks = {}

    def body(k: int) -> None:
        nonlocal received
        if inbox is not None:
            received += len(inbox.drain())
            pub.put(payload)
        for try_recv, put in rings:
            while (sample := try_recv()) is not None:
                put(sample.payload.to_bytes())
                received += 1
        if not marks:  # the first tick run (tick 0, unless a late start skipped it)
            marks["first"] = snapshot(os.getpid())

    stats = loop.run(body, ticks=a.ticks)
    last = snapshot(os.getpid())
    out = {"kind": a.kind, "side": a.side, "ticks": stats.ticks, "skipped": stats.skipped,
           "lateness_p50_s": stats.lateness_p50_s, "lateness_p99_s": stats.lateness_p99_s,
           "compute_p50_s": stats.compute_p50_s, "compute_p99_s": stats.compute_p99_s,
           "sched_fifo": stats.sched_fifo, "cpu": usage(marks["first"], last), "received": received}
    if ep is not None:
        ep.close()
    print(json.dumps(out), flush=True)
    if a.kind != "bare" and received == 0:
        print(f"cpu_floor: the {a.kind} floor received nothing from its partner", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
