"""Lockstep simulator: the master, link and slave code of the real-time processes, stepped in one loop.

Per tick k (t_k = k T), in this order:

    master.receive(states the backward line delivers by t_k);  command = master.step(k)
    forward line  <- command at t_k
    slave.receive(commands the forward line delivers by t_k);  state = slave.step(k)
    backward line <- state at t_k

The links are :class:`netem.delay_line.DelayLine` on the profiles of ``netem.profiles``, the same code
the relay uses. Everything is deterministic: the same scenario (seeds included) gives bit-identical
series. Only floats and Python's seeded PRNG are involved; no clock, no network.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from common.metrics import Metrics, compute_metrics
from common.params import Scenario
from master.node import MasterNode
from netem.delay_line import DelayLine
from slave.node import SlaveNode

COLUMNS = (
    "time_s",
    "x_master",  # reference position x_r(t_k)
    "x_master_delayed",  # x_r of the command in force at the slave: x_master(t - D_c(t))
    "x_slave",  # true slave position
    "x_encoder",
    "x_virtual",
    "x_estimate",  # CDOB's predicted slave position at the master
    "v_estimate",  # CDOB's predicted slave velocity at the master
    "x_model",  # master's nominal model: the undelayed nominal response to i_c
    "v_model",  # its mean velocity over the last period (what the CDOB compares)
    "i_command",  # i_c in force at the slave
    "u_smc",
    "dob_estimate",  # tau^_dis in N
    "current",  # applied (saturated) motor current
    "f_env",
    "delay_forward",  # regulated forward delay D_c of the command stream at the slave, s
    "delay_backward",  # age of the slave state in use at the master, s
)


@dataclass
class SimResult:
    scenario: Scenario
    series: dict[str, np.ndarray]
    metrics: Metrics
    wall_time_s: float
    link_stats: dict[str, int]


def simulate(scenario: Scenario) -> SimResult:
    s = scenario
    T = s.run.period_s
    n = s.run.ticks
    master = MasterNode(s)
    slave = SlaveNode(s)
    master.anchor(s.plant.initial_position_m)
    fwd = DelayLine(s.delay.forward)
    bwd = DelayLine(s.delay.backward)
    plant = slave.plant
    virtual = slave.virtual
    cols = {c: [0.0] * n for c in COLUMNS}
    c_t, c_xm, c_xmd, c_xs, c_xe, c_xv, c_xh, c_vh, c_xn, c_vn, c_ic, c_u, c_dob, c_i, c_f, c_df, c_db = (cols[c] for c in COLUMNS)
    m_receive, m_step, s_receive, s_step = master.receive, master.step, slave.receive, slave.step
    f_send, f_deliver, b_send, b_deliver = fwd.send, fwd.deliver, bwd.send, bwd.deliver

    wall0 = time.perf_counter()
    for k in range(n):
        t = k * T
        for st in b_deliver(t):
            m_receive(k, st)
        c_xn[k] = master.model.position_m
        c_vn[k] = master.model.mean_velocity_m_per_s
        cmd = m_step(k)
        f_send(t, cmd)
        for c in f_deliver(t):
            s_receive(k, c)
        # Signals at t_k, before the plant moves on.
        c_xs[k] = plant.x
        c_xv[k] = virtual.position_m
        st = s_step(k)
        b_send(t, st)
        c_t[k] = t
        c_xm[k] = master.reference_m
        c_xmd[k] = slave.command_reference_m
        c_xe[k] = slave.position_encoder_m
        c_xh[k] = master.estimate_m
        c_vh[k] = master.estimate_m_per_s
        c_ic[k] = slave.command_current_a
        c_u[k] = slave.u_smc_a
        c_dob[k] = slave.dob_estimate_n
        c_i[k] = slave.current_a
        c_f[k] = plant.f_env
        c_df[k] = slave.forward_delay_ticks * T if slave.forward_delay_ticks >= 0 else float("nan")
        c_db[k] = (k - master.slave_seq) * T if master.slave_seq >= 0 else float("nan")
    wall = time.perf_counter() - wall0

    series = {c: np.asarray(v, dtype=np.float64) for c, v in cols.items()}
    metrics = compute_metrics(series, s.run.metrics_start_s)
    stats = {
        "forward_sent": fwd.sent,
        "forward_dropped": fwd.dropped,
        "backward_sent": bwd.sent,
        "backward_dropped": bwd.dropped,
        "slave_late": slave.playout.late,
        "slave_superseded": slave.playout.superseded,
        "master_late": master.playout.late,
        "master_superseded": master.playout.superseded,
    }
    return SimResult(s, series, metrics, wall, stats)
