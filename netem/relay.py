"""teleop netem: the delay relay between master and slave, on the simulator's own link profiles.

It subscribes to teleop/<id>/raw/command (forward) and teleop/<id>/raw/state (backward). In the Zenoh
callback each sample gets its link-entry instant (by default the sender's CLOCK_MONOTONIC stamp
``ts``, so that the first hop's latency and jitter are not added to the profile's delay; with
``--link-start receipt`` the relay's receipt time), and the direction's
:class:`netem.profiles.LinkSchedule` (seeded from the scenario's [delay.forward] /
[delay.backward], the same code the lockstep simulator uses, called once per packet in arrival
order) gives its departure time, or loss. The packet goes into a heap (shared under a lock with
the scheduler thread, which is woken only if it becomes the earliest), or, if it is already due and
nothing of its direction is held (a zero-delay profile), is published from the callback at once.
The scheduler (the main thread) republishes the raw bytes, unchanged, on teleop/<id>/command or
teleop/<id>/state at their departure times. Jitter without reordering is
the profile default; ``reorder = true`` in the profile lets packets swap.

Wait: the scheduler sleeps on an event (set by the callbacks) until ``--spin-us`` before the next
departure, then spins. Statistics per direction: received, delivered, dropped, the held delay
(actual departure - arrival) and the departure error (actual - intended departure) of every packet;
published in batches on teleop/<id>/telemetry/netem (columns: direction 0 forward / 1 backward,
arrival_s, intended_delay_s, held_delay_s, error_s; a lost packet is a row with NaN delays) and
written at exit with --out (netem.parquet, netem.json).
"""

from __future__ import annotations

import argparse
import heapq

import msgpack
import json
import sys
import threading
import time

from common.commands.scenario_args import add_scenario_arguments, scenario_from_args
from common.transport import add_run_arguments, add_zenoh_arguments

HELP = "run the delay relay (netem): hold each packet for its profile delay and republish it"
EXAMPLE = "teleop netem paper-contact-sine-variable --experiment demo1 --listen tcp/127.0.0.1:7447"

COLUMNS = ("direction", "arrival_s", "intended_delay_s", "held_delay_s", "error_s")
NAN = float("nan")
DIRECTIONS = ("forward", "backward")


