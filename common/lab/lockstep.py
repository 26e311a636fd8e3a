"""Lockstep simulator: the master and slave stations of the real-time processes and the link, stepped in one loop.

Per tick k (t_k = k T), in this order, each station's step and row the very code the processes run (their
``tick`` is ``step`` then ``row``: master/station.py, slave/station.py):

    master:  what the backward line delivers by t_k, split into states and models, and the latch requests
             due -> MasterStation.step(k - m0, inputs) -> command (when commanding) -> forward line at t_k
    slave:   what the forward line delivers by t_k (and the commands a fault injects), the latch requests
             due -> SlaveStation.step(k, inputs) (drive read, supervision, control, drive write, sensing)
             -> state (and model) -> backward line at t_k

Each station's row is recorded in the columns of common/sim_columns.py (MASTER_RECORDED, SLAVE_RECORDED
name the ones the simulator keeps; the stations are built without the status entries their processes' telemetry
adds, ``status=False``, which the series has no column for): each station has one slot per tick, holding the row of native float64
values that tick packed (the station's ``step``, then its ``row`` emitted by struct.pack: no tuple of the row
built, no Python float kept per value), a NaN row at first (a tick the
station does not run stays NaN); after the loop the slots are joined into one (n x width) array, whose
columns are the series. ``time_s`` is k T, computed once for all ticks.

The links are :class:`netem.delay_line.DelayLine` on the profiles of ``netem.profiles``, the same code
the relay uses; the motor is :class:`drives.simulated.SimulatedDrive`. The ``[[faults.events]]`` of
the scenario (common/params/faults.py, common/fault_schedule.py) make things go wrong on schedule:
packets lost, a process crashed or not run for a while (a stalled master computes the missed ticks
when it runs again, as the process's skip policy does; a stalled slave does not, and its motor runs on
under the held current), an e-stop, a forged or replayed command stream, a buggy master. Everything
is deterministic: the same scenario (seeds included) gives bit-identical series. Only floats and
Python's seeded PRNG are involved; no clock, no network.

Bilateral runs (master.kind = "device", issue 12): the master station reads and writes its device (a
second simulated motor held by the operator's hand, master/haptic.py) as the slave station does its motor,
and the slave station's environment sensing (slave/environment_sensing.py) puts the force estimate on the
tick's state and the environment model (when due and valid) after it on the backward line, as its own
packet (the relay forwards its key with the backward profile, in the same packet stream),
with the force models of both motors from their free-motion calibration (common/lab/calibration.py, run
once per process and kept). A device master cannot compute ticks it missed (nobody measured the
device then): after a master stall its tick index jumps, and the device ran on under the held current
(the drive's watchdog switches it off after drive.setpoint_watchdog_s). The bilateral columns are
:data:`BILATERAL_COLUMNS`; :attr:`SimResult.bilateral` has common.lab.bilateral_metrics' figures.

Series: one row per tick. On ticks a process did not run its columns are NaN (``slave_ran`` /
``master_ran`` say which); a crashed master's too.
"""

from __future__ import annotations

import dataclasses
import gc
import struct
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Final

import numpy as np

from common.lab.bilateral_metrics import BilateralMetrics
from common.lab.calibration import device_force_model, slave_force_model
from common.fault_schedule import FaultSchedule
from common.latch_requests import LatchKind, LatchRequest
from common.messages import Command, CommandMessage, ModelMessage, OperatorSample, StateMessage
from common.playout import NO_DUE
from common.lab.metrics import Metrics, compute_metrics
from common.params import Scenario
from common.sim_columns import BILATERAL_COLUMNS, COLUMNS, MASTER_RECORDED, OPERATOR_RECORDED, SLAVE_RECORDED
from drives.simulated import SimulatedDrive, slave_motor
from master.haptic import device_drive
from master.operator_input import OPERATOR_ROW, LiveTarget, live_target
from master.operator import Operator
from master.station import MasterInputs, MasterStation
from master.supervisor import MasterSupervisor
from netem.delay_line import DelayLine
from common.force_estimate import ForceModel
from slave.station import SlaveInputs, SlaveStation
from slave.supervisor import SlaveSupervisor
from common.params.ticks import seconds_to_ticks

