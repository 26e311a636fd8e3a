"""teleop netem: the delay relay between master and slave, on the simulator's own link profiles.

It subscribes to teleop/<id>/raw/command (forward), teleop/<id>/raw/state and, in a bilateral run,
teleop/<id>/raw/model (backward: the environment model shares the backward profile and packet stream, as
in the simulator) and republishes each packet, unchanged, on teleop/<id>/command, teleop/<id>/state or
teleop/<id>/model at the departure time(s) that the
direction's :class:`netem.profiles.LinkSchedule` gives it (seeded from the scenario's [delay.forward] /
[delay.backward], or ``--forward SPEC`` / ``--backward SPEC`` in the one-line syntax of
:func:`netem.profile_spec.parse_profile_spec`; the code the lockstep simulator uses, called once per packet in
arrival order), or drops it. A :class:`Relay` is three parts, each in its own module and thread:

    netem.scheduler.PacketScheduler      the packet path: the subscribers' rings polled, link entry (the sender's
                                         CLOCK_MONOTONIC stamp ts, or with ``--link-start receipt`` the relay's
                                         receipt when polled), departures, a heap, republishing on time (the main
                                         thread, SCHED_FIFO when allowed)
    netem.control_server.ControlServer   ``teleop netem set | status`` (netem.control is the client): requests
                                         answered apart from the packet path, in bounded time; a new profile is
                                         swapped in between two packets, its schedule starting afresh (its seed,
                                         its first packet at index 0 of its own stream; with reorder off its
                                         departures are kept no earlier than the previous profile's last)
    netem.spool.RecordSpool              every packet's record row, spooled crash-safe to ``--out``, the recent
                                         ones kept for ``status``, published as telemetry

Bounds (netem.limits, common.transport.keys): every profile's delays <= 10 s and probabilities in [0, 1]; a
packet larger than the control payload bound (1 kB) is dropped and counted (``oversize``) before it is
looked at; at most netem.scheduler.MAX_HELD packets held per direction (``overflow``); traces only by name
from the relay's library (netem.trace_library: the shipped traces and ``--trace-dir``).

Records: every packet (every copy) is one row: direction (0 forward, 1 backward), index (packet number in
arrival order, per direction, across profile switches), profile (0 = the starting one, +1 per ``set``),
arrival_s (link entry, CLOCK_MONOTONIC), delay_s (the profile's draw), intended_departure_s (the schedule's
departure; NaN if dropped), actual_departure_s (the relay's clock right after the republishing put; NaN if
dropped or still held at exit) and fate (delivered | dropped | duplicated, the extra copy). With ``--out
DIR``: ``netem-packets.csv`` has every row in (direction, index) order; ``netem.parquet`` the departed and
dropped ones with, in addition, the columns of the telemetry; ``netem.json`` the summary. While it runs the
rows are spooled to ``DIR/netem.rows``: a killed relay leaves them (``teleop recover DIR``).

Statistics per direction: received, delivered, dropped, duplicated, the held delay (actual departure -
arrival) and the departure error (actual - intended departure) of every packet; published in batches on
teleop/<id>/telemetry/netem (columns: direction 0 forward / 1 backward, arrival_s, intended_delay_s,
held_delay_s, error_s; a lost packet is a row with NaN delays). docs/relay.md has the whole picture.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path

from common.scenario_args import add_scenario_arguments, scenario_from_args
from common.transport.args import DEFAULT_RELAY_SPIN_US, SPIN_US_REASON, add_run_arguments, add_zenoh_arguments, bounded
from netem.control import run_client
from netem.records import write_records
from netem.scheduler import DIRECTIONS, ROW_FIELDS, Column, Fate

HELP = "run the delay relay (netem), or change / inspect a running one (teleop netem set | status)"
EXAMPLE = ("teleop netem paper-contact-sine-variable --experiment demo1 --listen tcp/127.0.0.1:7447 --out runs/netem\n"
           "  teleop netem paper-contact-sine --forward 'normal base=100ms jitter=10ms reorder=on' "
           "--backward 'pareto base=50ms jitter=5ms seed=2' --listen tcp/127.0.0.1:7447\n"
           "  teleop netem set forward 'uniform base=100ms spread=20ms loss=1% seed=3' "
           "--experiment demo1 --connect tcp/127.0.0.1:7447\n"
           "  teleop netem set both trace trace=wifi-congested.csv --experiment demo1 --connect tcp/127.0.0.1:7447\n"
           "  teleop netem status --experiment demo1 --connect tcp/127.0.0.1:7447")

COLUMNS = ("direction", "arrival_s", "intended_delay_s", "held_delay_s", "error_s")  # telemetry
RECORD_COLUMNS = ROW_FIELDS
CONTROL_WORDS = ("set", "status")


def configure(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    for a in p._actions:  # the first positional doubles as the control verb
        if a.dest == "scenario":
            a.metavar = "SCENARIO_OR_FILE|set|status"
            a.help = (a.help + "; or 'set' (then DIRECTION PROFILE_SPEC) / 'status': control a running relay "
                      "(reach it with --experiment and --connect)")
    p.add_argument("control_args", nargs="*", metavar="ARG",
                   help="after 'set': DIRECTION (forward|backward|both) and the profile, one argument or several "
                        "words, e.g. uniform base=100ms spread=20ms loss=1%% seed=3 (see netem.profile_spec.parse_profile_spec)")
    add_zenoh_arguments(p, identity="netem")
    add_run_arguments(p, relay=True)
    g = p.add_argument_group("relay")
    g.add_argument("--forward", metavar="PROFILE_SPEC",
                   help="forward profile in the one-line syntax, instead of the scenario's [delay.forward]")
    g.add_argument("--backward", metavar="PROFILE_SPEC",
                   help="backward profile in the one-line syntax, instead of the scenario's [delay.backward]")
    g.add_argument("--spin-us", type=bounded(float, 0.0, 900.0, SPIN_US_REASON), default=DEFAULT_RELAY_SPIN_US,
                   help=f"spin this long before each departure (us, default {DEFAULT_RELAY_SPIN_US:g}, at most 900)")
    g.add_argument("--batch", type=bounded(int, 1, 100_000, "packets' records kept before they are handed over"),
                   default=200, help="statistics batch size in packets (default 200)")
    g.add_argument("--nice", type=int, default=0, help="change the process' nice value by this much (e.g. -5)")
    g.add_argument("--link-start", choices=("send", "receipt"), default="send",
                   help="the instant a packet enters the link: 'send' = the sender's CLOCK_MONOTONIC stamp ts "
                        "(same host only; falls back to receipt if ts is not within the last 50 ms), "
                        "'receipt' = when the relay received it (default: send)")
    g.add_argument("--trace-dir", type=Path, action="append", default=[], metavar="DIR",
                   help="also offer the traces DIR/*.csv (regular files, at most 1 MiB each) by name to "
                        "'trace trace=NAME' profiles, from the command line and from teleop netem set (repeatable; "
                        "the shipped traces are always offered)")
    g.add_argument("--status-window", type=bounded(int, 1, 1_000_000, "the statistics keep that many packets' "
                                                   "delays per direction in memory"), default=10_000, metavar="N",
                   help="teleop netem status: delay statistics over the last N packets per direction (default 10000)")
    c = p.add_argument_group("control client (teleop netem set | status)")
    c.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="wait this long for the relay to answer (default 5)")
    c.add_argument("--json", action="store_true", help="print the relay's reply as JSON")


def departures(schedule, arrival_s: float) -> list[float]:
    """The profile's departure time(s) of one packet: [] if lost, two if duplicated."""
    return [float(x) for x in schedule.departures(arrival_s)]


