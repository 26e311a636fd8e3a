"""teleop slave: the slave station (slave/station.py) as a real-time Zenoh process.

Per tick k (common.rtloop owns the clock; t_k = k T) the process only moves data between the network and
the station:

    inputs      commands (teleop/<id>/command, or raw/command's relay output), latch messages
                (teleop/<id>/estop/engage|release/<station>, teleop/<id>/arm/<station>): drained from their
                bounded inboxes and decoded (refusals counted, common/transport/decoded.py); the peers'
                liveliness
    station     outputs, row = SlaveStation.tick(k, inputs): the motor (drives/simulated.py) read and written
                through its drive interface, supervision, the control law and, in a bilateral run
                (master.kind = "device"), the environment sensing (the same code the lockstep simulator steps)
    outputs     the state on teleop/<id>/raw/state (teleop/<id>/state with --direct), the environment model
                when one is due on teleop/<id>/raw/model; the telemetry row (:data:`COLUMNS`) to the writer
                thread (slave/process_tick.py: the tick the loop runs)

A tick the loop could not run on time (the process was not scheduled) is not computed afterwards: the
motor ran on under the last current meanwhile, as a real drive's would, and the drive's setpoint
watchdog (``drive.setpoint_watchdog_s``) switches it off if the gap is longer; the series has no row
for it (its ``skipped`` column counts the ticks missed before each row).

The peers are the master's token (teleop/<id>/alive/master) and, unless --direct, the relay's. The
safety latch (e-stop, latched faults, arming) is persisted in --latch-file, so that a restarted slave
comes up as it went down. Safety limits are the scenario's ``[safety]`` table (README, docs/safety.md).
"""

from __future__ import annotations

import argparse
import secrets
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from common.scenario_args import add_scenario_arguments, scenario_from_args
from common.transport.args import add_run_arguments, add_zenoh_arguments
from common.transport.arrivals import ArrivalLog
from slave.station import ROW, slave_station
from common.params.ticks import seconds_to_ticks

if TYPE_CHECKING:  # types only: numpy under the force model is imported when a run starts
    from common.force_estimate import ForceModel
    from common.params import Scenario

HELP = "run the slave (motor simulation, DOB, virtual slave, SMC, safety) as a real-time Zenoh process"
EXAMPLE = "teleop slave paper-contact-sine --experiment demo1 --connect tcp/127.0.0.1:7447"

# The telemetry row: the loop's tick, time and timing, then the station's row (slave/station.py ROW, and
# BILATERAL_ROW in a bilateral run).
LOOP_COLUMNS = ("lateness_s", "compute_s", "skipped")  # skipped: the ticks not run before this row
COLUMNS = ("tick", "time_s", *LOOP_COLUMNS, *ROW)


def _shut_down(station, t_s: float, why: BaseException | None) -> None:
    """The loop ended, whatever ended it (its duration, a stop signal, an exception): current 0 and the drive
    disabled (safe torque off) at once, rather than the last current held until the drive's own setpoint
    watchdog. Said on stderr when an exception ended it, or when the drive could not be disabled."""
    try:
        station.shut_down(t_s)
        said = "drive disabled (current 0)"
    except Exception as e:  # noqa: BLE001 - the drive itself failing: its own watchdog is what is left
        said = f"disabling the drive failed ({type(e).__name__}: {e}); its setpoint watchdog is what is left"
        why = why or e
    if why is not None and not isinstance(why, (KeyboardInterrupt, SystemExit)):
        print(f"teleop slave: the loop ended ({type(why).__name__}: {why}): {said}", file=sys.stderr, flush=True)


def add_latch_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("safety latch (e-stop, arming)")
    g.add_argument("--latch-file", type=Path, metavar="FILE",
                   help="where the e-stop/arming latch is kept across restarts (default "
                        "$XDG_STATE_HOME/teleop/<experiment>.slave-latch.json)")
    from common.security import add_station_arguments

    add_station_arguments(g, engage_default="*")