SLAVE_EPOCH: Final = 1
_nan: Final = float("nan")
FORGED_EPOCH: Final = 0x5EED_BAD
_RAN_LATE: Final = 1  # the master_ran / slave_ran codes of a tick (0: not run)
_RAN: Final = 2
_RAN_VALUES: Final = np.array([_nan, 0.5, 1.0])  # their values in the series: NaN, 0.5 computed late, 1 on time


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
    approach: dict | None = None  # the operator's exploratory approach (ExploratoryApproach.phase), if one ran


def simulate(scenario: Scenario, operator_samples: dict[int, list[OperatorSample]] | None = None) -> SimResult:
    """``operator_samples``: a person's target samples by master tick (a console run's operator trace,
    master/operator_trace.py): the master's target comes from them, as the real-time master's did."""
    # The loop's objects (messages, packets) form no reference cycles: reference counting frees them,
    # and the cyclic collector, which would otherwise traverse the recorded columns over and over, is
    # held off for the run (and restored after it).
    collecting = gc.isenabled()
    gc.disable()
    try:
        return _Lockstep(scenario, operator_samples).run()
    finally:
        if collecting:
            gc.enable()


def _recorded(row: tuple[str, ...], recorded: dict[str, str]) -> dict[str, int]:
    """The columns the simulator records of a station's row: column name -> index in the row, for each row
    entry it records (``recorded``: row name -> column name)."""
    return {recorded[c]: i for i, c in enumerate(row) if c in recorded}


class _Rows:
    """A station's recorded rows: n rows of ``width`` native float64 values, NaN until packed (``rows[k] =
    station.row(pack)``: one bytes object per row, in the machine's own layout, which packs faster than a fixed
    one)."""

    def __init__(self, n: int, width: int):
        self.width = width
        self.pack: Callable[..., bytes] = struct.Struct(f"@{width}d").pack
        self.rows: list[bytes] = [np.full(width, _nan, dtype=np.float64).tobytes()] * n

    def columns(self, n: int) -> np.ndarray:
        """The (width x n) array of the columns."""
        flat = np.frombuffer(b"".join(self.rows), dtype=np.float64)
        self.rows = []
        return np.ascontiguousarray(flat.reshape(n, self.width).T)