# ----------------------------------------------------------------------------- statistics


def direction_stats(rows, direction: int) -> dict:
    """Delay statistics of one direction from record rows (an (n, 8) float array)."""
    import numpy as np

    a = rows[rows[:, Column.DIRECTION] == direction]
    sent = a[~np.isnan(a[:, Column.ACTUAL])]
    out = {"delivered": int(np.count_nonzero(sent[:, Column.FATE] == Fate.DELIVERED)),
           "duplicated": int(np.count_nonzero(sent[:, Column.FATE] == Fate.DUPLICATED))}
    if not sent.shape[0]:
        return out
    held = sent[:, Column.ACTUAL] - sent[:, Column.ARRIVAL]
    intended = sent[:, Column.INTENDED] - sent[:, Column.ARRIVAL]
    err = sent[:, Column.ACTUAL] - sent[:, Column.INTENDED]
    pct = lambda x, q: float(np.percentile(x, q))  # noqa: E731
    out.update({"intended_delay_mean_s": float(intended.mean()), "held_delay_mean_s": float(held.mean()),
                "held_delay_p50_s": pct(held, 50), "held_delay_p99_s": pct(held, 99),
                "held_minus_intended_p50_s": pct(held - intended, 50),
                "error_p50_s": pct(err, 50), "error_p99_s": pct(err, 99), "error_max_s": float(err.max()),
                "error_min_s": float(err.min())})
    return out


