"""teleop master: the master station (master/station.py) as a real-time Zenoh process.

Per tick k (common.rtloop owns the clock) the process only moves data between the network and the station:

    inputs      slave states (teleop/<id>/state), environment models (teleop/<id>/model, bilateral runs),
                a person's target samples (teleop/<id>/operator/input, with --operator-input),
                latch messages (teleop/<id>/estop/engage|release/<station>, teleop/<id>/arm/<station>):
                drained from their bounded inboxes and decoded (refusals counted, common/transport/decoded.py);
                the peers' liveliness; whether the tick runs on time
    station     command, row = MasterStation.tick(k, inputs): supervision, the master's control law and, in a
                bilateral run, the device read and written through its drive interface (the same code the
                lockstep simulator steps)
    outputs     the command on teleop/<id>/raw/command (teleop/<id>/command with --direct), stamped with the
                clock at encode (a tick computed late: its deadline; common/send_stamp.py); the telemetry row
                (:data:`COLUMNS`) to the writer thread (master/process_tick.py: the tick the loop runs)

The master's models are pure functions of time (its reference is a script), so ticks the loop could not
run on time are computed late under the skip policy and published stamped with their deadlines: the
relay takes the stamp as the link entry, so a stall shorter than the link's delay costs the slave
nothing. A device master (master.kind = "device", master/haptic.py) does not compute a tick it could not
run on time (nobody measured the device at that instant): the device ran on under the held current (its
drive's setpoint watchdog switches it off after drive.setpoint_watchdog_s; the station resets the fault
when it runs again); its series has no row for such a tick, and the next row's ``skipped`` counts them, as
the slave's does. The device's force model comes from its free-motion calibration
(common/lab/calibration.py), computed before the loop starts. Each run draws a random epoch (carried by every
command): a restarted master is recognised by the slave, and its predecessor's packets still in flight are
dropped.
"""

from __future__ import annotations

import argparse
import secrets
import sys
from typing import TYPE_CHECKING, Callable

from common.scenario_args import add_scenario_arguments, scenario_from_args
from common.transport.args import add_run_arguments, add_zenoh_arguments
from common.transport.arrivals import ArrivalLog
from master.station import ROW, master_station
from common.params.ticks import seconds_to_ticks

if TYPE_CHECKING:  # types only: numpy under the force model is imported when a run starts
    from common.force_estimate import ForceModel
    from common.params import Scenario

HELP = "run the master (reference, CDOB, PD, nominal model) as a real-time Zenoh process"
EXAMPLE = "teleop master paper-contact-sine --experiment demo1 --connect tcp/127.0.0.1:7447"

# The telemetry row: the loop's tick, time and timing, then the station's row (master/station.py ROW, and
# BILATERAL_ROW in a bilateral run).
# skipped: 1 on a row computed late under the skip policy (a reference master), the ticks not run before this
# row (a device master, which does not compute them: as the slave's)
LOOP_COLUMNS = ("lateness_s", "compute_s", "skipped")
COLUMNS = ("tick", "time_s", *LOOP_COLUMNS, *ROW)
OPERATOR_INBOX = 256  # operator samples between two ticks (the console sends at most 500/s)


