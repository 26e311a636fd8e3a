"""teleop slave: the slave (simulated motor, DOB, virtual slave, SMC, supervision) as a real-time Zenoh process.

Per tick k (common.rtloop owns the clock; t_k = k T), exactly as common.lockstep steps it:

    feedback = drive.read(t_k)                      the simulated motor (drives/simulated.py)
    latch messages (teleop/<id>/estop/engage|release/<station>, teleop/<id>/arm/<station>) -> supervisor
    commands (teleop/<id>/command, or raw/command's relay output) -> decode (refusals counted) -> supervisor
    state = supervisor.update(k, feedback, peers)   slave/supervisor.py: acceptance, limits, stops, control
    drive.write(t_k, current, enabled)
    bilateral runs (master.kind = "device"): EnvironmentSensing.update (slave/environment_sensing.py), the
        force estimate with the state, the environment model when due on teleop/<id>/raw/model
    publish state on teleop/<id>/raw/state (teleop/<id>/state with --direct); telemetry row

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
import dataclasses
import secrets
import sys
from pathlib import Path

from common.commands.scenario_args import add_scenario_arguments, scenario_from_args
from common.transport import add_run_arguments, add_zenoh_arguments

HELP = "run the slave (motor simulation, DOB, virtual slave, SMC, safety) as a real-time Zenoh process"
EXAMPLE = "teleop slave paper-contact-sine --experiment demo1 --connect tcp/127.0.0.1:7447"

COLUMNS = ("tick", "time_s", "x_master_delayed", "x_slave", "x_encoder", "x_virtual", "i_command", "u_smc",
           "dob_estimate", "current", "f_env", "delay_forward", "resting", "lateness_s", "compute_s", "skipped",
           "v_slave", "estop", "rejected", "mode", "latch")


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


def run(args: argparse.Namespace) -> int:
    from common.params_faults import refuse_in_real_time
    from common.codec import Decoder, Limits, encode_model, encode_state
    from common.rtloop import RealTimeLoop, SendStamp, tune_process
    from common.transport import (Endpoint, Keys, StopFlag, TelemetryBatcher, config_from_args,
                                  start_time_from_args, write_run_outputs)
    from drives.simulated import SimulatedDrive
    from slave.latch import SafetyLatch
    from slave.latch_file import FileLatchStore, default_latch_path
    from slave.supervisor import SlaveSupervisor

    s = scenario_from_args(args)
    refuse_in_real_time(s.faults, "slave")
    T = s.run.period_s
    ticks = None if args.forever else int(round((args.duration if args.duration else s.run.duration_s) / T))
    keys = Keys(args.experiment)
    store = FileLatchStore(args.latch_file or default_latch_path(args.experiment))
    from common.security import station_names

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
    node = sup.node
    drive = SimulatedDrive(s)
    sensing = None
    if s.bilateral:  # the force model first (two free-motion runs in simulation, ~0.25 s), then the loop
        from common.calibration import slave_force_model
        from slave.environment_sensing import EnvironmentSensing

        force_model = slave_force_model(s)
        sensing = EnvironmentSensing(s, force_model, node.position_encoder_m)
    tune_process()
    stop = StopFlag().install()
    ep = Endpoint("slave", keys, config_from_args(args))
    try:
        pub = ep.publisher(keys.state if args.direct else keys.raw_state)
        pub_model = ep.publisher(keys.model if args.direct else keys.raw_model) if sensing is not None else None
        pub_tel = ep.telemetry_publisher(keys.telemetry("slave"))
        inbox = ep.channel_inbox(keys.command)
        latch_inboxes = [ep.channel_inbox(k, capacity=256) for k in keys.latch_all]
        peers = ("master",) if args.direct else ("master", "netem")
        watch = ep.watch
        # The master saturates i_c at the plant's current limit; anything beyond is out of range.
        dec = Decoder(Limits(current_a=s.plant.current_limit_a * (1 + 1e-9)))
        from common.sim_columns import BILATERAL_SLAVE_COLUMNS  # bilateral runs: the simulator's columns, same order

        tel = TelemetryBatcher("slave", COLUMNS + (BILATERAL_SLAVE_COLUMNS if sensing is not None else ()), pub_tel.put,
                               args.batch, keep=args.out is not None, spool_dir=args.out)
        loop = RealTimeLoop(T, start_time_from_args(args.start_at, T, "slave"), spin_s=args.spin_us * 1e-6)
        stamp = SendStamp(loop)
        put, add, decode, decode_latch = pub.put, tel.add, dec.command, dec.latch
        counters, gate = sup.counters, sup.gate
        sent = [0]
        models_sent = [0]
        last_tick = [-1]
        nan = float("nan")
        wall = drive.plant.env

        def body(k: int) -> None:
            t = k * T
            fb = drive.read(t)
            for li in latch_inboxes:
                for key, data in li.drain_keyed():
                    kind, station = keys.parse_latch(key) or ("", "")
                    if kind and decode_latch(data) == kind:
                        getattr(sup, kind)(station)
            for _t, data in inbox.drain():
                msg = decode(data)
                if msg is not None:
                    sup.command(msg)
            x_slave, v_slave, x_virtual = drive.position_m, drive.velocity_m_per_s, node.virtual.position_m
            st = sup.update(k, fb.position_m, fb.fault, watch.all_alive(peers))
            if sup.reset_drive_fault:
                drive.reset_fault()
            drive.write(t, sup.current_a, sup.drive_enabled)
            lc = sup.latch_code
            est = None
            if sensing is not None:
                est = sensing.update(k, node.position_encoder_m, sup.current_a if sup.drive_enabled else 0.0,
                                     node.virtual.position_m - node.position_encoder_m, node.u_smc_a, node.periods)
                st = st._replace(force_n=sensing.force.force_n)
            put(encode_state(sent[0], st, stamp(k, True), epoch, node.mode, lc))
            sent[0] += 1
            if est is not None:
                pub_model.put(encode_model(models_sent[0], est, stamp(k, True), epoch))
                models_sent[0] += 1
            gap = k - last_tick[0] - 1
            last_tick[0] = k
            df = node.forward_delay_ticks * T if node.forward_delay_ticks >= 0 else nan
            row = (k, t, node.command_reference_m, x_slave, node.position_encoder_m, x_virtual,
                   node.command_current_a, node.u_smc_a, node.dob_estimate_n, node.current_a, drive.environment_force_n,
                   df, 1.0 if sup.resting else 0.0, loop.last_lateness_s, loop.last_compute_s, float(gap), v_slave,
                   1.0 if latch.state.estop else 0.0,
                   float(dec.dropped_total + gate.refused + counters.soft_limit + latch.refused), float(node.mode),
                   float(lc))
            if sensing is not None:
                fe, e = sensing.force, sensing.estimate
                row += (fe.force_n, 1.0 if fe.in_contact else 0.0, e.stiffness_n_per_m, e.damping_n_s_per_m,
                        e.wall_position_m, e.stiffness_std_n_per_m, e.damping_std_n_s_per_m, e.wall_position_std_m,
                        e.residual_std_n, 1.0 if e.converged else 0.0, getattr(wall, "k", nan), getattr(wall, "c", nan),
                        getattr(wall, "wall_m", nan))
            add(row)

        print(f"teleop slave: experiment {args.experiment}, epoch {epoch}, "
              f"{ticks if ticks else 'unbounded'} ticks", file=sys.stderr, flush=True)
        from common.event_reporter import EventReporter

        reporter = EventReporter("slave", sup.log, T)
        reporter.start()
        try:
            timing = loop.run(body, ticks, stop)  # no skipped=: a tick not run on time is not computed
        finally:
            reporter.stop()
        tel.flush()
        store.close()
        sv = sup.summary()
        c = sv["counters"]
        summary = {"role": "slave", "scenario": s.name, "resolved_scenario": s.to_dict(), "experiment": args.experiment, "epoch": epoch,
                   "timing": timing.to_dict(), "supervisor": sv,
                   "link": {"commands": c["commands"], "rests": c["rests"], "rests_link": c["rests"].get("link", 0),
                            "rests_watchdog": c["rests"].get("watchdog", 0), "resumes": c["resumes"],
                            "discarded_blocked": c["discarded_blocked"], "stalls": c["stalls"],
                            "stalled_ticks": c["stalled_ticks"], "longest_stall_ticks": c["longest_stall_ticks"],
                            "drive_faults": c["drive_faults"], "torque_offs": c["torque_offs"],
                            "stall_masked_ticks": sup.stall.masked},
                   "states_sent": sent[0], "decode": dec.counts(),
                   "bilateral": None if sensing is None else {
                       "models_sent": models_sent[0], "calibration": dataclasses.asdict(force_model),
                       "estimator_resets": sensing.estimator.resets,
                       "free_space_corrections": sensing.estimator.free_space_corrections},
                   "drive": {"setpoint_timeouts": drive.trips, "held_ticks": drive.held_ticks,
                             "setpoint_watchdog_s": s.drive.setpoint_watchdog_s},
                   "latch_file": {"path": str(store.path), "writes": store.writes, "errors": store.errors},
                   "transport": {**ep.counts(), "telemetry": tel.counts()},  # oversize drops, failed puts
                   "stopped_by_signal": stop.set, "t0_monotonic_s": loop.t0_s,
                   "peer_events": [list(e) for e in watch.events]}
        write_run_outputs(args, "slave", tel.series(), summary)
    finally:
        store.close()
        ep.close()
    return 0