# ----------------------------------------------------------------------------- relay


def run(args: argparse.Namespace) -> int:
    if args.scenario in CONTROL_WORDS:
        return run_client(args)
    if args.control_args:
        print(f"teleop netem: unexpected arguments {args.control_args} (the relay takes one scenario; "
              f"'teleop netem set DIRECTION PROFILE_SPEC' changes a running relay)", file=sys.stderr)
        return 2
    return run_relay(args)


def _with_profiles(s, args):
    from common.params.link import DelayPair
    from netem.profile_spec import parse_profile_spec

    fwd, bwd = s.delay.forward, s.delay.backward
    if args.forward:
        fwd = parse_profile_spec(args.forward, "--forward")
    if args.backward:
        bwd = parse_profile_spec(args.backward, "--backward")
    return dataclasses.replace(s, delay=DelayPair(fwd, bwd))


def _check(params, where: str):  # noqa: D103
    from netem.limits import check_bounds

    return check_bounds(params, where)


class Relay:
    """The relay process: a :class:`~netem.scheduler.PacketScheduler` (packet path), a
    :class:`~netem.control_server.ControlServer` (control plane, its own thread) and a
    :class:`~netem.spool.RecordSpool` (records and telemetry, its own thread), on one zenoh Endpoint."""

    def __init__(self, args: argparse.Namespace, scenario, ep, keys, library):
        from netem.control_server import ControlServer
        from netem.profile_spec import format_profile_spec
        from netem.profiles import LinkSchedule
        from netem.scheduler import PacketScheduler
        from common.transport.keys import payload_limit
        from netem.spool import RecordSpool

        self.args, self.scenario, self.ep, self.keys, self.library = args, scenario, ep, keys, library
        initial = (scenario.delay.forward, scenario.delay.backward)
        pubs = (ep.publisher(keys.command, express=False), ep.publisher(keys.state, express=False))
        pub_model = ep.publisher(keys.model, express=False)
        pub_tel = ep.telemetry_publisher(keys.telemetry("netem"))
        self.spool = RecordSpool(args.out, pub_tel.put, keep_rows=2 * max(1, args.status_window), batch=args.batch,
                                 meta={"experiment": args.experiment, "scenario": scenario.name})
        self.scheduler = PacketScheduler(
            [LinkSchedule(p, record=True) for p in initial], [format_profile_spec(p) for p in initial],
            [p.put for p in pubs], self.spool.add, link_start=args.link_start, spin_s=args.spin_us * 1e-6,
            batch=args.batch, max_payload=payload_limit(keys.raw_command))
        self.control = ControlServer(ep.session, keys, self.scheduler, library, self.status_reply)
        from netem.scheduler import RING_CAPACITY

        # polled by the scheduler thread: no Python callback on zenoh's threads per packet
        for key, d, put in ((keys.raw_command, 0, None), (keys.raw_state, 1, None), (keys.raw_model, 1, pub_model.put)):
            self.scheduler.add_source(d, ep.ring_subscriber(key, RING_CAPACITY).try_recv, put)

    def status_reply(self) -> dict:
        sch, clock = self.scheduler, self.scheduler.clock
        rows = self.spool.recent(2 * max(1, self.args.status_window))
        out = {"experiment": self.args.experiment, "scenario": self.scenario.name,
               "uptime_s": clock() - sch.t_launch, "clock_s": clock(), "traces": self.library.names()}
        for d, name in enumerate(DIRECTIONS):
            st = sch.dirs[d]
            sel = rows[rows[:, Column.DIRECTION] == d][-self.args.status_window:]
            stats = direction_stats(sel, d)
            h = st.history[-1]
            out[name] = {"profile": st.profile, "spec": st.spec, "since_s": clock() - h["applied_at_s"],
                         "first_index": h["first_index"], **sch.counters(d), "window_packets": int(sel.shape[0]),
                         **{k: v for k, v in stats.items() if k not in ("delivered", "duplicated")}}
        return out

    def run(self, stop) -> dict:
        """Run the scheduler in this thread until ``stop()`` or --duration; returns the summary."""
        import numpy as np

        from common.rtloop import cpu_latency_held, cpu_seconds, relay_rt_priority, restore_thread_policy, \
            rt_priority_from_env, set_thread_fifo
        from common.transport.outputs import write_json

        args, sch = self.args, self.scheduler
        sch.cpu = cpu_seconds
        t0, cpu0 = sch.clock(), cpu_seconds()
        t_end = t0 + args.duration if args.duration else math.inf
        print(f"teleop netem: experiment {args.experiment}, forward: {sch.dirs[0].spec}; "
              f"backward: {sch.dirs[1].spec}; traces: {', '.join(self.library.names()) or 'none'}",
              file=sys.stderr, flush=True)
        # The scheduler (this thread) under SCHED_FIFO one below the loops' priority (TELEOP_RT_PRIORITY;
        # common.rtloop.relay_rt_priority says why); Zenoh's threads, started with the session, run at the helper
        # priority below it.
        priority = relay_rt_priority(rt_priority_from_env())
        policy_before = set_thread_fifo(priority)
        try:
            sch.run(stop, t_end)
        finally:
            restore_thread_policy(policy_before)  # writing the outputs under SCHED_FIFO would starve the others
        self.control.close()
        self.spool.close()
        t_start, cpu_start = sch.measure_from or (t0, cpu0)
        wall = sch.clock() - t_start
        finished = self.spool.finished()
        s = self.scenario
        summary = {"cpu_percent": 100.0 * (cpu_seconds() - cpu_start) / max(wall, 1e-9), "wall_s": wall,
                   "cpu_latency_held": cpu_latency_held(), "sched_fifo": policy_before is not None,
                   "rt_priority": priority if policy_before is not None else 0,
                   "role": "netem", "scenario": s.name, "resolved_scenario": s.to_dict(), "experiment": args.experiment,
                   "profiles": {"forward": s.to_dict()["delay"]["forward"], "backward": s.to_dict()["delay"]["backward"]},
                   "profile_history": {DIRECTIONS[d]: sch.dirs[d].history for d in (0, 1)},
                   "control": self.control.counts(), "record": self.spool.counts(), "transport": self.ep.counts(),
                   "stopped_by_signal": bool(stop())}
        for d, name in enumerate(DIRECTIONS):
            c = sch.counters(d)
            summary[name] = {"received": c["received"], "dropped": c["dropped"], "held_at_exit": c["held"],
                             "link_start_fallbacks": c["link_start_fallbacks"], "oversize": c["oversize"],
                             "overflow": c["overflow"], **direction_stats(finished, d)}
        sent = finished[~np.isnan(finished[:, Column.ACTUAL])] if finished.size else finished
        errs = sent[:, Column.ACTUAL] - sent[:, Column.INTENDED] if sent.size else np.zeros(0)
        summary["delay_error_p99_s"] = float(np.percentile(errs, 99)) if errs.size else float("nan")
        summary["delay_error_max_s"] = float(errs.max()) if errs.size else float("nan")
        if args.out:
            write_records(args.out, finished, sch.held_rows(), summary)
            write_json(args.out / "netem.json", summary)
            self.spool.remove()
        return summary