def configure(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    add_zenoh_arguments(p)
    add_run_arguments(p, relay=True)
    p.add_argument("--spin-us", type=float, default=150.0, help="spin this long before each departure (us)")
    p.add_argument("--batch", type=int, default=200, help="statistics batch size in packets (default 200)")
    p.add_argument("--nice", type=int, default=0, help="change the process' nice value by this much (e.g. -5)")
    p.add_argument("--link-start", choices=("send", "receipt"), default="send",
                   help="the instant a packet enters the link: 'send' = the sender's CLOCK_MONOTONIC stamp ts "
                        "(same host only; falls back to receipt if ts is not within the last 50 ms), "
                        "'receipt' = when the relay received it (default: send)")


def departures(schedule, arrival_s: float) -> list[float]:
    """The profile's departure time(s) of one packet: [] if lost (a list, in case a profile duplicates)."""
    d = schedule.depart(arrival_s)
    if d is None:
        return []
    if isinstance(d, (int, float)):
        return [float(d)]
    return [float(x) for x in d]


def _summary(rows: list[tuple], direction: int) -> dict:
    import numpy as np

    sel = [r for r in rows if r[0] == direction and r[2] == r[2]]  # delivered (lost rows carry NaN)
    if not sel:
        return {"delivered": 0}
    a = np.asarray(sel, dtype=np.float64)
    held, err, intended = a[:, 3], a[:, 4], a[:, 2]
    pct = lambda x, q: float(np.percentile(x, q))  # noqa: E731
    return {"delivered": int(a.shape[0]),
            "intended_delay_mean_s": float(intended.mean()), "held_delay_mean_s": float(held.mean()),
            "held_delay_p50_s": pct(held, 50), "held_delay_p99_s": pct(held, 99),
            "held_minus_intended_p50_s": pct(held - intended, 50),
            "error_p50_s": pct(err, 50), "error_p99_s": pct(err, 99), "error_max_s": float(err.max()),
            "error_min_s": float(err.min())}


def run(args: argparse.Namespace) -> int:
    from common.codec import encode_telemetry
    from common.rtloop import cpu_seconds, tune_process
    from common.transport import Endpoint, Keys, StopFlag, config_from_args, write_json
    from netem.profiles import LinkSchedule

    s = scenario_from_args(args)
    tune_process()
    if args.nice:
        import os

        try:
            os.nice(args.nice)  # negative: ahead of the master and slave loops (needs the privilege)
        except OSError as e:
            print(f"teleop netem: --nice {args.nice} refused ({e}); running at the default priority", file=sys.stderr)
    stop = StopFlag().install()
    keys = Keys(args.experiment)
    ep = Endpoint("netem", keys, config_from_args(args), watch=False)
    try:
        wake = threading.Event()
        lock = threading.Lock()
        clock = time.perf_counter
        pubs = (ep.publisher(keys.command), ep.publisher(keys.state))
        puts = (pubs[0].put, pubs[1].put)
        pub_tel = ep.publisher(keys.telemetry("netem"), express=False)
        schedules = (LinkSchedule(s.delay.forward), LinkSchedule(s.delay.backward))
        received = [0, 0]
        dropped = [0, 0]
        delivered = [0, 0]
        pending = [0, 0]
        clock_fallbacks = [0, 0]
        use_send_clock = args.link_start == "send"
        heap: list = []
        seq = [0]
        rows: list[tuple] = []
        batch: list[tuple] = []
        head = [float("inf")]  # departure the scheduler is waiting for

        def make_callback(d: int):
            sched = schedules[d]
            put = puts[d]

            def on_sample(sample) -> None:
                # Zenoh thread: stamp, ask the profile, then either publish at once (due now and nothing of
                # this direction held: zero-delay fast path, order kept) or hand it to the scheduler.
                t_recv = clock()
                data = sample.payload.to_bytes()
                received[d] += 1
                t_arr = t_recv
                if use_send_clock:  # the link starts at the sender: ts is its CLOCK_MONOTONIC at encode
                    try:
                        ts = msgpack.unpackb(data).get("ts")
                        if type(ts) is float and t_recv - 0.05 <= ts <= t_recv:
                            t_arr = ts
                        else:
                            clock_fallbacks[d] += 1
                    except Exception:
                        clock_fallbacks[d] += 1
                deps = departures(sched, t_arr)
                if not deps:
                    dropped[d] += 1
                    batch.append((d, t_arr, NAN, NAN, NAN))  # lost: a row with NaN delays
                    return
                with lock:
                    if pending[d] == 0 and len(deps) == 1 and deps[0] <= t_arr:
                        fast = True
                    else:
                        fast = False
                        for dep in deps:
                            seq[0] += 1
                            heapq.heappush(heap, (dep, seq[0], d, t_arr, data))
                            pending[d] += 1
                        if heap[0][0] < head[0]:
                            wake.set()
                if fast:
                    put(data)
                    t_out = clock()
                    delivered[d] += 1
                    batch.append((d, t_arr, deps[0] - t_arr, t_out - t_arr, t_out - deps[0]))

            return on_sample

        ep.subscribe_callback(keys.raw_command, make_callback(0))
        ep.subscribe_callback(keys.raw_state, make_callback(1))
        n_batches = 0
        spin = args.spin_us * 1e-6
        t_start, cpu_start = clock(), cpu_seconds()
        t_end = t_start + args.duration if args.duration else float("inf")
        print(f"teleop netem: experiment {args.experiment}, forward {s.delay.forward.kind} "
              f"{s.delay.forward.base_s * 1e3:g} ms, backward {s.delay.backward.kind} {s.delay.backward.base_s * 1e3:g} ms",
              file=sys.stderr, flush=True)
        measuring = False
        while not stop.set:
            now = clock()
            if not measuring and (received[0] or received[1]):  # CPU and wall from the first packet on
                measuring = True
                t_start, cpu_start = now, cpu_seconds()
            while True:  # publish everything due
                with lock:
                    if not heap or heap[0][0] > now:
                        nxt = heap[0][0] if heap else float("inf")
                        head[0] = nxt
                        wake.clear()
                        break
                    dep, _c, d, t_arr, data = heapq.heappop(heap)
                    pending[d] -= 1
                puts[d](data)
                t_out = clock()
                delivered[d] += 1
                batch.append((d, t_arr, dep - t_arr, t_out - t_arr, t_out - dep))
                now = t_out
            if len(batch) >= args.batch:
                out, batch = batch, []
                cols = {name: [r[i] for r in out] for i, name in enumerate(COLUMNS)}
                try:
                    pub_tel.put(encode_telemetry("netem", n_batches, len(rows), cols))
                except Exception:
                    pass
                n_batches += 1
                rows.extend(out)
            if now >= t_end:
                break
            # Wait for the next departure: sleep (woken early if a new packet becomes the head), then spin.
            target = min(nxt, t_end)
            rem = target - clock()
            if rem > spin:
                wake.wait(min(rem - spin, 0.05))
            else:
                while clock() < target:
                    pass
        rows.extend(batch)
        wall = clock() - t_start
        summary = {"cpu_percent": 100.0 * (cpu_seconds() - cpu_start) / max(wall, 1e-9), "wall_s": wall,"role": "netem", "scenario": s.name, "experiment": args.experiment,
                   "profiles": {"forward": s.to_dict()["delay"]["forward"], "backward": s.to_dict()["delay"]["backward"]},
                   "stopped_by_signal": stop.set}
        for d, name in enumerate(DIRECTIONS):
            summary[name] = {"received": received[d], "dropped": dropped[d], "held_at_exit": pending[d],
                             "link_start_fallbacks": clock_fallbacks[d],
                             **_summary(rows, d)}
        import numpy as np

        errs = np.asarray([r[4] for r in rows if r[4] == r[4]])
        summary["delay_error_p99_s"] = float(np.percentile(errs, 99)) if errs.size else float("nan")
        summary["delay_error_max_s"] = float(errs.max()) if errs.size else float("nan")
        if args.out:
            from common.timeseries import write_series

            data = np.asarray(rows, dtype=np.float64).reshape(-1, len(COLUMNS))
            write_series(args.out / "netem.parquet", {c: data[:, i].copy() for i, c in enumerate(COLUMNS)},
                         {"summary": summary})
            write_json(args.out / "netem.json", summary)
        if not args.quiet:
            print(json.dumps({k: summary[k] for k in ("forward", "backward", "delay_error_p99_s")}), file=sys.stderr)
    finally:
        ep.close()
    return 0
