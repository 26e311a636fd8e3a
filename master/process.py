"""teleop master: the master (reference, CDOB, PD, nominal model, supervision) as a real-time Zenoh process.

Per tick k (common.rtloop owns the clock), exactly as common.lockstep steps it:

    latch messages (teleop/<id>/estop/engage|release/<station>, teleop/<id>/arm/<station>) -> supervisor
    slave states (teleop/<id>/state) -> decode (refusals counted) -> supervisor
    command = supervisor.update(k, peers)      master/supervisor.py: link, anchoring, e-stop, acceptance
    when commanding: publish it on teleop/<id>/raw/command (teleop/<id>/command with --direct); telemetry row

The master's models are pure functions of time (its reference is a script), so ticks the loop could not
run on time are computed late under the skip policy and published stamped with their deadlines: the
relay takes the stamp as the link entry, so a stall shorter than the link's delay costs the slave
nothing.

Bilateral runs (master.kind = "device", master/haptic.py): the process hosts the master device (the
simulated second motor behind the drive interface, with the operator's hand as its load) and reads and
writes it as the slave does its motor:

    environment models (teleop/<id>/model) -> decode -> supervisor.model()
    feedback = device.read(t_k); side.sense(k, x_e); command = supervisor.update(k, peers)
    device.write(t_k, side.control(commanding and no e-stop), enabled)

A tick the loop could not run on time is then not computed afterwards (nobody measured the device at
that instant): the device ran on under the held current (its drive's setpoint watchdog switches it off
after drive.setpoint_watchdog_s; the master resets the fault when it runs again), and the node advances
its nominal model over the ticks not run. The device's force model comes from its free-motion
calibration (common/calibration.py), computed before the loop starts. Each run draws a random epoch (carried by every command): a restarted master is recognised
by the slave, and its predecessor's packets still in flight are dropped.
"""

from __future__ import annotations

import argparse
import dataclasses
import secrets
import sys

from common.commands.scenario_args import add_scenario_arguments, scenario_from_args
from common.transport import add_run_arguments, add_zenoh_arguments

HELP = "run the master (reference, CDOB, PD, nominal model) as a real-time Zenoh process"
EXAMPLE = "teleop master paper-contact-sine --experiment demo1 --connect tcp/127.0.0.1:7447"

COLUMNS = ("tick", "time_s", "x_master", "x_estimate", "v_estimate", "x_model", "v_model", "i_command",
           "delay_backward", "linked", "lateness_s", "compute_s", "skipped", "estop", "rejected", "slave_mode",
           "slave_latch")