class _Lockstep:
    """One lockstep run: the two stations (master/station.py, slave/station.py), the links, the fault schedule
    and the recorded columns. Its ticks are methods (not closures), so that the compiled build (setup.py)
    calls them natively."""

    def __init__(self, scenario: Scenario, operator_samples: dict[int, list[OperatorSample]] | None = None):
        s = self.s = scenario
        self.T = s.run.period_s
        self.n = n = s.run.ticks
        self.faults = faults = FaultSchedule(s.faults, s.run)
        self.master_epoch = 1
        self.m0 = 0  # tick of the running master's tick 0
        self.m_next = 0  # the next tick the master has to compute (it catches up after a stall)
        self.slave = SlaveSupervisor(s, epoch=SLAVE_EPOCH)
        self.node = self.slave.node
        self.drive = slave_motor(s)
        self.fwd = DelayLine(s.delay.forward)
        self.bwd = DelayLine(s.delay.backward)
        # The series' columns, in order (their values are in the stations' rows and the two ``ran`` codes).
        cols: dict[str, None] = dict.fromkeys(COLUMNS)
        # Which process ran each tick, one byte a tick: 0 not run, _RAN_LATE computed late, _RAN run on time.
        self.master_ran = bytearray(n)
        self.slave_ran = bytearray(n)
        self.checks = faults.any
        self.sent_ring: deque | None = deque(maxlen=faults.replay_depth + 1) if faults.replay else None
        self.slave_inbox: list[CommandMessage] = []
        self.master_latch: list[LatchRequest] = []  # requests for the master's next tick run
        self.slave_latch: list[LatchRequest] = []  # and the slave's
        self.forged_n = 0
        self.bil = s.bilateral
        self.model_n = 0
        self.no_models: list[ModelMessage] = []  # a scripted run's master gets no models (never filled)
        self.m_inputs = MasterInputs([], [], [], True)
        self.s_inputs = SlaveInputs([], [], True)
        # what each line delivers at a tick: one list each, refilled in place (the stations read it in their tick),
        # and an empty one (never filled) for a tick when nothing is due, so that the refilled ones keep their storage
        self.m_delivered: list[Any] = []  # states (and, bilateral, models)
        self.s_delivered: list[CommandMessage] = []
        self.none_delivered: list[Any] = []
        self.device: SimulatedDrive | None = None
        self.operator: Operator | None = None
        self.device_model: ForceModel | None = None
        self.slave_model: ForceModel | None = None
        self.operator_samples = operator_samples
        self.live: LiveTarget | None = live_target(s) if operator_samples is not None else None
        if self.live is not None:
            cols.update(dict.fromkeys(OPERATOR_ROW))
        if self.bil:
            self.device_model, self.slave_model = device_force_model(s), slave_force_model(s)
            self.device, self.operator = device_drive(s, self.live)
            cols.update(dict.fromkeys(BILATERAL_COLUMNS))
        self.station = SlaveStation(s, self.slave, self.drive, self.drive, self.slave_model, status=False)
        self.master_station = self._new_master()
        # the device's drive faults of the masters before a restart: [run tick found, ticks not run before it]
        self.device_faults_before: list[list[int]] = []
        # The recorded columns, each with its place in its station's row (the simulator's own names), and the
        # rows recorded, one buffer per station.
        self.m_cols = _recorded(self.master_station.columns(), {**MASTER_RECORDED, **OPERATOR_RECORDED})
        self.s_cols = _recorded(self.station.columns(), SLAVE_RECORDED)
        self.m_rows = _Rows(n, len(self.master_station.columns()))
        self.s_rows = _Rows(n, len(self.station.columns()))
        cols.update(dict.fromkeys((*self.m_cols, *self.s_cols)))
        self.cols: list[str] = list(cols)

    def _new_master(self) -> MasterStation:
        """A master process (its epoch, its tick 0 at m0): with a new renderer (no model yet), the same device."""
        s = self.s
        sup = MasterSupervisor(s, epoch=self.master_epoch)
        if not self.bil:
            return MasterStation(s, sup, live=self.live, replay=True, status=False)
        return MasterStation(s, sup, self.device, self.device, self.operator, self.device_model, tick_offset=self.m0,
                             live=self.live, replay=True, status=False)

    @property
    def master(self) -> MasterSupervisor:
        return self.master_station.supervisor

    # ----------------------------------------------------------------------------- master

    def master_tick(self, k: int, live: bool) -> None:
        """Tick k of the scenario is the running master's tick k - m0 (``live``: run on time)."""
        if self.bil and not live:  # a device master cannot compute the ticks it missed (the device ran on)
            return
        delivered = self.m_delivered
        if not self.bwd.deliver_over(k * self.T, delivered):
            delivered = self.none_delivered
        states: list[StateMessage] = delivered
        models: list[ModelMessage] = self.no_models
        if self.bil and delivered:  # environment models ride on the backward line too: split them off
            states, models = [], []
            for p in delivered:
                if type(p) is ModelMessage:
                    models.append(p)
                else:
                    states.append(p)
        latch = self.master_latch
        if latch:
            self.master_latch = []
        samples = self.operator_samples.get(k - self.m0) if self.operator_samples is not None else None
        inputs = self.m_inputs  # one object, refilled each tick (the station reads it during its tick only)
        inputs.states, inputs.models, inputs.latch, inputs.live, inputs.operator = states, models, latch, live, samples
        station = self.master_station
        msg = station.step(k - self.m0, inputs)
        rows = self.m_rows
        rows.rows[k] = station.row(rows.pack)
        self.master_ran[k] = _RAN if live else _RAN_LATE
        if msg is not None:
            self._send_command(k, msg)

    def _send_command(self, k: int, msg: CommandMessage) -> None:
        if self.sent_ring is not None:
            self.sent_ring.append(msg)
        if not (self.checks and self.faults.lost(k, True)):
            self.fwd.send(k * self.T, msg)

    # ----------------------------------------------------------------------------- faults

    def _device_faults(self) -> list[list[int]]:
        """The current master station's device faults on the run's tick axis (its ticks count from m0)."""
        return [[f[0] + self.m0, f[1]] for f in self.master_station.device_fault_ticks]

    def scheduled(self, k: int) -> None:
        """What the fault schedule does at tick k before the master runs: a new master, latch
        requests, a master gain change."""
        faults, s = self.faults, self.s
        if k in faults.master_restarts:
            self.master_epoch += 1
            self.device_faults_before += self._device_faults()
            self.m0 = self.m_next = k
            self.master_latch = []  # the crashed master's queue goes with it
            self.master_station = self._new_master()
        for kind, station in faults.latch.get(k, ()):
            req = LatchRequest(LatchKind.parse(kind), station)
            self.slave_latch.append(req)
            self.master_latch.append(req)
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
                seq = (k - self.m0 if due == NO_DUE else due) + seconds_to_ticks(ev.lead_s, T)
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
        commands = self.s_delivered
        if not self.fwd.deliver_over(t, commands):
            commands = self.none_delivered
        if self.slave_inbox:  # (a fault's commands: a list of its own)
            commands = commands + self.slave_inbox
            self.slave_inbox.clear()
        latch = self.slave_latch
        if latch:
            self.slave_latch = []
        inputs = self.s_inputs  # one object, refilled each tick (the station reads it during its tick only)
        inputs.commands, inputs.latch = commands, latch
        inputs.peers_alive = self.faults.master_alive[k] if self.checks else True
        station = self.station
        out = station.step(k, inputs)
        rows = self.s_rows
        rows.rows[k] = station.row(rows.pack)
        self.slave_ran[k] = _RAN
        checks = self.checks
        if not (checks and self.faults.lost(k, False)):
            self.bwd.send(t, StateMessage(k, SLAVE_EPOCH, t, out.mode, out.latch, out.state))
        est = out.model
        if est is not None:
            if not (checks and self.faults.lost(k, False)):
                self.bwd.send(t, ModelMessage(self.model_n, SLAVE_EPOCH, t, est))
            self.model_n += 1

    # ----------------------------------------------------------------------------- the run

    def run(self) -> SimResult:
        faults, T = self.faults, self.T
        m_runs, m_alive, s_runs = faults.master_runs, faults.master_alive, faults.slave_runs
        checks = self.checks
        wall0 = time.perf_counter()
        for k in range(self.n):
            t = k * T
            if checks:
                self.scheduled(k)
            # ---- master
            if not checks or m_runs[k]:  # (without faults every process runs every tick: nothing to look up)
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
            if not checks or s_runs[k]:
                self.slave_tick(k, t)
        series = self.series()
        wall = time.perf_counter() - wall0  # the run and its series (not the metrics)
        return self.result(wall, series)

    def series(self) -> dict[str, np.ndarray]:
        """The recorded columns as arrays, in the order of ``cols`` (time_s = k T, as the loop's t)."""
        n = self.n
        master, slave = self.m_rows.columns(n), self.s_rows.columns(n)
        series: dict[str, np.ndarray] = {}
        for c in self.cols:
            if c == "time_s":
                series[c] = np.arange(n, dtype=np.float64) * self.T
            elif c == "master_ran":
                series[c] = _RAN_VALUES[np.frombuffer(self.master_ran, dtype=np.uint8)]
            elif c == "slave_ran":
                series[c] = _RAN_VALUES[np.frombuffer(self.slave_ran, dtype=np.uint8)]
            elif c in self.m_cols:
                series[c] = master[self.m_cols[c]]
            else:
                series[c] = slave[self.s_cols[c]]
        return series

    def result(self, wall: float, series: dict[str, np.ndarray]) -> SimResult:
        s, node, master, drive = self.s, self.node, self.master, self.drive
        metrics = compute_metrics(series, s.run.metrics_start_s)
        bilateral = calibration = None
        sm, dm, device = self.slave_model, self.device_model, self.device
        if sm is not None and dm is not None:  # a bilateral run
            from common.lab.bilateral_metrics import compute_bilateral_metrics

            bilateral = compute_bilateral_metrics(series, s.run.metrics_start_s, s.run.period_s)
            calibration = {"slave": dataclasses.asdict(sm), "device": dataclasses.asdict(dm)}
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
        if device is not None:
            stats["models_sent"] = self.model_n
            stats["device_setpoint_timeouts"] = device.trips
        approach = self.operator.approach() if self.operator is not None else None
        master_summary = master.summary()
        if device is not None:  # the device's torque offs, for the verdict (common/lab/supervision_warnings.py)
            faults = self.device_faults_before + self._device_faults()
            haptic = self.master_station.haptic
            master_summary["bilateral"] = {"device_faults": device.trips, "device_fault_ticks": faults,
                                           "rejoin_held_ticks": haptic.reference.held_ticks if haptic else 0}
        return SimResult(s, series, metrics, wall, stats, self.slave.summary(), master_summary, bilateral,
                         calibration, approach)
