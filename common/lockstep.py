"""Lockstep simulator: the master, link and slave code of the real-time processes, stepped in one loop.

Per tick k (t_k = k T), in this order, exactly as the processes do it (master/process.py, slave/process.py):

    master:  states the backward line delivers by t_k -> MasterSupervisor.state();
             command = MasterSupervisor.update(k, peers) -> forward line at t_k (when commanding)
    slave:   feedback = drive.read(t_k);  commands the forward line delivers by t_k -> SlaveSupervisor.command();
             state = SlaveSupervisor.update(k, feedback, peers);  drive.write(t_k, current, enabled)
             -> backward line at t_k

The links are :class:`netem.delay_line.DelayLine` on the profiles of ``netem.profiles``, the same code
the relay uses; the motor is :class:`drives.simulated.SimulatedDrive`. The ``[[faults.events]]`` of
the scenario (common/params_faults.py, common/fault_schedule.py) make things go wrong on schedule:
packets lost, a process crashed or not run for a while (a stalled master computes the missed ticks
when it runs again, as the process's skip policy does; a stalled slave does not, and its motor runs on
under the held current), an e-stop, a forged or replayed command stream, a buggy master. Everything
is deterministic: the same scenario (seeds included) gives bit-identical series. Only floats and
Python's seeded PRNG are involved; no clock, no network.

Bilateral runs (master.kind = "device", issue 12): the master reads and writes its device (a second
simulated motor held by the operator's hand, master/haptic.py) as the slave does its motor,

    master:  states and models the backward line delivers by t_k -> MasterSupervisor.state() / .model();
             feedback = device.read(t_k); HapticSide.sense(k, x_e); command = MasterSupervisor.update(k, ...);
             I_dev = HapticSide.control(linked and no e-stop); device.write(t_k, I_dev, enabled)
    slave:   as above, then EnvironmentSensing.update(k, x_enc, I, e_mf, u_smc) (slave/environment_sensing.py):
             the force estimate goes with the tick's state, the environment model (when due and valid)
             after it on the backward line, as its own packet (the relay forwards its key with the
             backward profile, in the same packet stream)

with the force models of both motors from their free-motion calibration (common/calibration.py, run
once per process and kept). A device master cannot compute ticks it missed (nobody measured the
device then): after a master stall its tick index jumps, and the device ran on under the held current
(the drive's watchdog switches it off after drive.setpoint_watchdog_s). The bilateral columns are
:data:`BILATERAL_COLUMNS`; :attr:`SimResult.bilateral` has common.bilateral_metrics' figures.

Series: one row per tick. On ticks a process did not run its columns are NaN (``slave_ran`` /
``master_ran`` say which); a crashed master's too.
"""

from __future__ import annotations

import dataclasses
import gc
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from common.fault_schedule import FaultSchedule
from common.messages import Command, CommandMessage, ModelMessage, SlaveState, StateMessage
from common.metrics import Metrics, compute_metrics
from common.bilateral_metrics import BilateralMetrics
from common.params import Scenario
from common.sim_columns import (BILATERAL_COLUMNS, BILATERAL_MASTER_COLUMNS, BILATERAL_SLAVE_COLUMNS, COLUMNS,
                                 MASTER_COLUMNS, SLAVE_COLUMNS)
from drives.simulated import SimulatedDrive
from master.supervisor import MasterSupervisor
from netem.delay_line import DelayLine
from slave.supervisor import SlaveSupervisor

SLAVE_EPOCH: Final = 1
_nan: Final = float("nan")
FORGED_EPOCH: Final = 0x5EED_BAD


@dataclass
class SimResult:
    scenario: Scenario
    series: dict[str, np.ndarray]
    metrics: Metrics
    wall_time_s: float
    link_stats: dict[str, int]
    slave: dict  # SlaveSupervisor.summary(): counters, gate, trips, latch, events
    master: dict  # MasterSupervisor.summary() of the last master process
    bilateral: BilateralMetrics | None = None  # master.kind = "device" only
    calibration: dict | None = None  # the force models of slave and device (bilateral only)


def simulate(scenario: Scenario) -> SimResult:
    # The loop's objects (messages, packets) form no reference cycles: reference counting frees them,
    # and the cyclic collector, which would otherwise traverse the recorded columns over and over, is
    # held off for the run (and restored after it).
    collecting = gc.isenabled()
    gc.disable()
    try:
        return _Lockstep(scenario).run()
    finally:
        if collecting:
            gc.enable()


