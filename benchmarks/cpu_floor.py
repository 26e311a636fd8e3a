"""The two CPU floors of ``teleop bench cpu``, one process each, run as ``python -m benchmarks.cpu_floor``.

- ``bare``: :class:`common.rtloop.RealTimeLoop` at 1 kHz with an empty body, set up as the master and slave
  set themselves up (:func:`common.rtloop.tune_process`, SCHED_FIFO where allowed, the default spin);
- ``zenoh``: the same loop, and per tick one 200-byte put and a drain of one subscriber that receives the
  partner's 200-byte put of each tick: two such processes, peers on loopback (one listens, the other connects),
  with the project's session config and QoS (common.transport: the command and state keys, a channel inbox as the
  master's and the slave's loops drain theirs).

Each waits for ``--start-at`` (a shared CLOCK_REALTIME instant, so that two peers are linked before tick 0), runs
``--ticks`` ticks and prints one JSON line: its loop's timing (lateness p99, skipped ticks), the process's and
its threads' CPU between the first tick run and the last (benchmarks.proc_cpu), and for ``zenoh`` the samples it
received (none received is an error: a floor of a link that did not carry anything is no floor).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

PAYLOAD_BYTES = 200


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.cpu_floor")
    p.add_argument("kind", choices=("bare", "zenoh"))
    p.add_argument("--ticks", type=int, required=True)
    p.add_argument("--start-at", type=float, required=True, help="CLOCK_REALTIME instant of tick 0")
    p.add_argument("--listen", action="append", default=[])
    p.add_argument("--connect", action="append", default=[])
    p.add_argument("--side", choices=("a", "b"), default="a", help="zenoh: a puts commands, b states")
    p.add_argument("--experiment", default=f"cpu-floor-{os.getpid()}")
    a = p.parse_args(argv)

    from benchmarks.proc_cpu import snapshot, usage
    from common.rtloop import RealTimeLoop, tune_process
    from common.transport.args import start_time_from_args

    ep = inbox = pub = None
    if a.kind == "zenoh":
        from common.transport.config import make_config
        from common.transport.endpoint import Endpoint
        from common.transport.keys import Keys

        keys = Keys(a.experiment)
        ep = Endpoint(f"floor-{a.side}", keys, make_config("peer", a.listen, a.connect, warn=False), watch=False)
        put_key, sub_key = (keys.raw_command, keys.state) if a.side == "a" else (keys.state, keys.raw_command)
        pub = ep.publisher(put_key)
        inbox = ep.channel_inbox(sub_key)
    payload = bytes(PAYLOAD_BYTES)
    received = 0
    tune_process()
    loop = RealTimeLoop(1e-3, start_time_from_args(a.start_at))
    marks = {}

    def body(k: int) -> None:
        nonlocal received
        if inbox is not None:
            received += len(inbox.drain())
            pub.put(payload)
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
    if a.kind == "zenoh" and received == 0:
        print("cpu_floor: the zenoh floor received nothing from its partner", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