def configure(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    add_zenoh_arguments(p, identity="slave")
    add_run_arguments(p)
    add_latch_arguments(p)


LATCH_LOCK_WAIT_S = 3.0  # how long a slave waits for the latch file of one that is still shutting down


def _acquire_latch_file(store, wait_s: float = LATCH_LOCK_WAIT_S) -> bool:
    """The latch file's lock (slave/latch_file.py), waited for up to ``wait_s`` (a slave restarted while the one
    before is still shutting down); False, said, if another slave keeps it: two slaves on one latch file would
    each write their state over the other's. Another failure is left to the load (the latch comes up engaged)."""
    import time

    from slave.latch_file import LatchStoreInUse

    deadline = time.monotonic() + wait_s
    while True:
        try:
            store.acquire()
            return True
        except LatchStoreInUse as e:
            if time.monotonic() >= deadline:
                store.close()
                print(f"teleop slave: {e}", file=sys.stderr, flush=True)
                return False
            time.sleep(0.05)
        except OSError:
            return True  # (said by the load, which fails on it too)


def run(args: argparse.Namespace, calibrate: Callable[[Scenario], ForceModel]) -> int:
    """The process; ``calibrate``: the motor's free-motion calibration, called before the loop starts in a
    bilateral run (the launcher's: common/lab/commands/slave.py)."""
    from common.params.faults import refuse_in_real_time
    from common.codec import Decoder, Limits
    from common.rtloop import RealTimeLoop, open_at_helper_priority, tune_process
    from common.security import station_names
    from common.transport.args import config_from_args, start_time_from_args
    from common.transport.endpoint import Endpoint, StopFlag
    from common.transport.keys import Keys, engage_prefix
    from common.transport.outputs import write_run_outputs
    from common.transport.telemetry import TelemetryBatcher
    from slave.latch import SafetyLatch
    from slave.latch_file import FileLatchStore, default_latch_path
    from slave.process_tick import SlaveTick
    from slave.supervisor import SlaveSupervisor

    s = scenario_from_args(args)
    refuse_in_real_time(s.faults, "slave")
    T = s.run.period_s
    ticks = None if args.forever else seconds_to_ticks(args.duration if args.duration else s.run.duration_s, T)
    keys = Keys(args.experiment)
    store = FileLatchStore(args.latch_file or default_latch_path(args.experiment))
    if not _acquire_latch_file(store):
        return 2
    engage = None if args.engage_stations.strip() == "*" else station_names(args.engage_stations)
    latch = SafetyLatch(store, engage, station_names(args.release_stations), station_names(args.arm_stations))
    if store.error is not None:
        print(f"teleop slave: the latch store {store.path} cannot keep the e-stop ({store.error}): the slave stays "
              f"stopped and refuses to arm until it can", file=sys.stderr, flush=True)
    elif latch.restored and latch.blocked:
        print(f"teleop slave: latched at start ({latch.counts()}): `teleop estop --release` if engaged, then "
              f"`teleop arm`", file=sys.stderr, flush=True)
    epoch = 1 + secrets.randbelow((1 << 53) - 2)
    sup = SlaveSupervisor(s, latch, epoch)
    station = slave_station(s, sup, calibrate(s) if s.bilateral else None)  # calibrated first
    tune_process()
    stop = StopFlag().install()
    # The session's threads (they receive the commands, the latch's requests) at the helper priority.
    ep, _ = open_at_helper_priority(lambda: Endpoint("slave", keys, config_from_args(args)))
    try:
        pub = ep.publisher(keys.state if args.direct else keys.raw_state)
        pub_model = ep.publisher(keys.model if args.direct else keys.raw_model) if station.bilateral else None
        pub_tel = ep.telemetry_publisher(keys.telemetry("slave"))
        inbox = ep.channel_inbox(keys.command)
        # both latch keys: one empty check a tick; a flood of releases or arms never pushes out an engage
        latch_inbox = ep.keyed_inbox(keys.latch_all, capacity=256, keep=engage_prefix(keys.prefix))
        peers = ("master",) if args.direct else ("master", "netem")
        watch = ep.watch
        peers_up = watch.flag(peers)  # kept by the liveliness callback: one attribute read per tick
        # The master saturates i_c at the plant's current limit; anything beyond is out of range.
        dec = Decoder(Limits(current_a=s.plant.current_limit_a * (1 + 1e-9)))
        tel = TelemetryBatcher("slave", ("tick", "time_s", *LOOP_COLUMNS, *station.columns()), pub_tel.put,
                               args.batch, keep=args.out is not None, spool_dir=args.out)
        start = start_time_from_args(args.start_at, T, "slave", args.start_file, stop)  # waits with --start-file
        loop = RealTimeLoop(T, start, spin_s=args.spin_us * 1e-6)
        arrivals = ArrivalLog() if args.out is not None else None  # <role>-arrivals.npy, with --out only
        body = SlaveTick(station, dec, keys, inbox, latch_inbox, peers_up, loop, pub.put,
                         pub_model.put if pub_model is not None else None, tel, arrivals, epoch)

        print(f"teleop slave: experiment {args.experiment}, epoch {epoch}, "
              f"{ticks if ticks else 'unbounded'} ticks", file=sys.stderr, flush=True)
        from common.event_reporter import EventReporter

        reporter = EventReporter("slave", sup.log, T)
        reporter.start()
        ended: BaseException | None = None
        try:
            timing = loop.run(body.tick, ticks, stop)  # no skipped=: a tick not run on time is not computed
        except BaseException as e:  # a tick that raised (a drive's read or write, a defect)
            ended = e
            raise
        finally:
            _shut_down(station, (body.last_tick + 1) * T, ended)  # the drive off first, however the loop ended
            reporter.stop()
        tel.flush()
        store.close(release=False)  # (its last writes done; the lock kept until the session is closed)
        summary = {"role": "slave", "scenario": s.name, "resolved_scenario": s.to_dict(),
                   "experiment": args.experiment, "epoch": epoch, "timing": timing.to_dict(),
                   **station.summary(),
                   "states_sent": body.sent, "decode": dec.counts(),
                   "latch_file": {"path": str(store.path), "writes": store.writes, "failures": store.failures,
                                  "errors": store.errors},
                   "transport": {**ep.counts(), "telemetry": tel.counts()},  # oversize drops, failed puts
                   "stopped_by_signal": stop.set, "t0_monotonic_s": loop.t0_s,
                   "t0_unix_s": loop.t0_unix_s(),
                   "peer_events": [list(e) for e in watch.events]}
        if summary["bilateral"] is not None:
            summary["bilateral"]["models_sent"] = body.models_sent
        if arrivals is not None:
            summary["arrivals"] = arrivals.counts()
        write_run_outputs(args, "slave", tel.series(), summary)
        if arrivals is not None:  # after the series and the summary (a stop signal gives the process seconds)
            arrivals.save(args.out / "slave-arrivals.npy")
    finally:
        store.close(release=False)
        ep.close()
        store.unlock()  # a slave restarted on this latch file starts once this one's session is gone
    return 0