class _Lockstep:
    """One lockstep run: the processes' pieces, the links, the fault schedule and the recorded columns.
    Its ticks are methods (not closures), so that the compiled build (setup.py) calls them natively."""

    def __init__(self, scenario: Scenario):
        s = self.s = scenario
        self.T = s.run.period_s
        self.n = n = s.run.ticks
        self.faults = faults = FaultSchedule(s)
        self.master_epoch = 1
        self.master = MasterSupervisor(s, epoch=self.master_epoch)
        self.m0 = 0  # tick of the running master's tick 0
        self.m_next = 0  # the next tick the master has to compute (it catches up after a stall)
        self.slave = SlaveSupervisor(s, epoch=SLAVE_EPOCH)
        self.node = self.slave.node
        self.drive = SimulatedDrive(s)
        self.fwd = DelayLine(s.delay.forward)
        self.bwd = DelayLine(s.delay.backward)
        self.cols: dict[str, list[float]] = {c: [_nan] * n for c in COLUMNS}
        cols = self.cols
        self.c_t, self.c_xm, self.c_xh, self.c_vh, self.c_xn, self.c_vn = (cols[c] for c in ("time_s", *MASTER_COLUMNS[:5]))
        (self.c_xmd, self.c_xs, self.c_vs, self.c_xe, self.c_xv, self.c_ic, self.c_u, self.c_dob, self.c_i, self.c_f,
         self.c_df, self.c_mode, self.c_latch, self.c_rest, self.c_cseq) = (cols[c] for c in SLAVE_COLUMNS)
        self.c_db, self.c_lk = cols["delay_backward"], cols["master_linked"]
        self.c_mran, self.c_sran = cols["master_ran"], cols["slave_ran"]
        self.checks = faults.any
        self.sent_ring: deque | None = deque(maxlen=faults.replay_depth + 1) if faults.replay else None
        self.slave_inbox: list = []
        self.forged_n = 0
        self.bil = s.bilateral
        self.model_n = 0
        if self.bil:
            from common.calibration import device_force_model, slave_force_model
            from master.haptic import HapticSide, device_drive
            from slave.environment_sensing import EnvironmentSensing

            self.device_model, self.slave_model = device_force_model(s), slave_force_model(s)
            self.device, self.operator = device_drive(s)
            self.haptic: Any = HapticSide(s, self.device_model)
            self.haptic.attach(self.master)
            self.sensing: Any = EnvironmentSensing(s, self.slave_model, self.node.position_encoder_m)
            self.wall: Any = self.drive.plant.env
            for c in BILATERAL_COLUMNS:
                cols[c] = [_nan] * n
            self.bm = {c: cols[c] for c in BILATERAL_MASTER_COLUMNS}
            self.bs = {c: cols[c] for c in BILATERAL_SLAVE_COLUMNS}

    # ----------------------------------------------------------------------------- master

    def device_tick(self, k: int, j: int, live: bool) -> CommandMessage | None:
        """A bilateral master's tick: deliveries, device read, supervisor, device write; recorded."""
        T, master, device, haptic, bm = self.T, self.master, self.device, self.haptic, self.bm
        t = k * T
        for p in self.bwd.deliver(t):
            if type(p) is ModelMessage:
                master.model(p)
            else:
                master.state(p)
        fb = device.read(t)
        if fb.fault:  # the device's setpoint watchdog tripped while this master was not run
            device.reset_fault()
        haptic.sense(j, fb.position_m)
        mn = master.node
        self.c_xn[k] = mn.model.position_m
        self.c_vn[k] = mn.model.mean_velocity_m_per_s
        bm["x_device"][k] = device.position_m
        msg = master.update(j, True, live)
        enabled = master.linked and not master.estop
        device.write(t, haptic.control(enabled), enabled)
        r = haptic.renderer
        bm["x_int"][k] = self.operator.intention.position(t)
        bm["x_device_encoder"][k] = haptic.position_m
        bm["v_device"][k] = haptic.velocity_m_per_s
        bm["f_commanded"][k] = haptic.force_n
        bm["f_rendered"][k] = -device.plant.kt * device.current_a
        bm["f_hand_estimate"][k] = haptic.hand_force_estimate_n
        bm["current_device"][k] = device.current_a
        bm["device_enabled"][k] = 1.0 if enabled else 0.0
        bm["k_rendered"][k] = r.stiffness_n_per_m
        bm["c_rendered"][k] = r.damping_n_s_per_m
        bm["xw_rendered"][k] = r.wall_position_m
        bm["budget_j"][k] = r.budget_j
        bm["port_energy_j"][k] = r.port_energy_j
        return msg

    def master_tick(self, k: int, live: bool) -> None:
        """Tick k of the scenario is the running master's tick k - m0 (``live``: run on time)."""
        if self.bil and not live:  # a device master cannot compute the ticks it missed (the device ran on)
            return
        T, master = self.T, self.master
        j = k - self.m0
        mn = master.node
        if self.bil:
            msg = self.device_tick(k, j, live)
        else:
            for st in self.bwd.deliver(k * T):
                master.state(st)
            self.c_xn[k] = mn.model.position_m
            self.c_vn[k] = mn.model.mean_velocity_m_per_s
            msg = master.update(j, True, live)
        self.c_xm[k] = mn.reference_m
        self.c_xh[k] = mn.estimate_m
        self.c_vh[k] = mn.estimate_m_per_s
        self.c_db[k] = (j - mn.slave_seq) * T if mn.slave_seq >= 0 else _nan
        self.c_lk[k] = 1.0 if msg is not None else 0.0
        self.c_mran[k] = 1.0 if live else 0.5
        if msg is not None:
            self._send_command(k, msg)

    def _send_command(self, k: int, msg: CommandMessage) -> None:
        if self.sent_ring is not None:
            self.sent_ring.append(msg)
        if not (self.checks and self.faults.lost(k, True)):
            self.fwd.send(k * self.T, msg)

    # ----------------------------------------------------------------------------- faults

    def scheduled(self, k: int) -> None:
        """What the fault schedule does at tick k before the master runs: a new master, latch
        requests, a master gain change."""
        faults, s = self.faults, self.s
        if k in faults.master_restarts:
            self.master_epoch += 1
            self.master = MasterSupervisor(s, epoch=self.master_epoch)
            self.m0 = self.m_next = k
            if self.bil:  # a new master process: a new renderer (no model yet), the same device
                from master.haptic import HapticSide

                self.haptic = HapticSide(s, self.device_model)
                self.haptic.attach(self.master)
        for kind, station in faults.latch.get(k, ()):
            getattr(self.slave, kind)(station)
            getattr(self.master, kind)(station)
        gain = faults.gain.get(k)
        if gain is not None:
            ctl, base = self.master.node.controller, s.controller
            ctl.kp, ctl.kd = base.kp * gain[0], base.kd * gain[1]

    def injected(self, k: int, t: float) -> None:
        """Forged and replayed commands that reach the slave at tick k (after the master ran)."""
        faults, T, master, node = self.faults, self.T, self.master, self.node
        for k0, k1, ev in faults.forged:
            if k0 <= k < k1:  # for the tick due at the slave now (plus lead_s): it takes the genuine one's place
                due = node.playout.due_tick(k)
                seq = (k - self.m0 if due is None else due) + int(round(ev.lead_s / T))
                same = ev.epoch == "same"
                self.forged_n += 1
                fn = self.forged_n
                self.slave_inbox.append(CommandMessage(
                    master.n + fn + 1000 if same else fn, master.epoch if same else FORGED_EPOCH,
                    t, Command(seq, seq * T, ev.current_a, ev.position_m, ev.velocity_m_per_s, ev.position_m,
                               ev.velocity_m_per_s)))
        for k0, k1, _age in faults.replay:
            if k0 <= k < k1 and self.sent_ring:
                self.slave_inbox.append(self.sent_ring[0])

    # ----------------------------------------------------------------------------- slave

    def slave_tick(self, k: int, t: float) -> None:
        slave, node, drive = self.slave, self.node, self.drive
        virtual = node.virtual
        checks = self.checks
        fb = drive.read(t)
        for msg in self.fwd.deliver(t):
            slave.command(msg)
        if self.slave_inbox:
            for msg in self.slave_inbox:
                slave.command(msg)
            self.slave_inbox.clear()
        # Signals at t_k, before the plant moves on.
        self.c_xs[k] = drive.position_m
        self.c_vs[k] = drive.velocity_m_per_s
        self.c_xv[k] = virtual.position_m
        st = slave.update(k, fb.position_m, fb.fault, self.faults.master_alive[k])
        if slave.reset_drive_fault:
            drive.reset_fault()
        drive.write(t, slave.current_a, slave.drive_enabled)
        if self.bil:
            self.sensed(k, t, st)
        elif not (checks and self.faults.lost(k, False)):
            self.bwd.send(t, StateMessage(k, SLAVE_EPOCH, t, node.mode, slave.latch_code, st))
        self.c_xmd[k] = node.command_reference_m
        self.c_xe[k] = node.position_encoder_m
        self.c_ic[k] = node.command_current_a
        self.c_u[k] = node.u_smc_a
        self.c_dob[k] = node.dob_estimate_n
        self.c_i[k] = node.current_a
        self.c_f[k] = drive.environment_force_n
        self.c_df[k] = node.forward_delay_ticks * self.T if node.forward_delay_ticks >= 0 else _nan
        self.c_mode[k] = node.mode
        self.c_latch[k] = slave.latch_code
        self.c_rest[k] = 1.0 if slave.resting else 0.0
        self.c_cseq[k] = node.command_seq
        self.c_sran[k] = 1.0

    def sensed(self, k: int, t: float, st: SlaveState) -> None:
        """A bilateral slave's environment sensing: the force estimate with the state, the model after it."""
        slave, node, sensing, bs, wall = self.slave, self.node, self.sensing, self.bs, self.wall
        checks = self.checks
        est = sensing.update(k, node.position_encoder_m, slave.current_a if slave.drive_enabled else 0.0,
                             node.virtual.position_m - node.position_encoder_m, node.u_smc_a, node.periods)
        fe, e = sensing.force, sensing.estimate
        assert fe is not None  # update() sets it
        st = st._replace(force_n=fe.force_n)
        lost = checks and self.faults.lost(k, False)
        if not lost:
            self.bwd.send(t, StateMessage(k, SLAVE_EPOCH, t, node.mode, slave.latch_code, st))
        if est is not None:
            if not (checks and self.faults.lost(k, False)):
                self.bwd.send(t, ModelMessage(self.model_n, SLAVE_EPOCH, t, est))
            self.model_n += 1
        bs["f_estimate"][k] = fe.force_n
        bs["in_contact"][k] = 1.0 if fe.in_contact else 0.0
        bs["k_estimate"][k] = e.stiffness_n_per_m
        bs["c_estimate"][k] = e.damping_n_s_per_m
        bs["xw_estimate"][k] = e.wall_position_m
        bs["k_std"][k] = e.stiffness_std_n_per_m
        bs["c_std"][k] = e.damping_std_n_s_per_m
        bs["xw_std"][k] = e.wall_position_std_m
        bs["residual_std"][k] = e.residual_std_n
        bs["converged"][k] = 1.0 if e.converged else 0.0
        bs["k_env"][k] = getattr(wall, "k", _nan)
        bs["c_env"][k] = getattr(wall, "c", _nan)
        bs["x_wall"][k] = getattr(wall, "wall_m", _nan)

    # ----------------------------------------------------------------------------- the run

    def run(self) -> SimResult:
        faults, T, c_t = self.faults, self.T, self.c_t
        m_runs, m_alive, s_runs = faults.master_runs, faults.master_alive, faults.slave_runs
        checks = self.checks
        wall0 = time.perf_counter()
        for k in range(self.n):
            t = k * T
            c_t[k] = t
            if checks:
                self.scheduled(k)
            # ---- master
            if m_runs[k]:
                while self.m_next < k:  # ticks missed while stalled, computed late (the skip policy; not a device master's)
                    self.master_tick(self.m_next, False)
                    self.m_next += 1
                self.master_tick(k, True)
                self.m_next = k + 1
            elif not m_alive[k]:
                self.m_next = k + 1  # a crashed master computes nothing
            if checks:
                self.injected(k, t)
            # ---- slave
            if s_runs[k]:
                self.slave_tick(k, t)
        series = {}
        for c, v in self.cols.items():  # each column to an array, its list emptied at once (the peak: the lists)
            series[c] = np.array(v, dtype=np.float64)
            v.clear()
        wall = time.perf_counter() - wall0  # the run and its series (not the metrics)
        return self.result(wall, series)

    def result(self, wall: float, series: dict[str, np.ndarray]) -> SimResult:
        s, node, master, drive = self.s, self.node, self.master, self.drive
        metrics = compute_metrics(series, s.run.metrics_start_s)
        bilateral = calibration = None
        if self.bil:
            from common.bilateral_metrics import compute_bilateral_metrics

            bilateral = compute_bilateral_metrics(series, s.run.metrics_start_s)
            calibration = {"slave": dataclasses.asdict(self.slave_model),
                           "device": dataclasses.asdict(self.device_model)}
        stats = {
            "forward_sent": self.fwd.sent,
            "forward_dropped": self.fwd.dropped,
            "backward_sent": self.bwd.sent,
            "backward_dropped": self.bwd.dropped,
            "slave_late": node.playout.late,
            "slave_superseded": node.playout.superseded,
            "master_late": master.node.playout.late,
            "master_superseded": master.node.playout.superseded,
            "drive_setpoint_timeouts": drive.trips,
            "drive_held_ticks": drive.held_ticks,
        }
        if self.bil:
            stats["models_sent"] = self.model_n
            stats["device_setpoint_timeouts"] = self.device.trips
        return SimResult(s, series, metrics, wall, stats, self.slave.summary(), master.summary(), bilateral,
                         calibration)