def run_relay(args: argparse.Namespace) -> int:
    from common.params.schema import ScenarioError
    from common.rtloop import open_at_helper_priority, tune_process
    from common.transport.args import config_from_args
    from common.transport.endpoint import Endpoint, StopFlag
    from common.transport.keys import Keys
    from netem.trace_library import TraceLibrary

    library = TraceLibrary(args.trace_dir)  # before the profiles: a trace name of the library is found there
    try:
        s = _with_profiles(scenario_from_args(args), args)
        from common.params.faults import refuse_in_real_time

        refuse_in_real_time(s.faults, "netem")
        _check(s.delay.forward, "delay.forward")
        _check(s.delay.backward, "delay.backward")
    except ScenarioError as e:
        print(f"teleop netem: {e}", file=sys.stderr)
        return 2
    tune_process()
    if args.nice:
        try:
            os.nice(args.nice)  # negative: ahead of the master and slave loops (needs the privilege)
        except OSError as e:
            print(f"teleop netem: --nice {args.nice} refused ({e}); running at the default priority", file=sys.stderr)
    stop = StopFlag().install()
    keys = Keys(args.experiment)
    # The session's threads (they take every packet in, and hand the scheduler's departures out) at the helper
    # priority, below the scheduler.
    ep, _ = open_at_helper_priority(lambda: Endpoint("netem", keys, config_from_args(args), watch=False))
    try:
        relay = Relay(args, s, ep, keys, library)
        summary = relay.run(stop)
        if not args.quiet:
            print(json.dumps({k: summary[k] for k in ("forward", "backward", "delay_error_p99_s")}), file=sys.stderr)
    finally:
        ep.close()
    return 0