def configure(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    add_zenoh_arguments(p, identity="master")
    add_run_arguments(p)
    p.add_argument("--also-direct", action="store_true",
                   help="also publish every command on teleop/<id>/direct/command (relay-vs-direct latency probe)")
    p.add_argument("--arm-stations", default="master", metavar="NAMES",
                   help="stations whose arm ends an e-stop hold of the commanding (default master)")
    p.add_argument("--release-stations", default="master", metavar="NAMES",
                   help="stations whose release the master takes, as the slave's --release-stations (default "
                        "master): a release from another is refused and counted, as the slave refuses it")
    p.add_argument("--operator-input", action="store_true",
                   help="a person's target from an operator console (teleop console; teleop/<id>/operator/input) "
                        "instead of the scenario's reference or the hand's scripted intention; with --out the "
                        "samples are kept as operator-trace.csv (teleop sim --operator-trace)")


def run(args: argparse.Namespace, calibrate: Callable[[Scenario], ForceModel]) -> int:
    """The process; ``calibrate``: the device's free-motion calibration, called before the loop starts in a
    bilateral run (the launcher's: common/lab/commands/master.py)."""
    from common.params.faults import refuse_in_real_time
    from common.codec import Decoder, Limits
    from common.rtloop import RealTimeLoop, open_at_helper_priority, tune_process
    from common.security import station_names
    from common.transport.args import config_from_args, start_time_from_args
    from common.transport.endpoint import Endpoint, StopFlag
    from common.transport.keys import Keys, engage_prefix
    from common.transport.outputs import write_run_outputs
    from common.transport.telemetry import TelemetryBatcher
    from master.process_tick import MAX_TRACE, MasterTick
    from master.supervisor import MasterSupervisor

    s = scenario_from_args(args)
    refuse_in_real_time(s.faults, "master")
    T = s.run.period_s
    ticks = None if args.forever else seconds_to_ticks(args.duration if args.duration else s.run.duration_s, T)
    epoch = 1 + secrets.randbelow((1 << 53) - 2)
    sup = MasterSupervisor(s, epoch, station_names(args.arm_stations), station_names(args.release_stations))
    live = None
    if args.operator_input:
        from master.operator_input import live_target

        live = live_target(s)
    station = master_station(s, sup, calibrate(s) if s.bilateral else None, live)  # calibrated first
    tune_process()
    stop = StopFlag().install()
    keys = Keys(args.experiment)
    # The session's threads (they receive the slave's state, the operator's samples) at the helper priority.
    ep, _ = open_at_helper_priority(lambda: Endpoint("master", keys, config_from_args(args)))
    try:
        pub = ep.publisher(keys.command if args.direct else keys.raw_command)
        pub_direct = ep.publisher(f"{keys.prefix}/direct/command") if args.also_direct else None
        pub_tel = ep.telemetry_publisher(keys.telemetry("master"))
        inbox = ep.channel_inbox(keys.state)
        model_inbox = ep.channel_inbox(keys.model, capacity=1024) if station.bilateral else None
        # both latch keys: one empty check a tick; a flood of releases or arms never pushes out an engage
        latch_inbox = ep.keyed_inbox(keys.latch_all, capacity=256, keep=engage_prefix(keys.prefix))
        op_inbox = ep.channel_inbox(keys.operator_input, capacity=OPERATOR_INBOX) if live is not None else None
        peers = ("slave",) if args.direct else ("slave", "netem")
        watch = ep.watch
        peers_up = watch.flag(peers)  # kept by the liveliness callback: one attribute read per tick
        dec = Decoder(Limits(current_a=1000.0))
        tel = TelemetryBatcher("master", ("tick", "time_s", *LOOP_COLUMNS, *station.columns()), pub_tel.put,
                               args.batch, keep=args.out is not None, spool_dir=args.out)
        start = start_time_from_args(args.start_at, T, "master", args.start_file, stop)  # waits with --start-file
        loop = RealTimeLoop(T, start, spin_s=args.spin_us * 1e-6)
        arrivals = ArrivalLog() if args.out is not None else None  # <role>-arrivals.npy, with --out only
        body = MasterTick(station, dec, keys, inbox, model_inbox, latch_inbox, op_inbox, peers_up, loop, pub.put,
                          pub_direct.put if pub_direct is not None else None, tel, arrivals, epoch)

        print(f"teleop master: experiment {args.experiment}, epoch {epoch}, "
              f"{ticks if ticks else 'unbounded'} ticks", file=sys.stderr, flush=True)
        from common.event_reporter import EventReporter

        reporter = EventReporter("master", sup.log, T)
        reporter.start()
        try:  # a device master does not compute the ticks it missed (the device was not measured then)
            timing = loop.run(body.tick, ticks, stop, skipped=None if station.bilateral else body.late)
        finally:
            reporter.stop()
        tel.flush()
        summary = {"role": "master", "scenario": s.name, "resolved_scenario": s.to_dict(),
                   "experiment": args.experiment, "epoch": epoch, "timing": timing.to_dict(),
                   **station.summary(),
                   "decode": dec.counts(),
                   "transport": {**ep.counts(), "telemetry": tel.counts()},  # oversize drops, failed puts
                   "stopped_by_signal": stop.set, "t0_monotonic_s": loop.t0_s,
                   "t0_unix_s": loop.t0_unix_s(),
                   "peer_events": [list(e) for e in watch.events]}
        if live is not None:
            summary["operator_trace"] = {"samples": len(body.trace), "truncated": len(body.trace) >= MAX_TRACE}
        if arrivals is not None:
            summary["arrivals"] = arrivals.counts()
        write_run_outputs(args, "master", tel.series(), summary)
        if arrivals is not None:  # after the series and the summary (a stop signal gives the process seconds)
            arrivals.save(args.out / "master-arrivals.npy")
        if live is not None and args.out is not None:
            from master.operator_trace import write_trace

            write_trace(args.out / "operator-trace.csv", body.trace)
    finally:
        ep.close()
    return 0