def configure(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    add_zenoh_arguments(p, identity="master")
    add_run_arguments(p)
    p.add_argument("--also-direct", action="store_true",
                   help="also publish every command on teleop/<id>/direct/command (relay-vs-direct latency probe)")
    p.add_argument("--arm-stations", default="master", metavar="NAMES",
                   help="stations whose arm ends an e-stop hold of the commanding (default master)")


def run(args: argparse.Namespace) -> int:
    from common.params_faults import refuse_in_real_time
    from common.codec import Decoder, Limits, encode_command
    from common.sim_columns import BILATERAL_MASTER_COLUMNS
    from common.rtloop import RealTimeLoop, SendStamp, tune_process
    from common.transport import (Endpoint, Keys, StopFlag, TelemetryBatcher, config_from_args,
                                  start_time_from_args, write_run_outputs)
    from master.supervisor import MasterSupervisor

    s = scenario_from_args(args)
    refuse_in_real_time(s.faults, "master")
    T = s.run.period_s
    ticks = None if args.forever else int(round((args.duration if args.duration else s.run.duration_s) / T))
    epoch = 1 + secrets.randbelow((1 << 53) - 2)
    from common.security import station_names

    sup = MasterSupervisor(s, epoch, station_names(args.arm_stations))
    node = sup.node
    haptic = device = operator = device_model = None
    if s.bilateral:  # the device's force model first (two free-motion runs in simulation, ~0.25 s)
        from common.calibration import device_force_model
        from master.haptic import HapticSide, device_drive

        device_model = device_force_model(s)
        device, operator = device_drive(s)
        haptic = HapticSide(s, device_model)
        haptic.attach(sup)
    tune_process()
    stop = StopFlag().install()
    keys = Keys(args.experiment)
    ep = Endpoint("master", keys, config_from_args(args))
    try:
        pub = ep.publisher(keys.command if args.direct else keys.raw_command)
        pub_direct = ep.publisher(f"{keys.prefix}/direct/command") if args.also_direct else None
        pub_tel = ep.telemetry_publisher(keys.telemetry("master"))
        inbox = ep.channel_inbox(keys.state)
        model_inbox = ep.channel_inbox(keys.model, capacity=1024) if haptic is not None else None
        latch_inboxes = [ep.channel_inbox(k, capacity=256) for k in keys.latch_all]
        peers = ("slave",) if args.direct else ("slave", "netem")
        watch = ep.watch
        dec = Decoder(Limits(current_a=1000.0))
        tel = TelemetryBatcher("master", COLUMNS + (BILATERAL_MASTER_COLUMNS if haptic is not None else ()),
                               pub_tel.put, args.batch, keep=args.out is not None, spool_dir=args.out)
        loop = RealTimeLoop(T, start_time_from_args(args.start_at, T, "master"), spin_s=args.spin_us * 1e-6)
        stamp = SendStamp(loop)
        put, put_direct, add, decode = pub.put, (pub_direct.put if pub_direct else None), tel.add, dec.state
        gate = sup.gate
        nan = float("nan")
        device_faults = [0]

        def body(k: int, live: bool = True) -> None:
            for li in latch_inboxes:
                for key, data in li.drain_keyed():
                    kind, station = keys.parse_latch(key) or ("", "")
                    if kind and dec.latch(data) == kind:
                        getattr(sup, kind)(station)
            for _t, data in inbox.drain():
                msg = decode(data)
                if msg is not None:
                    sup.state(msg)
            if haptic is not None:
                for _t, data in model_inbox.drain():
                    msg = dec.model(data)
                    if msg is not None:
                        sup.model(msg)
                fb = device.read(k * T)
                if fb.fault:  # its setpoint watchdog tripped while this process was not run
                    device.reset_fault()
                    device_faults[0] += 1
                haptic.sense(k, fb.position_m)
                x_device = device.position_m
            model = node.model
            x_model, v_model = model.position_m, model.mean_velocity_m_per_s
            msg = sup.update(k, watch.all_alive(peers), live)
            if haptic is not None:
                enabled = sup.linked and not sup.estop
                device.write(k * T, haptic.control(enabled), enabled)
            if msg is not None:
                # A tick computed late under the skip policy publishes too, stamped with its deadline.
                data = encode_command(msg.n, msg.command, stamp(k, live), epoch)
                put(data)
                if put_direct is not None:
                    put_direct(data)
            db = (k - node.slave_seq) * T if node.slave_seq >= 0 else nan
            row = (k, k * T, node.reference_m, node.estimate_m, node.estimate_m_per_s, x_model, v_model,
                   node.current_a, db, 1.0 if msg is not None else 0.0, loop.last_lateness_s, loop.last_compute_s,
                   0.0 if live else 1.0, 1.0 if sup.estop else 0.0, float(dec.dropped_total + gate.refused),
                   float(sup.slave_mode), float(sup.slave_latch))
            if haptic is not None:
                r = haptic.renderer
                row += (operator.intention.position(k * T), x_device, haptic.position_m, haptic.velocity_m_per_s,
                        haptic.force_n, -device.plant.kt * device.current_a, haptic.hand_force_estimate_n,
                        device.current_a, 1.0 if enabled else 0.0, r.stiffness_n_per_m, r.damping_n_s_per_m,
                        r.wall_position_m, r.budget_j, r.port_energy_j)
            add(row)

        print(f"teleop master: experiment {args.experiment}, epoch {epoch}, "
              f"{ticks if ticks else 'unbounded'} ticks", file=sys.stderr, flush=True)
        from common.event_reporter import EventReporter

        reporter = EventReporter("master", sup.log, T)
        reporter.start()
        try:  # a device master does not compute the ticks it missed (the device was not measured then)
            timing = loop.run(body, ticks, stop, skipped=None if haptic is not None else (lambda j: body(j, False)))
        finally:
            reporter.stop()
        tel.flush()
        sv = sup.summary()
        c = sv["counters"]
        summary = {"role": "master", "scenario": s.name, "resolved_scenario": s.to_dict(), "experiment": args.experiment, "epoch": epoch,
                   "timing": timing.to_dict(), "supervisor": sv,
                   "link": {"links_lost": c["links_lost"], "links_regained": c["links_regained"],
                            "ticks_commanding": c["ticks_commanding"], "states": c["states"],
                            "skipped_stepped": c["skipped_stepped"], "engages": c["engages"],
                            "arms": c["arms"], "stall_masked_ticks": sup.stall.masked},
                   "commands_sent": sup.n, "decode": dec.counts(),
                   "bilateral": None if haptic is None else {
                       "calibration": dataclasses.asdict(device_model), "device_faults": device_faults[0],
                       "device_setpoint_timeouts": device.trips, "models": sv["counters"]["models"],
                       "updates_held": haptic.renderer.updates_held, "feedback_mode": s.feedback.mode},
                   "transport": {**ep.counts(), "telemetry": tel.counts()},  # oversize drops, failed puts
                   "stopped_by_signal": stop.set, "t0_monotonic_s": loop.t0_s,
                   "peer_events": [list(e) for e in watch.events]}
        write_run_outputs(args, "master", tel.series(), summary)
    finally:
        ep.close()
    return 0
