"""The lockstep simulator's recorded columns (common/lab/lockstep.py): one row per tick, in this order.

The scripted run's columns are :data:`COLUMNS`; a bilateral run (master.kind = "device") adds
:data:`BILATERAL_COLUMNS`. Both stations' rows (master/station.py, slave/station.py) use these names, so the
real-time processes, which record a station's whole row (master/process.py, slave/process.py), and the
simulator, which records the entries :data:`MASTER_RECORDED` and :data:`SLAVE_RECORDED` name, compare
column for column.
"""

from __future__ import annotations

MASTER_COLUMNS = (
    "x_master",  # reference position x_r(t_k)
    "x_estimate",  # CDOB's predicted slave position at the master
    "v_estimate",  # CDOB's predicted slave velocity at the master
    "x_model",  # master's nominal model: the undelayed nominal response to i_c
    "v_model",  # its mean velocity over the last period (what the CDOB compares)
    "delay_backward",  # age of the slave state in use at the master, s
    "master_linked",  # 1 while the master commands
)
SLAVE_COLUMNS = (
    "x_master_delayed",  # x_r of the command in force at the slave: x_master(t - D_c(t))
    "x_slave",  # true slave position
    "v_slave",  # true slave velocity
    "x_encoder",
    "x_virtual",
    "i_command",  # i_c in force at the slave
    "u_smc",
    "dob_estimate",  # tau^_dis in N
    "current",  # applied (saturated) motor current
    "f_env",
    "delay_forward",  # regulated forward delay D_c of the command stream at the slave, s
    "mode",  # slave.node mode: 0 follow, 1 stop, 2 hold, 3 torque off
    "latch",  # 0 armed, 1 e-stop engaged, 2 waiting to be re-armed
    "resting",  # 1 while the slave does not follow commands
    "command_seq",  # master tick of the command in force at the slave (-1 before the first)
)
COLUMNS = ("time_s", *MASTER_COLUMNS[:5], *SLAVE_COLUMNS, MASTER_COLUMNS[5], MASTER_COLUMNS[6], "master_ran",
           "slave_ran")
BILATERAL_MASTER_COLUMNS = (
    "x_int",  # the operator's intention x_int(t_k) (the [reference] generator)
    "x_device",  # true master device position
    "x_device_encoder",  # its encoder, the master's reference
    "v_device",  # its velocity estimate
    "f_commanded",  # force the renderer asks for, N (+: pushes the device toward -x)
    "f_rendered",  # force the device's motor applies: -K_t (true) x the applied current, N
    "f_hand_estimate",  # the operator's force on the handle, from the device's observer, N (+: toward +x)
    "current_device",  # applied device current, A
    "device_enabled",  # 1 while the device renders (the master commands, no e-stop)
    "k_rendered", "c_rendered", "xw_rendered",  # the rendered model (model mode)
    "budget_j",  # the renderer's energy budget
    "port_energy_j",  # the renderer's passivity observer: work the operator did on the feedback
)
BILATERAL_SLAVE_COLUMNS = (
    "f_estimate",  # the slave's reaction-force estimate F^, N
    "in_contact",  # its contact detector
    "k_estimate", "c_estimate", "xw_estimate",  # the environment estimate (updated every model period)
    "k_std", "c_std", "xw_std", "residual_std",  # its standard deviations
    "converged",  # its convergence flag
    "k_env", "c_env", "x_wall",  # the true wall (with its scheduled changes)
)
BILATERAL_COLUMNS = BILATERAL_MASTER_COLUMNS + BILATERAL_SLAVE_COLUMNS

# What the simulator records of each station's row (master/station.py ROW, slave/station.py ROW): row name ->
# column. The master's own i_command, estop, rejected and the slave's mode and latch it saw are the
# processes' telemetry only (the simulator's i_command is the slave's).
MASTER_RECORDED = {**{c: c for c in MASTER_COLUMNS[:6]}, "linked": "master_linked",
                   **{c: c for c in BILATERAL_MASTER_COLUMNS}}
OPERATOR_RECORDED = {c: c for c in ("target", "target_v", "input_lost")}  # with an operator trace (a console run)
SLAVE_RECORDED = {c: c for c in SLAVE_COLUMNS + BILATERAL_SLAVE_COLUMNS}
